// @ts-check
// The gait lab: a map of the model's answer over two gait fields (a heatmap of one metric,
// every metric in the hover, infeasible cells crossed out, the robot's gait marked), a click
// loads that cell's gait into the sliders as a pending edit (sent only on "apply"), and
// "find the best gait" lands the optimizer's gait there the same way. Both are jobs on the
// server (202, then polled): their progress shows as "n of N, about T s left", with a cancel.
import { api, errorText } from "./api.js";
import { on, state } from "./bus.js";
import { $, $input, $select, el, fill, options, say, setClass, setText } from "./dom.js";
import { num, sig } from "./format.js";
import { cancel, follow, progressText, retryHint } from "./jobs.js";
import { baseLayout, draw } from "./plots.js";
import { palette } from "./theme.js";

const DEFAULT_X = { field: "freq_hz", lo: 0.5, hi: 2, n: 32 };
const DEFAULT_Y = { field: "gamma1_deg", lo: 30, hi: 90, n: 32 };

export class Lab {
  /** @param {import('./gait.js').GaitPanel} gait */
  constructor(gait) {
    this.gait = gait;
    this.metrics = [];
    this.objectives = [];        // GET /api/lab/metrics: objective_choices
    this.map = null;
    this.stale = false;
    this.available = null;      // null: not asked yet
    this.job = null;            // the job running (map or optimiser): one at a time per client
    for (const [spinner, id] of [["lab-spinner", "lab-cancel"], ["opt-spinner", "opt-cancel"]]) {
      $(spinner).after(el("button", { id, type: "button", hidden: true, text: "cancel",
                                       "aria-label": "cancel the job", on: { click: () => this.cancelJob() } }));
    }
    $("lab-form").addEventListener("submit", e => { e.preventDefault(); this.compute(); });
    $("lab-x").addEventListener("change", () => this.rangeFor("x"));
    $("lab-y").addEventListener("change", () => this.rangeFor("y"));
    $("lab-metric").addEventListener("change", () => { if (this.map) this.drawMap(); });
    $("opt-objective").addEventListener("change", () => this.showTarget());
    $("opt-run").addEventListener("click", () => this.optimize());
    on("gait-fields", fields => this.fillFields(fields));
    on("event", e => {
      if (e.kind === "model" && this.map) { this.stale = true; this.note(); }
      if (e.kind === "ack" && this.map) this.drawMap();
    });
  }

  message(text, kind = "") {
    say($("lab-msg"), text, kind);
  }

  /** Ask the server which metrics it has (once, when the panel first opens). */
  async load() {
    if (this.available !== null) return;
    const res = await api("GET", "/api/lab/metrics");
    this.available = res.ok;
    if (!res.ok) {
      this.message(res.status === 404 ? "the gait lab is not available on this server (no /api/lab)" : errorText(res), "bad");
      for (const id of ["lab-compute", "opt-run"]) { $(id).dataset.busy = "1"; /** @type {HTMLButtonElement} */ ($(id)).disabled = true; }
      return;
    }
    this.metrics = res.data.metrics;
    this.objectives = res.data.objective_choices;       // the optimiser's: name, label, its target's unit or null
    options($select("opt-objective"), this.objectives.map(o => [o.name, o.label]));
    this.showTarget();
    options($select("lab-metric"), this.metrics.map(m => [m.name, m.unit ? `${m.label} (${m.unit})` : m.label]), "speed_m_s");
  }

  /** The chosen objective, as the server describes it. */
  objective() {
    return (this.objectives || []).find(o => o.name === $select("opt-objective").value) || null;
  }

  /** The target's box, for an objective that takes one (its unit the server's). */
  showTarget() {
    const o = this.objective();
    $("opt-target-box").hidden = !(o && o.target);
    setText($("opt-target-unit"), o && o.target ? o.target : "");
  }

  fillFields(fields) {
    const items = fields.map(f => [f.name, f.unit ? `${f.label} (${f.unit === "deg" ? "°" : f.unit})` : f.label]);
    options($select("lab-x"), items, DEFAULT_X.field);
    options($select("lab-y"), items, DEFAULT_Y.field);
    for (const [axis, d] of /** @type {Array<[string, typeof DEFAULT_X]>} */ ([["x", DEFAULT_X], ["y", DEFAULT_Y]])) {
      $input(`lab-${axis}-lo`).value = String(d.lo);
      $input(`lab-${axis}-hi`).value = String(d.hi);
    }
  }

