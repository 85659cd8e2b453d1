// @ts-check
// Runs side by side (the compare panel's second part): two or more sessions, and a what-if of
// the first, overlaid on one time axis: aligned by each run's start, by the robot's clock, or
// by an event of each run (a gait change, its first note, a mark) at 0, each shifted by an exact
// offset typed in; the cycle of each run folded by phase (mean ± sd); mean, RMS and peak over
// a range of the shared axis (typed in, or zoomed on the plot), per run, as a table or a CSV;
// and each run's predicted path (x-y, top down) within that range.
// The server computes (POST /api/compare/runs); this draws, once per answer.
import { api, errorText, token } from "./api.js";
import { on, state } from "./bus.js";
import { $, $input, $select, el, fill, options, say } from "./dom.js";
import { sig } from "./format.js";
import { band } from "./compare.js";
import { choiceBody, modelChoices } from "./model.js";
import { baseLayout, draw } from "./plots.js";
import { palette } from "./theme.js";

export const RUN_CHANNELS = [["ax", "forward accel., IMU (m/s²)"], ["p_ax", "forward accel., model (m/s²)"],
  ["ay", "lateral accel., IMU (m/s²)"], ["p_ay", "lateral accel., model (m/s²)"], ["gz", "yaw rate, IMU (rad/s)"],
  ["p_gz", "yaw rate, model (rad/s)"], ["p_speed", "speed, model (m/s)"], ["p_thrust", "thrust, model (N)"],
  ["p_heading", "heading, model (rad)"]];
const EVENTS = [["gait:0", "its 1st gait change"], ["gait:1", "its 2nd gait change"], ["gait:2", "its 3rd gait change"],
  ["note", "its first note"], ["mark:0", "its first mark"]];

export class Runs {
  constructor() {
    this.gen = 0;
    this.picked = [];                  // session ids, in the order picked
    this.result = null;
    options($select("runs-align"), [["event", "an event of each run"], ["session", "each run's start"], ["robot", "the robot's clock"]], "event");
    options($select("runs-event"), EVENTS, "gait:0");
    options($select("runs-channel"), RUN_CHANNELS, "ax");
    $("runs-align").addEventListener("change", () => { $select("runs-event").disabled = $select("runs-align").value !== "event"; });
    $("runs-go").addEventListener("click", () => this.run());
    $("runs-csv").addEventListener("click", () => this.csv());
    on("sessions", () => this.fillSessions());
    on("profiles", () => this.fillModels());
    this.fillModels();
  }

  message(text, kind = "") { say($("runs-msg"), text, kind); }

  fillModels() {
    const sel = $select("runs-whatif");
    const was = sel.value;
    options(sel, modelChoices({ extra: [["", "none"]] }));
    sel.value = [...sel.options].some(o => o.value === was) ? was : "";
  }

  fillSessions() {
    const done = state.sessions.filter(s => s.state !== "recording" && s.samples);
    this.picked = this.picked.filter(id => done.some(s => s.id === id));
    const box = $("runs-pick");
    fill(box, ...done.map(s => {
      const cb = el("input", { type: "checkbox", value: String(s.id), checked: this.picked.includes(s.id),
                               "aria-label": `overlay session ${s.id}` });
      cb.addEventListener("change", () => {
        this.picked = cb.checked ? [...this.picked, s.id] : this.picked.filter(id => id !== s.id);
        this.offsets();
      });
      return el("label", { class: "run-pick" }, cb, ` ${s.id}. ${s.name}`);
    }));
    if (!done.length) box.appendChild(el("span", { class: "note", text: "no finished sessions yet" }));
    this.offsets();
  }

  /** One exact offset (s) per run picked, kept while the run stays picked. */
  offsets() {
    const box = $("runs-offsets");
    const old = Object.fromEntries([...box.querySelectorAll("input")].map(i => [i.dataset.id, i.value]));
    fill(box, ...this.picked.map(id => el("label", { class: "note" }, `#${id} offset `,
      el("input", { type: "number", step: "any", value: old[id] || "0", class: "offset", dataset: { id: String(id) },
                    "aria-label": `offset of session ${id}, s` }), " s")));
  }

  /** The request body, or a reason it cannot be made. */
  async body() {
    if (!this.picked.length) return "pick one or more sessions";
    const whatIf = $select("runs-whatif").value;
    if (this.picked.length < 2 && !whatIf) return "pick two sessions, or one and a what-if";
    const align = $select("runs-align").value;
    let event = $select("runs-event").value;
    const offsets = Object.fromEntries([...$("runs-offsets").querySelectorAll("input")].map(i => [i.dataset.id, +i.value || 0]));
    const runs = [];
    for (const id of this.picked) {
      const run = { session_id: id, offset_s: offsets[id] || 0 };
      if (align === "event") {
        if (event === "note") {
          const info = await api("GET", `/api/sessions/${id}/annotations`);
          const first = info.ok ? info.data.annotations[0] : null;
          if (!first) return `session ${id} has no note to align on`;
          run.event = `annotation:${first.id}`;
        } else run.event = event;
      }
      runs.push(run);
    }
    if (whatIf) runs.push({ ...runs[0], what_if: choiceBody(whatIf) });
    const num = id => { const v = $input(id).value.trim(); return v === "" ? null : +v; };
    const channels = [...new Set([$select("runs-channel").value, "p_x", "p_y"])];    // and the path, for the x-y plot
    return { runs, align, channels, t0: num("runs-t0"), t1: num("runs-t1"), max_points: 1500 };
  }

