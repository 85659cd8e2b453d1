// @ts-check
// The comparison of a recorded session with the model: per channel RMSE, correlation and
// peak ratios; the stroke-phase folding; the session in time with a what-if (a variant OR a
// profile) and the video tracks. Static plots: drawn once per answer.
import { api, download, errorText } from "./api.js";
import { on, state } from "./bus.js";
import { $, $select, el, fill, options, say } from "./dom.js";
import { clock, num, sig } from "./format.js";
import { choiceBody, modelChoices } from "./model.js";
import { baseLayout, draw } from "./plots.js";
import { palette } from "./theme.js";

const CHANNELS = [["accel_x", "forward accel.", "m/s²"], ["accel_y", "lateral accel.", "m/s²"], ["yaw_rate", "yaw rate", "rad/s"]];

/** Midpoints of a decimated {min, max} channel. */
export function mids(ch) {
  return ch.min.map((v, i) => (v === null || ch.max[i] === null ? null : (v + ch.max[i]) / 2));
}

/** Band traces (mean ± sd) and the mean line. */
export function band(x, mean, std, name, color, dash = "solid") {
  const up = mean.map((m, i) => (m === null ? null : m + (std ? std[i] : 0)));
  const lo = mean.map((m, i) => (m === null ? null : m - (std ? std[i] : 0)));
  const out = [];
  if (std) {
    out.push({ type: "scatter", x, y: up, mode: "lines", line: { width: 0, color }, showlegend: false, hoverinfo: "skip" });
    out.push({ type: "scatter", x, y: lo, mode: "lines", line: { width: 0, color }, fill: "tonexty",
               fillcolor: color + "33", showlegend: false, hoverinfo: "skip" });
  }
  out.push({ type: "scatter", x, y: mean, mode: "lines", name, line: { color, width: 2, dash } });
  return out;
}

/** Fill a select with the finished sessions that hold samples; keep ``current`` chosen if it
 * is still there, else choose the newest. Returns the session chosen (or null). */
export function fillSessionSelect(sel, current) {
  const done = state.sessions.filter(s => s.state !== "recording" && s.samples);
  options(sel, done.length ? done.map(s => [String(s.id), `${s.id}. ${s.name}`]) : [["", "no sessions", true]]);
  if (current && done.some(s => s.id === current)) {
    sel.value = String(current);
    return current;
  }
  return done.length ? done[0].id : null;
}

export class Compare {
  constructor() {
    this.sessionId = null;
    this.gen = 0;
    $("compare-run").addEventListener("click", () => this.run());
    $("compare-session").addEventListener("change", e => { this.sessionId = +/** @type {HTMLSelectElement} */ (e.target).value || null; });
    $("compare-csv").addEventListener("click", async () => {
      if (!this.sessionId) return;
      const err = await download(`/api/sessions/${this.sessionId}/export?format=csv&table=comparison`);
      this.message(err ? `not exported: ${err}` : "", err ? "bad" : "");
    });
    on("sessions", () => this.fillSessions());
    on("profiles", () => this.fillModels());
    this.fillModels();
  }

  message(text, kind = "") {
    say($("compare-msg"), text, kind);
  }

  fillSessions() {
    this.sessionId = fillSessionSelect($select("compare-session"), this.sessionId);
  }

  fillModels() {
    const sel = $select("whatif-model");
    const was = sel.value;
    options(sel, modelChoices({ extra: [["", "nothing: the recorded prediction only"]] }));
    sel.value = [...sel.options].some(o => o.value === was) ? was : "";
  }

  /** Open on a session (from the session list). */
  show(id) {
    this.sessionId = id;
    this.fillSessions();
    $select("compare-session").value = String(id);
    this.run();
  }

  async run() {
    const id = this.sessionId;
    if (!id) { this.message("choose a session", "bad"); return; }
    const gen = ++this.gen;
    const whatIf = $select("whatif-model").value;
    this.message("comparing…");
    const [rec, wi, info, data] = await Promise.all([
      api("GET", `/api/sessions/${id}/compare`),
      whatIf ? api("POST", `/api/sessions/${id}/whatif`, choiceBody(whatIf)) : Promise.resolve(null),
      api("GET", `/api/sessions/${id}`),
      api("GET", `/api/sessions/${id}/data?max_points=1500`)]);
    if (gen !== this.gen) return;
    if (!rec.ok) { this.message(errorText(rec), "bad"); return; }
    if (wi && !wi.ok) { this.message(`what-if: ${errorText(wi)}`, "bad"); }
    else this.message("");
    const w = wi && wi.ok ? wi.data : null;
    this.metrics(rec.data, w);
    this.fold(rec.data, w);
    const tracks = [];
    for (const t of info.ok ? info.data.tracks || [] : []) {
      const tr = await api("GET", `/api/sessions/${id}/tracks/${t.id}`);
      if (tr.ok) tracks.push({ name: t.name, points: tr.data.points });
    }
    if (gen !== this.gen) return;
    this.timePlot(rec.data, w, data.ok ? data.data : null, tracks);
  }