  rangeFor(axis) {
    const f = state.fields.find(x => x.name === $select(`lab-${axis}`).value);
    if (!f) return;
    $input(`lab-${axis}-lo`).value = f.min_open ? f.min + f.step : f.min;
    $input(`lab-${axis}-hi`).value = f.max_open ? f.max - f.step : f.max;
    for (const id of [`lab-${axis}-lo`, `lab-${axis}-hi`]) $input(id).step = f.step;
  }

  axis(a) {
    return { field: $select(`lab-${a}`).value, lo: +$input(`lab-${a}-lo`).value, hi: +$input(`lab-${a}-hi`).value,
             n: Math.max(2, Math.min(64, Math.round(+$input(`lab-${a}-n`).value || 32))) };
  }

  busy(spinner, button, on_) {
    $(spinner).hidden = !on_;
    $(button).dataset.busy = on_ ? "1" : "0";
    /** @type {HTMLButtonElement} */ ($(button)).disabled = on_ || !state.online;
  }

  /**
   * Start a job (POST answering 202) and follow it to its end: its progress in the message
   * line, a cancel button beside the spinner; its result, or null (the reason shown).
   */
  async run(path, body, what, spinner, button, cancelId) {
    this.busy(spinner, button, true);
    this.message(`${what}: starting…`);
    const res = await api("POST", path, body);
    if (!res.ok) {
      this.busy(spinner, button, false);
      this.message(errorText(res) + retryHint(res), "bad");
      return null;
    }
    this.job = res.data.job;
    $(cancelId).hidden = false;
    const out = await follow(this.job, j => {
      this.job = j;
      if (j.state === "running") this.message(`${what}: ${progressText(j.progress)}`);
    });
    this.job = null;
    $(cancelId).hidden = true;
    this.busy(spinner, button, false);
    if (out.error) { this.message(`${what}: ${errorText(out.error)}`, "bad"); return null; }
    const j = out.job;
    if (j.state === "cancelled") { this.message(`${what}: cancelled`); return null; }
    if (j.state !== "done") {
      this.message(`${what} failed: ${(j.error && j.error.msg) || "no reason given"}`, "bad");
      return null;
    }
    return j.result;
  }

  async cancelJob() {
    if (!this.job) return;
    const res = await cancel(this.job);
    if (!res.ok && res.status !== 404) this.message(errorText(res), "bad");
  }

  async compute() {
    await this.load();
    if (!this.available) return;
    const x = this.axis("x"), y = this.axis("y");
    if (x.field === y.field) { this.message("choose two different fields", "bad"); return; }
    const map = await this.run("/api/lab/map", { x, y, base: this.gait.base() }, "computing the map",
                               "lab-spinner", "lab-compute", "lab-cancel");
    if (!map) return;
    this.message("");
    this.map = map;
    this.stale = false;
    this.drawMap();
    this.note();
  }

  note() {
    const m = this.map;
    if (!m) return;
    const model = m.model ? (m.model.profile ? `profile ${m.model.profile} (${m.model.variant})` : m.model.variant) : "?";
    setText($("lab-note"), `computed with ${model} in ${num(m.elapsed_s, 1)} s` +
      (this.stale ? " · STALE: the model changed since; compute again" : "") + " · click a cell to load its gait (then apply)");
    setClass($("lab-note"), "stale", this.stale);
  }

  baseGait() {
    const b = this.map && this.map.base;
    return b && b.gait ? b.gait : b || this.gait.base();
  }

