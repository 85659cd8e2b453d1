// @ts-check
// Rolling charts on plotly.js: SVG "scatter" only (WebGL is software-rendered here and 15x
// slower). Every chart shares ONE robot-time x range (the fins chart too, so an empty stretch
// shows as time moves on); a gap in the data is a null, never a line across it.
import { chartNotes, noteShapes } from "./notes.js";
import { palette, PLOT_CONFIG, themed } from "./theme.js";

/**
 * @typedef {Object} TraceSpec
 * @property {string} name
 * @property {string} color - a palette key ("meas", "pred", "resid", "other0".."other5") or a CSS colour
 * @property {(slot: number) => number} value - the value at a ring slot (NaN: none)
 * @property {string} [dash]
 * @property {boolean} [y2] - on the right-hand axis
 * @property {boolean} [residual] - drawn only when residuals are shown
 * @property {boolean} [legend] - listed in the legend (default true)
 * @property {string} [group] - the legend group (one entry for several traces)
 * @property {Array<(slot: number) => number>} [band] - [lower, upper] edges at a ring slot: drawn as
 *   one filled polygon per stretch without a gap (behind the lines), not as a line; `value` is unused
 */

const AXIS_FONT = { size: 10 };

export class Chart {
  /**
   * @param {HTMLElement} el - the plot's element (its parent is the grid cell)
   * @param {Object} opts
   * @param {string} opts.title
   * @param {string} opts.yTitle - with its unit
   * @param {string} [opts.y2Title]
   * @param {import('./ring.js').Ring} opts.ring
   * @param {TraceSpec[]} opts.traces
   */
  constructor(el, { title, yTitle, y2Title, ring, traces }) {
    this.el = el;
    this.ring = ring;
    this.specs = traces;
    this.baseSpecs = traces;  // a built-in chart's own traces (the fields added to it come after them)
    /** @type {string[]} */ this.fields = [];   // the fields (fields.js) added to it, or an added chart's
    this.key = "";            // the layout's name for it: a built-in chart's, or "custom"
    this.title = title;
    this.yTitle = yTitle;
    this.y2Title = y2Title || null;
    this.showResidual = false;
    this.hover = false;       // hover labels only while the charts are paused (they cost every draw)
    this.visible = true;
    this.width = 0;
    this.height = 0;
    this.drawn = "";          // what the last draw showed (ring version, range, size...)
    this.lastDraw = 0;
    this.yRange = null;       // a y range the user zoomed to (null: automatic)
    this.ready = false;
  }

  /** Create the plot (once its cell has a size). */
  init() {
    const r = this.el.getBoundingClientRect();
    this.width = Math.round(r.width);
    this.height = Math.round(r.height);
    Plotly.newPlot(this.el, [], this.layout([0, 10]), PLOT_CONFIG);
    this.ready = true;
  }

  layout(range) {
    const p = palette();
    /** @type {Object<string, *>} */
    const layout = {
      width: this.width || undefined, height: this.height || undefined,
      title: { text: this.title, font: { size: 12 }, x: 0, xref: "container", xanchor: "left", y: 1, yref: "container",
               yanchor: "top", pad: { t: 5, l: 8 } },
      margin: { l: 50, r: this.y2Title ? 50 : 12, t: 24, b: 34, pad: 0 },
      showlegend: true,
      // inside the plot, top right, below the title's band: title and legend never meet
      legend: { orientation: "h", x: 1, xanchor: "right", y: 1, yanchor: "top", font: { size: 10 },
                bgcolor: p.legend, borderwidth: 0, itemwidth: 30, tracegroupgap: 0 },
      xaxis: { range, autorange: false, title: { text: "robot time (s)", font: AXIS_FONT, standoff: 4 },
               tickformat: ".3~f", nticks: 6, automargin: false, hoverformat: ".3f" },
      yaxis: { title: { text: this.yTitle, font: AXIS_FONT, standoff: 4 }, tickformat: ".3~g", nticks: 5,
               zeroline: true, automargin: false, fixedrange: false,
               ...(this.yRange ? { range: this.yRange, autorange: false } : { autorange: true }) },
      hovermode: this.hover ? "x" : false, dragmode: "zoom",
      ...noteShapes(range, p.note || "#a03cc8"),         // the session's annotations (notes.js)
    };
    if (this.y2Title) {
      layout.yaxis2 = { title: { text: this.y2Title, font: AXIS_FONT, standoff: 4 }, overlaying: "y", side: "right", tickmode: "auto",
                        tickformat: ".3~g", nticks: 5, zeroline: false, showgrid: false, automargin: false };
    }
    return themed(layout);
  }

