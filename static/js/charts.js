// Rolling charts on plotly.js (SVG "scatter": WebGL is software-rendered on many lab laptops).
// Points are kept in a ring per trace; each draw appends only what is new (extendTraces).
export class Chart {
  constructor(el, { title, yTitle, traces, rateHz = 25, y2Title = null }) {
    this.el = el; this.traces = traces; this.rateHz = rateHz;
    this.windowS = 10; this.paused = false; this.lastT = -Infinity;
    this.ring = traces.map(() => ({ x: [], y: [] }));
    this.pending = traces.map(() => ({ x: [], y: [] }));
    const layout = {
      title: { text: title, font: { size: 12 }, x: 0.02, y: 0.97 },
      margin: { l: 46, r: y2Title ? 46 : 10, t: 22, b: 22 }, showlegend: true,
      legend: { orientation: "h", x: 1, xanchor: "right", y: 1.12, font: { size: 10 } },
      xaxis: { title: { text: "" }, tickfont: { size: 10 } },
      yaxis: { title: { text: yTitle, font: { size: 10 } }, tickfont: { size: 10 }, zeroline: true },
      uirevision: "keep",
    };
    if (y2Title) layout.yaxis2 = { title: { text: y2Title, font: { size: 10 } }, overlaying: "y", side: "right", tickfont: { size: 10 } };
    const data = traces.map(t => ({ x: [], y: [], name: t.name, type: "scatter", mode: "lines", yaxis: t.y2 ? "y2" : "y",
      line: { color: t.color, width: 1.3, dash: t.dash || "solid" }, connectgaps: false }));
    Plotly.newPlot(el, data, layout, { displaylogo: false, responsive: true, modeBarButtonsToRemove: ["lasso2d", "select2d"] });
    // follow the cell's size, not only the window's (the comparison panel and the timeline resize the grid)
    let pending = false;
    new ResizeObserver(() => {
      if (pending) return;
      pending = true;
      requestAnimationFrame(() => { pending = false; Plotly.Plots.resize(el); });
    }).observe(el);
  }
  get maxPoints() { return Math.ceil(this.windowS * this.rateHz) + 2; }
  push(t, values) {
    if (t < this.lastT - 1) this.clear();   // the robot restarted, or live <-> replay
    this.lastT = t;
    for (let i = 0; i < values.length; i++) {
      const v = values[i] === undefined ? null : values[i];
      this.pending[i].x.push(t); this.pending[i].y.push(v);
      const r = this.ring[i]; r.x.push(t); r.y.push(v);
      if (r.x.length > this.maxPoints * 1.5) { const cut = r.x.length - this.maxPoints; r.x.splice(0, cut); r.y.splice(0, cut); }
    }
  }
  draw() {
    if (this.paused || this.pending[0].x.length === 0) return false;
    const idx = this.traces.map((_, i) => i);
    Plotly.extendTraces(this.el, { x: this.pending.map(p => p.x), y: this.pending.map(p => p.y) }, idx, this.maxPoints);
    this.pending = this.traces.map(() => ({ x: [], y: [] }));
    return true;
  }
  redraw() {   // the whole window at once: after a pause or a new window length
    const n = this.maxPoints;
    Plotly.restyle(this.el, { x: this.ring.map(r => r.x.slice(-n)), y: this.ring.map(r => r.y.slice(-n)) });
    this.pending = this.traces.map(() => ({ x: [], y: [] }));
  }
  setPaused(p) {
    this.paused = p;
    if (!p) { Plotly.relayout(this.el, { "xaxis.autorange": true, "yaxis.autorange": true }); this.redraw(); }
  }
  setWindow(s) { this.windowS = s; this.redraw(); }
  clear() {
    this.ring = this.traces.map(() => ({ x: [], y: [] }));
    this.pending = this.traces.map(() => ({ x: [], y: [] }));
    this.lastT = -Infinity;
    Plotly.restyle(this.el, { x: this.traces.map(() => []), y: this.traces.map(() => []) });
  }
}