  drawMap() {
    const m = this.map;
    const metric = $select("lab-metric").value || Object.keys(m.metrics)[0];
    const info = Object.fromEntries(this.metrics.map(x => [x.name, x]));
    const names = Object.keys(m.metrics);
    const xs = m.x.values, ys = m.y.values;
    const p = palette();
    // every metric of a cell in its hover
    const custom = ys.map((_, j) => xs.map((__, i) => [...names.map(n => m.metrics[n][j][i]), m.why && m.why[j][i] ? m.why[j][i] : ""]));
    const lines = names.map((n, k) => `${info[n] ? info[n].label : n}: %{customdata[${k}]:.4~g}${info[n] && info[n].unit ? " " + info[n].unit : ""}`);
    const fieldLabel = f => { const d = state.fields.find(x => x.name === f); return d ? `${d.label} (${d.unit === "deg" ? "°" : d.unit || "-"})` : f; };
    const z = ys.map((_, j) => xs.map((__, i) => (m.feasible[j][i] ? m.metrics[metric][j][i] : null)));
    /** @type {{x: number[], y: number[], text: string[]}} */
    const cross = { x: [], y: [], text: [] };
    /** @type {{x: number[], y: number[]}} */
    const unsteady = { x: [], y: [] };
    ys.forEach((yv, j) => xs.forEach((xv, i) => {
      if (!m.feasible[j][i]) { cross.x.push(xv); cross.y.push(yv); cross.text.push(m.why[j][i] || "infeasible"); }
      else if (m.steady && !m.steady[j][i]) { unsteady.x.push(xv); unsteady.y.push(yv); }
    }));
    const shown = this.gait.base();
    const mu = info[metric];
    const traces = [
      { type: "heatmap", x: xs, y: ys, z, customdata: custom, colorscale: "Viridis", hoverongaps: false,
        colorbar: { title: { text: mu ? `${mu.label}${mu.unit ? " (" + mu.unit + ")" : ""}` : metric, side: "right" }, thickness: 12 },
        hovertemplate: `${m.x.field} %{x}<br>${m.y.field} %{y}<br>${lines.join("<br>")}<extra></extra>` },
      { type: "scatter", mode: "markers", x: cross.x, y: cross.y, text: cross.text, name: "infeasible",
        marker: { symbol: "x-thin-open", size: 7, color: p.hatch, line: { width: 1, color: p.hatch } },
        hovertemplate: "%{text}<extra>infeasible</extra>" },
      { type: "scatter", mode: "markers", x: unsteady.x, y: unsteady.y, name: "not steady in the time simulated",
        marker: { symbol: "circle-open", size: 5, color: p.muted }, hoverinfo: "skip" },
      { type: "scatter", mode: "markers", x: [shown[m.x.field]], y: [shown[m.y.field]], name: "the robot's gait",
        marker: { symbol: "star", size: 14, color: "#ffffff", line: { width: 1.5, color: "#000000" } },
        hovertemplate: "the robot's gait<extra></extra>" },
    ];
    const layout = baseLayout(`${mu ? mu.label : metric} over ${m.x.field} × ${m.y.field}`, fieldLabel(m.x.field), fieldLabel(m.y.field));
    layout.margin = { l: 56, r: 12, t: 26, b: 40 };
    layout.legend = { orientation: "h", x: 0, xanchor: "left", y: -0.18, yanchor: "top", font: { size: 10 } };
    draw($("lab-map"), traces, layout);
    const plot = /** @type {PlotlyElement} */ ($("lab-map"));
    if (!plot.dataset.clicks) {
      plot.dataset.clicks = "1";
      plot.on("plotly_click", ev => this.pick(ev));
    }
  }

  pick(ev) {
    const pt = ev && ev.points && ev.points.find(q => q.curveNumber === 0 || q.curveNumber === 1);
    if (!pt || !this.map) return;
    const gait = { ...this.baseGait(), [this.map.x.field]: pt.x, [this.map.y.field]: pt.y };
    this.gait.propose(gait, "the gait lab map");
    this.message(`loaded ${this.map.x.field} = ${sig(pt.x)} and ${this.map.y.field} = ${sig(pt.y)}: press “apply” in the gait panel to send it`);
  }

  async optimize() {
    await this.load();
    if (!this.available) return;
    const chosen = this.objective();
    if (!chosen) return;
    const body = { objective: chosen.name, seed: Math.round(+$input("opt-seed").value || 0) };
    if (chosen.target) body.target = +$input("opt-target").value;
    const x = this.axis("x"), y = this.axis("y");
    if ($input("opt-within").checked) body.within = { [x.field]: [x.lo, x.hi], [y.field]: [y.lo, y.hi] };
    if ($input("opt-fix").checked) {
      const shown = this.gait.base();
      body.fix = Object.fromEntries(Object.entries(shown).filter(([k]) => !(body.within && k in body.within)));
    }
    const r = await this.run("/api/lab/optimize", body, "searching", "opt-spinner", "opt-run", "opt-cancel");
    if (!r) return;
    this.gait.propose(r.gait, "the optimizer");
    this.message(`found in ${r.evaluations} evaluations (${num(r.elapsed_s, 1)} s): press “apply” in the gait panel to send it`);
    this.summary(r);
  }

  summary(r) {
    const info = Object.fromEntries(this.metrics.map(x => [x.name, x]));
    const names = Object.keys(r.metrics || {});
    const cell = (src, n) => el("td", { text: src && src.metrics ? sig(src.metrics[n], 3) : "-" });
    fill($("opt-summary"), el("table", { class: "table" },
      el("thead", {}, el("tr", {}, el("th", { text: "metric" }), el("th", { text: "found" }), el("th", { text: "current" }),
        el("th", { text: "grid best" }))),
      el("tbody", {}, ...names.map(n => el("tr", {},
        el("th", { text: info[n] ? `${info[n].label}${info[n].unit ? " (" + info[n].unit + ")" : ""}` : n }),
        el("td", { text: sig(r.metrics[n], 3) }), cell(r.current, n), cell(r.grid_best, n))))));
  }
}