  metrics(c, w) {
    const head = el("tr", {}, el("th", { text: "channel" }), el("th", { text: "RMSE" }), el("th", { text: "r" }),
      el("th", { text: "peak ratio" }), w ? el("th", { text: "what-if RMSE" }) : null, w ? el("th", { text: "what-if r" }) : null);
    const rows = CHANNELS.map(([key, label, unit]) => {
      const o = c.channels && c.channels[key] ? c.channels[key].overall : null;
      const wo = w && w.channels && w.channels[key] ? w.channels[key].overall : null;
      return el("tr", {}, el("th", { text: `${label} (${unit})` }), el("td", { text: sig(o && o.rmse) }),
        el("td", { text: num(o && o.correlation, 3) }), el("td", { text: num(o && o.peak_ratio, 2) }),
        w ? el("td", { text: sig(wo && wo.rmse) }) : null, w ? el("td", { text: num(wo && wo.correlation, 3) }) : null);
    });
    const segs = c.channels && c.channels.accel_x ? c.channels.accel_x.segments.length : (c.segments || []).length;
    const model = c.model ? (c.model.profile || c.model.variant) : "-";
    // each video track's speed against the predicted speed
    const tracks = (c.tracks || []).map(t => el("p", { class: "note", text: `video “${t.name}”, speed against the ` +
      `predicted: RMSE ${sig(t.speed && t.speed.rmse)} m/s, r ${num(t.speed && t.speed.correlation, 3)}, mean ` +
      `${sig(t.video_mean_speed_m_s)} m/s filmed, ${sig(t.predicted_mean_speed_m_s)} m/s predicted` }));
    fill($("compare-metrics"),
      el("p", { class: "note", text: `#${c.session_id} “${c.name}” · recorded with ${model} · ${segs} gait segment(s)` +
        (w ? ` · what-if: ${w.model.profile || w.model.variant}` : "") }),
      el("table", { class: "table" }, el("thead", {}, head), el("tbody", {}, ...rows)), ...tracks);
  }

  fold(c, w) {
    const f = c.folding;
    const p = palette();
    if (!f) { draw($("compare-fold"), [], baseLayout("phase folding: no gait segment long enough", "phase", "a_x (m/s²)")); return; }
    const traces = [...band(f.phase, f.mean_0, f.std_0, "IMU", p.meas), ...band(f.phase, f.mean_1, f.std_1, "model", p.pred)];
    const wf = w && w.folding;
    if (wf) traces.push(...band(wf.phase, wf.mean_1, null, `what-if (${w.model.profile || w.model.variant})`, p.other[0], "dot"));
    draw($("compare-fold"), traces, baseLayout(`forward acceleration by phase, ${clock(f.start_s)}–${clock(f.end_s)} (mean ± sd)`,
      "phase of the fin beat", "a_x (m/s²)"));
  }

  timePlot(c, w, d, tracks) {
    const p = palette();
    const traces = [];
    if (d && d.t_s.length) {
      traces.push({ type: "scatter", x: d.t_s, y: mids(d.channels.ax), name: "IMU", mode: "lines", line: { color: p.meas, width: 1 } });
      traces.push({ type: "scatter", x: d.t_s, y: mids(d.channels.p_ax), name: "model (recorded)", mode: "lines", line: { color: p.pred, width: 1 } });
    }
    if (w && w.what_if) {
      traces.push({ type: "scatter", x: w.what_if.t_s, y: mids(w.what_if.pred_ax), name: "what-if", mode: "lines",
                    line: { color: p.other[0], width: 1, dash: "dot" } });
    }
    for (const t of tracks) {
      traces.push({ type: "scatter", x: t.points.t_s, y: t.points.a_forward_m_s2, name: `video: ${t.name}`, mode: "lines",
                    line: { color: p.other[1], width: 1.5 } });
    }
    draw($("compare-time"), traces, baseLayout("forward acceleration over the session", "session time (s)", "a_x (m/s²)"));
  }
}