  /** Redraw if anything it shows changed. Returns whether it drew. */
  draw(range, bucketS, stamp) {
    if (!this.ready || !this.visible || this.width < 20 || this.height < 20) return false;
    const key = `${this.ring.version}|${range[0]}|${range[1]}|${this.width}x${this.height}|${this.showResidual}|` +
      `${this.hover}|${stamp}|${this.yRange}|${chartNotes.version}`;
    if (key === this.drawn) return false;
    this.drawn = key;
    const specs = this.specs.filter(s => !s.residual || this.showResidual);
    // one decimation for every series: a band's two edges are two series of it
    const series = [], at = [];
    for (const s of specs) { at.push(series.length); if (s.band) series.push(...s.band); else series.push(s.value); }
    const { x, ys } = this.ring.decimate(range[0], range[1], bucketS, series);
    const p = palette();
    const bands = [], lines = [];
    let bandPoints = 0;
    specs.forEach((s, i) => {
      const base = { type: "scatter", mode: "lines", name: s.name, yaxis: s.y2 ? "y2" : "y", hoverlabel: { namelength: -1 },
                     showlegend: s.legend !== false, legendgroup: s.group };
      if (s.band) {
        const poly = bandPolygon(x, ys[at[i]], ys[at[i] + 1]);
        bandPoints += poly.x.length;
        bands.push({ ...base, x: poly.x, y: poly.y, fill: "toself", fillcolor: colour(p, s.color),
                     line: { width: 0 }, hoverinfo: "skip" });
      } else {
        lines.push({ ...base, x, y: ys[at[i]], connectgaps: false,
                     line: { color: colour(p, s.color), width: 1.3, dash: s.dash || "solid" } });
      }
    });
    if (bands.length) this.el.dataset.bandPoints = String(bandPoints);     // for scripts and tests
    Plotly.react(this.el, [...bands, ...lines], this.layout(range), PLOT_CONFIG);
    return true;
  }

  /** Force the next draw (a theme change). */
  invalidate() { this.drawn = ""; }
}

/** A palette key ("meas", "other2") or a CSS colour, as a colour of this palette. */
function colour(p, c) {
  const other = /^other(\d)$/.exec(c);
  return other ? p.other[+other[1]] : p[c] || c;
}

/**
 * A band between two decimated edges as polygons for a "toself" fill: per stretch without a
 * null, the upper edge forward and the lower edge back, stretches apart by a null (plotly
 * closes each one on its own), so a band never spans a gap.
 * @param {number[]} x
 * @param {Array<number|null>} lo
 * @param {Array<number|null>} hi
 * @returns {{x: Array<number|null>, y: Array<number|null>}}
 */
export function bandPolygon(x, lo, hi) {
  const px = [], py = [];
  let start = -1;
  const close = end => {                   // the stretch [start, end)
    if (start < 0) return;
    if (end - start > 1) {
      if (px.length) { px.push(null); py.push(null); }
      for (let i = start; i < end; i++) { px.push(x[i]); py.push(hi[i]); }
      for (let i = end - 1; i >= start; i--) { px.push(x[i]); py.push(lo[i]); }
    }
    start = -1;
  };
  for (let i = 0; i < x.length; i++) {
    if (lo[i] === null || hi[i] === null) close(i);
    else if (start < 0) start = i;
  }
  close(x.length);
  return { x: px, y: py };
}

/**
 * The decimation for a range on a plot this wide: about 2 points per 3 pixels, never
 * coarser than ~25 points per second of a 10 s window, full resolution when zoomed in.
 */
export function bucketFor(range, widthPx) {
  const span = Math.max(1e-3, range[1] - range[0]);
  const buckets = Math.max(40, Math.min(150, Math.round((widthPx || 600) / 3)));
  return Math.max(0.002, span / buckets);
}