  async run() {
    const body = await this.body();
    if (typeof body === "string") { this.message(body, "bad"); return; }
    const gen = ++this.gen;
    this.message("computing…");
    const res = await api("POST", "/api/compare/runs", body);
    if (gen !== this.gen) return;
    if (!res.ok) { this.message(errorText(res), "bad"); return; }
    this.message("");
    this.result = window.fintwinRuns = res.data;
    this.table(res.data);
    this.timePlot(res.data);
    this.foldPlot(res.data);
    this.pathPlot(res.data);
  }

  async csv() {
    const body = await this.body();
    if (typeof body === "string") { this.message(body, "bad"); return; }
    const res = await fetch("/api/compare/runs?format=csv", { method: "POST", body: JSON.stringify(body),
      headers: { "Content-Type": "application/json", ...(token ? { Authorization: "Bearer " + token } : {}) } });
    if (!res.ok) { this.message(`not exported: HTTP ${res.status}`, "bad"); return; }
    const url = URL.createObjectURL(await res.blob());
    const a = el("a", { href: url, download: "fintwin-runs.csv" });
    document.body.appendChild(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 1000);
  }

  table(r) {
    const ch = Object.keys(r.channels)[0];
    const rows = r.runs.map(run => {
      const s = run.stats[ch];
      const range = run.range.from === null ? "no samples in the range" : `${sig(run.range.from)} – ${sig(run.range.to)} s`;
      return el("tr", {}, el("th", { text: run.label }), el("td", { text: run.event ? run.event.label : r.align }),
        el("td", { text: range }), el("td", { text: String(s.n) }), el("td", { text: sig(s.mean) }),
        el("td", { text: sig(s.rms) }), el("td", { text: sig(s.peak) }));
    });
    fill($("runs-stats"), el("table", { class: "table" },
      el("thead", {}, el("tr", {}, ...["run", "zero at", "range", "n", "mean", "RMS", "peak"].map(t => el("th", { text: t })))),
      el("tbody", {}, ...rows)));
  }

  timePlot(r) {
    const p = palette();
    const colors = [p.meas, p.pred, ...p.other];
    const ch = Object.keys(r.channels)[0];
    const traces = r.runs.map((run, i) => ({ type: "scatter", mode: "lines", x: run.series.x, y: run.series.channels[ch],
      name: run.label, line: { color: colors[i % colors.length], width: 1.2, dash: run.model.what_if ? "dot" : "solid" } }));
    const shapes = [];
    r.runs.forEach((run, i) => run.marks.filter(m => m.kind === "gait" || m.kind === "annotation").forEach(m => shapes.push({
      type: "line", xref: "x", yref: "paper", x0: m.x, x1: m.x, y0: 0, y1: 1,
      line: { color: colors[i % colors.length], width: 1, dash: m.kind === "annotation" ? "dot" : "dash" } })));
    const axis = r.align === "robot" ? "robot time (s)" : r.align === "event" ? "time from each run's event (s)" : "time from each run's start (s)";
    /** @type {Object<string, *>} */
    const layout = { ...baseLayout(`${r.channels[ch]}: runs overlaid (zoom to choose the statistics' range)`, axis, ch), shapes };
    if (r.t0 !== null && r.t1 !== null) layout.xaxis = { ...layout.xaxis, range: [r.t0, r.t1] };
    const node = /** @type {PlotlyElement} */ ($("runs-time"));
    draw(node, traces, layout);
    if (!node.dataset.wired) {
      node.dataset.wired = "1";
      node.on("plotly_relayout", e => {
        if (e["xaxis.range[0]"] !== undefined) {
          $input("runs-t0").value = (+e["xaxis.range[0]"]).toFixed(3);
          $input("runs-t1").value = (+e["xaxis.range[1]"]).toFixed(3);
          this.run();
        } else if (e["xaxis.autorange"]) {
          $input("runs-t0").value = "";
          $input("runs-t1").value = "";
          this.run();
        }
      });
    }
  }

  /** The predicted path of each run (x-y, top down, equal axes) within the range. */
  pathPlot(r) {
    const p = palette();
    const colors = [p.meas, p.pred, ...p.other];
    const lo = r.t0 === null ? -Infinity : r.t0, hi = r.t1 === null ? Infinity : r.t1;
    const traces = r.runs.map((run, i) => {
      const keep = run.series.x.map(x => x !== null && x >= lo && x <= hi);
      return { type: "scatter", mode: "lines", name: run.label, x: run.series.channels.p_x.filter((_, k) => keep[k]),
               y: run.series.channels.p_y.filter((_, k) => keep[k]),
               line: { color: colors[i % colors.length], width: 1.5, dash: run.model.what_if ? "dot" : "solid" } };
    });
    const layout = baseLayout("the path of each run in the range (model, top down)", "x (m)", "y (m)");
    layout.yaxis = { ...layout.yaxis, scaleanchor: "x", scaleratio: 1 };
    draw($("runs-path"), traces, layout);
  }

  foldPlot(r) {
    const p = palette();
    const colors = [p.meas, p.pred, ...p.other];
    const ch = Object.keys(r.channels)[0];
    const traces = r.runs.flatMap((run, i) => band(run.fold.phase, run.fold.channels[ch].mean, run.fold.channels[ch].std,
      run.label, colors[i % colors.length], run.model.what_if ? "dot" : "solid"));
    draw($("runs-fold"), traces, baseLayout("the cycle of each run in the range (mean ± sd)", "phase of the fin beat", ch));
  }
}
