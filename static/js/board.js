// @ts-check
// The live (or replayed) charts: the rings they read, the one shared robot-time range, the
// charts' own pause and zoom, gaps, staleness, and the drawing budget. One clock: every chart
// that shows something new is drawn in the same animation frame with the same range (a round,
// at most ~8 a second, only when the budget allows), so at every frame every chart shows the
// same time; a slow page draws rounds less often and with fewer points, never another range.
// Also the header's consistency indicator (the estimator's innovations against their band).
import { emit, on, state } from "./bus.js";
import { bucketFor, Chart } from "./charts.js";
import { $, el, setClass, setText } from "./dom.js";
import { FIELD_BY_ID, FIELDS } from "./fields.js";
import { num, sig } from "./format.js";
import { Ring } from "./ring.js";
import { onThemeChange } from "./theme.js";

/** @typedef {import('./stream-types.js').Sample} Sample */
/** @typedef {import('./stream-types.js').Fins} Fins */
/** @typedef {import('./stream-types.js').Status} Status */

// e_*: the estimate (model.estimator) and its standard deviation; headings unwrapped, in degrees
const SAMPLE_COLUMNS = ["ax", "ay", "gz", "p_ax", "p_ay", "p_gz", "thrust", "speed", "power",
  "e_speed", "e_speed_sd", "p_head", "e_head", "e_head_sd"];
// every other field a chart may plot (fields.js), after them in the same ring
const EXTRA_FIELDS = FIELDS.filter(f => !SAMPLE_COLUMNS.includes(f.id));
for (const f of EXTRA_FIELDS) if (!f.get) throw new Error(`field ${f.id} has no column`);
const FIN_COLUMNS = ["l1", "l2", "l3", "r1", "r2", "r3"];
const SAMPLE_GAP_S = 0.1;      // consecutive samples further apart than this (robot time): a gap
const FIN_GAP_S = 0.35;        // $FIN comes at 10 Hz
const ROUND_MS = 125;            // the charts at most 8 times a second (all of them in one frame)
const MIN_DETAIL = 0.3;          // a slow page's decimation: down to 30% of the points of a smooth one
const DRAW_SHARE = 0.25;         // of the page's time for drawing charts, when frames run late
const DRAW_COST = 2.5;           // a draw's style, layout and paint cost more than its script time again
const SMOOTH_MS = 40;            // frames this short (25 fps and more): draw freely
const STALE_MS = 1000;
const EST = "#2ca02c";                      // the estimate's line, and its ±2σ band
const EST_BAND = "rgba(44, 160, 44, 0.22)";
const RAD_DEG = 180 / Math.PI;
// an added field's line: palette keys (charts.js), the IMU's blue and the model's orange first
const CUSTOM_COLOURS = ["meas", "pred", "other0", "other1", "other2", "other3", "other4", "other5", "resid"];

/** An angle made continuous sample by sample (the nearest turn to the last one); NaN stays NaN. */
export class Unwrap {
  constructor() { this.last = NaN; this.turns = 0; }
  reset() { this.last = NaN; this.turns = 0; }
  /** @param {number} a - radians */
  next(a) {
    if (!Number.isFinite(a)) return NaN;
    if (Number.isFinite(this.last)) this.turns -= Math.round((a - this.last) / (2 * Math.PI));
    this.last = a;
    return a + 2 * Math.PI * this.turns;
  }
}

export const stats = window.fintwinStats = {
  fps: 0, frames: 0, samples: 0, fins: 0, draws: 0, drawMs: 0, messages: 0, gaps: 0, hello: null,
  /** @type {Sample | null} */ lastSample: null,
  rounds: 0,        // frames in which the charts were drawn (every chart with something new, one range)
  detail: 1,        // the last round's share of a smooth page's points (MIN_DETAIL..1)
  maxRoundMs: 0,    // the costliest round's script time (ms): the budget's largest overshoot
  /** @type {Object<string, {draws: number, ms: number}>} per chart (its element's id) */ byChart: {},
};

export class Board {
  constructor() {
    this.samples = new Ring([...SAMPLE_COLUMNS, ...EXTRA_FIELDS.map(f => f.id)], 1 << 15);   // 327 s at 100 Hz
    this.fins = new Ring(FIN_COLUMNS, 1 << 12);
    this.windowS = 10;
    this.paused = false;
    this.pausedRange = null;     // the shared range while paused (the user may zoom it)
    this.lastSampleWall = 0;
    this.stale = false;
    this.staleText = "";
    this.themeStamp = 0;
    this.lastRound = -Infinity;
    this.budget = 0;             // ms of drawing this page can afford now (see frame())
    this.lastFrame = performance.now();
    this.frameMs = 16;           // frame interval, smoothed
    const s = this.samples, f = this.fins;
    const col = (ring, name) => { const c = ring.cols[ring.index[name]]; return slot => c[slot]; };
    const diff = (a, b) => { const ca = s.cols[s.index[a]], cb = s.cols[s.index[b]]; return slot => ca[slot] - cb[slot]; };
    const band = (v, sd) => {
      const cv = s.cols[s.index[v]], cs = s.cols[s.index[sd]];
      return [slot => cv[slot] - 2 * cs[slot], slot => cv[slot] + 2 * cs[slot]];
    };
    const estimated = (id, title, unit, e, sd, p) => new Chart($(id), { title, yTitle: unit, ring: s, traces: [
      { name: "estimate ±2σ", color: EST_BAND, value: col(s, e), band: band(e, sd), group: "est" },
      { name: "estimate", color: EST, value: col(s, e), legend: false, group: "est" },
      { name: "open loop", color: "pred", value: col(s, p), dash: "dot" },
    ] });
    this.headings = { pred: new Unwrap(), est: new Unwrap() };
    const channel = (id, title, unit, m, p) => new Chart($(id), { title, yTitle: unit, ring: s, traces: [
      { name: "IMU", color: "meas", value: col(s, m) },
      { name: "model", color: "pred", value: col(s, p) },
      { name: "IMU − model", color: "resid", value: diff(m, p), residual: true },
    ] });
    /** @type {Chart[]} the built-in charts, in the default order (their keys: the element's id without "chart-") */
    this.builtin = [
      new Chart($("chart-fins"), { title: "servo angles (solid left, dotted right)", yTitle: "angle (°)", ring: f, traces:
        FIN_COLUMNS.map((c, i) => ({ name: `θ${(i % 3) + 1}`, value: col(f, c), color: ["#1f77b4", "#2ca02c", "#9467bd"][i % 3],
                                     dash: i < 3 ? "solid" : "dot", legend: i < 3, group: `j${i % 3}` })) }),
      channel("chart-ax", "forward acceleration", "a_x (m/s²)", "ax", "p_ax"),
      channel("chart-ay", "lateral acceleration", "a_y (m/s²)", "ay", "p_ay"),
      channel("chart-gz", "yaw rate", "ω_z (rad/s)", "gz", "p_gz"),
      new Chart($("chart-thrust"), { title: "model: thrust and speed", yTitle: "thrust (N)", y2Title: "speed (m/s)",
        ring: s, traces: [
          { name: "thrust", color: "pred", value: col(s, "thrust") },
          { name: "speed", color: "#2ca02c", value: col(s, "speed"), y2: true },
        ] }),
      estimated("chart-speed", "speed: estimate ±2σ, open loop", "speed (m/s)", "e_speed", "e_speed_sd", "speed"),
      estimated("chart-heading", "heading: estimate ±2σ, open loop", "heading (°)", "e_head", "e_head_sd", "p_head"),
    ];
    for (const c of this.builtin) { c.key = c.el.id.replace(/^chart-/, ""); c.baseSpecs = c.specs; }
    /** @type {Chart[]} the charts shown, in their order (built-in and added ones): the ones drawn */
    this.charts = [...this.builtin];
    this.customs = 0;            // added charts so far (their element ids: chart-custom-N)
    /** @type {Map<HTMLElement, Chart>} */
    this.byEl = new Map(this.charts.map(c => [c.el, c]));
    for (const c of this.charts) { c.init(); this.tools(c); }
    const { ro, io } = this.observe();
    this.ro = ro;
    this.io = io;
    this.wire();
    this.fitGrid();
    onThemeChange(() => { this.themeStamp++; });
    setupConsistency();
  }

  // --- data ------------------------------------------------------------------------------------
  /** @param {Sample} m */
  onSample(m) {
    stats.samples++;
    stats.lastSample = m;
    const a = m.meas.accel_m_s2, g = m.meas.gyro_rad_s, p = m.pred, e = m.est || null;
    if (m.t_s < this.samples.lastT - 1e-9) { this.headings.pred.reset(); this.headings.est.reset(); }   // a new history
    this.samples.push(m.t_s, [a[0], a[1], g[2],
      p ? p.accel_m_s2[0] : NaN, p ? p.accel_m_s2[1] : NaN, p ? p.gyro_rad_s[2] : NaN,
      p ? p.thrust_N : NaN, p ? p.speed_m_s : NaN, p ? p.power_W : NaN,
      e ? e.speed_m_s : NaN, e ? e.speed_std_m_s : NaN,
      RAD_DEG * this.headings.pred.next(p ? p.heading_rad : NaN),
      RAD_DEG * this.headings.est.next(e ? e.heading_rad : NaN), e ? RAD_DEG * e.heading_std_rad : NaN,
      ...EXTRA_FIELDS.map(f => /** @type {(m: Sample) => number} */ (f.get)(m))], SAMPLE_GAP_S);
    this.lastSampleWall = performance.now();
  }

  /** @param {Fins} m */
  onFins(m) {
    stats.fins++;
    this.fins.push(m.t_s, [...m.left_deg, ...m.right_deg], FIN_GAP_S);
  }

  /** The data jumps here (a link drop, a reconnect, a replay's seek): every chart breaks. */
  gap() {
    stats.gaps++;
    this.samples.markGap();
    this.fins.markGap();
  }

  /** A new source (a replay starts, or back to live): the history is another robot time. */
  reset() {
    this.samples.clear();
    this.fins.clear();
    this.headings.pred.reset();
    this.headings.est.reset();
    this.lastSampleWall = 0;
    if (this.paused) this.setPaused(false);
  }

  /** The newest robot time of either ring (the shared range ends there). */
  end() {
    return Math.max(this.samples.lastT, this.fins.lastT);
  }

  range() {
    if (this.paused && this.pausedRange) return this.pausedRange;
    const end = this.end();
    if (!Number.isFinite(end)) return [0, this.windowS];
    return [end - this.windowS, end];
  }

  // --- the charts' own pause, window, zoom, residuals -------------------------------------------
  setPaused(p) {
    this.paused = p;
    this.pausedRange = p ? this.range() : null;
    for (const c of this.everyChart()) {
      c.hover = p;
      if (!p) c.yRange = null;
    }
    setText($("charts-pause"), p ? "resume charts" : "pause charts");
    $("charts-pause").setAttribute("aria-pressed", String(p));
    setClass(document.body, "charts-paused", p);
  }

  setWindow(s) {
    this.windowS = s;
    if (this.paused && this.pausedRange) this.pausedRange = [this.pausedRange[1] - s, this.pausedRange[1]];
  }

  wire() {
    $("charts-pause").addEventListener("click", () => this.setPaused(!this.paused));
    $("window").addEventListener("change", e => this.setWindow(+/** @type {HTMLSelectElement} */ (e.target).value));
    $("residuals").addEventListener("change", e => {
      for (const c of this.everyChart()) c.showResidual = /** @type {HTMLInputElement} */ (e.target).checked;
    });
    for (const c of this.charts) this.listen(c);
    on("chart-gap", () => this.gap());
  }

  /** The charts shown and the built-in ones hidden. */
  everyChart() {
    return new Set([...this.builtin, ...this.charts]);
  }

  /** A zoom (or pan) on any chart pauses the charts and sets every chart's range. @param {Chart} c */
  listen(c) {
    /** @type {PlotlyElement} */ (c.el).on("plotly_relayout", ev => this.onZoom(c, ev));
  }

  // --- which charts, with which fields (a layout: layouts.js) ---------------------------------
  /** The charts shown and the fields each has (a built-in chart: the fields added to it); `id`,
   * the element's, says which added chart an entry is (setCharts keeps it).
   * @returns {Array<{chart: string, fields: string[], id?: string}>} */
  chartEntries() {
    return this.charts.map(c => ({ chart: c.key, fields: [...c.fields], id: c.el.id }));
  }

  /** Show these charts in this order, each with these fields; built-in charts not named are
   * hidden, added charts not named are removed. Entries are trusted (layouts.js checks them).
   * @param {Array<{chart: string, fields: string[], id?: string}>} entries */
  setCharts(entries) {
    const grid = $("grid");
    const keep = new Set();
    /** @type {Chart[]} */
    const shown = [];
    for (const { chart, fields, id } of entries) {
      let c = chart === "custom" ? this.charts.find(o => o.key === "custom" && o.el.id === id) || null
        : this.builtin.find(b => b.key === chart) || null;
      if (chart !== "custom" && !c) continue;
      if (!c) c = this.addChart();
      else if (keep.has(c)) continue;
      keep.add(c);
      this.setFields(c, fields);
      shown.push(c);
    }
    for (const c of this.charts) if (!keep.has(c)) this.dropChart(c);
    for (const c of shown) {
      const cell = /** @type {HTMLElement} */ (c.el.parentElement);
      cell.hidden = false;
      grid.appendChild(cell);                 // in the layout's order, after the 3D view
    }
    this.charts = shown;
    this.fitGrid();
  }

  /** A new, empty chart at the end of the grid (its fields: setFields). */
  addChart() {
    const id = `chart-custom-${++this.customs}`;
    const plot = el("div", { id, class: "chart" });
    $("grid").appendChild(el("div", { class: "cell custom" }, plot));
    const c = new Chart(plot, { title: "", yTitle: "", ring: this.samples, traces: [] });
    c.key = "custom";
    c.baseSpecs = [];
    c.showResidual = /** @type {HTMLInputElement} */ ($("residuals")).checked;
    c.hover = this.paused;
    c.init();
    this.tools(c);
    this.byEl.set(plot, c);
    this.ro.observe(plot);
    this.io.observe(plot);
    this.listen(c);
    if (this.stale) /** @type {HTMLElement} */ (plot.parentElement).dataset.stale = this.staleText;
    return c;
  }

  /** A chart's "fields" button (layouts.js answers its clicks). @param {Chart} c */
  tools(c) {
    /** @type {HTMLElement} */ (c.el.parentElement).appendChild(el("div", { class: "chart-tools" },
      el("button", { type: "button", class: "small chart-fields", text: "fields",
                     title: "the fields this chart shows (or remove it)", "aria-label": `fields of the chart ${c.el.id}` })));
  }

  /** A built-in chart is hidden (it comes back with its layout); an added one goes. @param {Chart} c */
  dropChart(c) {
    const cell = /** @type {HTMLElement} */ (c.el.parentElement);
    if (c.key !== "custom") { cell.hidden = true; this.setFields(c, []); return; }
    this.ro.unobserve(c.el);
    this.io.unobserve(c.el);
    this.byEl.delete(c.el);
    Plotly.purge(c.el);
    cell.remove();
  }

  /** A chart's fields (fields.js ids): an added chart shows them alone, a built-in one beside its own.
   * @param {Chart} c @param {string[]} ids */
  setFields(c, ids) {
    const fields = ids.map(id => FIELD_BY_ID.get(id)).filter(f => f !== undefined);
    c.fields = fields.map(f => f.id);
    const col = this.samples.cols;
    const colours = c.key === "custom" ? CUSTOM_COLOURS : CUSTOM_COLOURS.slice(2);
    const units = [...new Set(fields.map(f => f.unit))];
    // two units: the second on the right-hand axis (an added chart); more: all on one, each named
    const y2Unit = c.key === "custom" && units.length === 2 ? units[1] : null;
    const added = fields.map((f, i) => {
      const values = col[this.samples.index[f.id]];
      return { name: c.key === "custom" && units.length <= 2 ? f.label : `${f.label} (${f.unit})`,
               color: colours[i % colours.length], value: slot => values[slot], y2: f.unit === y2Unit,
               dash: c.key === "custom" ? "solid" : "dashdot" };
    });
    c.specs = [...c.baseSpecs, ...added];
    if (c.key === "custom") {
      c.title = fields.map(f => f.label).join(", ");
      c.yTitle = units.length > 2 ? "mixed units (see the legend)" : units[0] || "";
      c.y2Title = y2Unit;
    }
    c.el.dataset.fields = c.fields.join(" ");         // for scripts and tests
    c.invalidate();
  }

  /** As many grid rows as the charts shown need (the 3D view takes two cells, four enlarged). */
  fitGrid() {
    const n = this.charts.length;
    const grid = $("grid");
    grid.style.setProperty("--rows", String(Math.max(3, Math.ceil((n + 2) / 3))));
    grid.style.setProperty("--rows-big", String(Math.max(4, Math.ceil((n + 4) / 3))));
  }

  onZoom(chart, ev) {
    if (!ev) return;
    const x0 = ev["xaxis.range[0]"], x1 = ev["xaxis.range[1]"];
    const xr = ev["xaxis.range"];
    const y0 = ev["yaxis.range[0]"], y1 = ev["yaxis.range[1]"];
    if (x0 !== undefined || xr) {
      if (!this.paused) this.setPaused(true);
      this.pausedRange = xr ? [+xr[0], +xr[1]] : [+x0, +x1];
    }
    if (y0 !== undefined) chart.yRange = [+y0, +y1];
    if (ev["xaxis.autorange"] || ev["yaxis.autorange"]) {        // a double click: the whole window again
      chart.yRange = null;
      if (this.paused) { const end = this.pausedRange ? this.pausedRange[1] : this.end(); this.pausedRange = [end - this.windowS, end]; }
    }
  }

  // --- sizes and visibility ----------------------------------------------------------------
  observe() {
    /** @type {Map<Element, DOMRectReadOnly> | null} */
    let pending = null;
    const ro = new ResizeObserver(entries => {
      pending = pending || new Map();
      for (const e of entries) pending.set(e.target, e.contentRect);
      requestAnimationFrame(() => {
        if (!pending) return;
        for (const [node, rect] of pending) {
          const c = this.byEl.get(/** @type {HTMLElement} */ (node));
          if (c) { c.width = Math.round(rect.width); c.height = Math.round(rect.height); }
        }
        pending = null;
      });
    });
    const io = new IntersectionObserver(entries => {
      for (const e of entries) { const c = this.byEl.get(/** @type {HTMLElement} */ (e.target)); if (c) c.visible = e.isIntersecting; }
    });
    for (const c of this.charts) { ro.observe(c.el); io.observe(c.el); }
    return { ro, io };
  }

  // --- each animation frame ------------------------------------------------------------------
  frame(now) {
    this.checkStale(now);
    // a budget of drawing time that accrues with the page's time: a slow, busy machine draws
    // each chart less often instead of dropping frames
    const dt = Math.min(500, now - this.lastFrame);
    this.lastFrame = now;
    this.frameMs += (dt - this.frameMs) * 0.1;
    this.budget = Math.min(60, this.budget + dt * (this.frameMs < SMOOTH_MS ? 1 : DRAW_SHARE));
    if (document.hidden || document.fullscreenElement || this.budget <= 0) return;   // nothing of this is seen
    if (now - this.lastRound < ROUND_MS) return;
    // one range for every chart in this frame; a page whose frames run late draws fewer points
    const range = this.range();
    const detail = this.frameMs < SMOOTH_MS ? 1 : Math.max(MIN_DETAIL, SMOOTH_MS / this.frameMs);
    let drew = 0;
    const round0 = performance.now();
    for (const c of this.charts) {
      const t0 = performance.now();
      if (!c.draw(range, bucketFor(range, (c.width - 62) * detail), this.themeStamp)) continue;
      const spent = performance.now() - t0;
      stats.drawMs += spent;
      const by = stats.byChart[c.el.id] || (stats.byChart[c.el.id] = { draws: 0, ms: 0 });
      by.draws++;
      by.ms += spent;
      this.budget -= spent * DRAW_COST;
      c.lastDraw = now;
      stats.draws++;
      drew++;
    }
    if (drew) {
      this.lastRound = now;
      stats.rounds++;
      stats.detail = detail;
      stats.maxRoundMs = Math.max(stats.maxRoundMs, performance.now() - round0);
    }
  }

  /** No sample for over a second (and none expected to stop: a paused replay is not stale). */
  checkStale(now) {
    const r = state.replay;
    const quiet = r && r.state !== "playing";
    const stale = !quiet && state.online && this.samples.length > 0 && now - this.lastSampleWall > STALE_MS
      || !state.online && this.samples.length > 0;
    if (stale !== this.stale) {
      this.stale = stale;
      setClass(document.body, "data-stale", stale);
      emit("stale", stale);
    }
    if (stale) {
      const s = this.lastSampleWall ? (now - this.lastSampleWall) / 1000 : 0;
      const text = !state.online ? "server lost" : `no data for ${num(s, 0)} s`;
      if (text !== this.staleText) {
        this.staleText = text;
        for (const c of this.everyChart()) /** @type {HTMLElement} */ (c.el.parentElement).dataset.stale = text;
      }
    }
  }
}

/** Readouts beside the charts: robot time, phase, speed, power (greyed when stale). */
export function readouts(board) {
  const box = $("readouts");
  let last = 0;
  return now => {
    if (now - last < 250) return;
    last = now;
    const m = stats.lastSample;
    if (!m) { setText(box, "no samples yet"); return; }
    const p = m.pred, e = m.est || null;
    const src = m.source === "replay" ? `replay ${num(m.session_s, 1)} s · ` : "";
    const speed = e ? `speed ${num(e.speed_m_s, 3)} ± ${num(e.speed_std_m_s, 3)} m/s (open loop ${num(p ? p.speed_m_s : NaN, 3)})`
      : `speed ${num(p ? p.speed_m_s : NaN, 3)} m/s`;
    setText(box, `${src}robot t ${num(m.t_s, 2)} s · phase ${m.phase === null ? "-" : num(m.phase, 2)} · ` +
      (p ? `${speed} · thrust ${num(p.thrust_N, 3)} N · power ${num(p.power_W, 3)} W`
         : "no prediction (send a gait)"));
    setClass(box, "stale", board.stale);
  };
}

const SHORT = { accel_x: "ax", accel_y: "ay", gyro_z: "yaw" };     // as the fidelity beside it names them
const VERDICT_CLASS = { "consistent": "ok", "overconfident noise": "warn", "model mismatch": "bad" };
const CONSISTENCY_HELP = "The estimator's innovations (IMU minus what it expected: forward and lateral acceleration, " +
  "yaw rate) against the spread it predicted for them, over the fidelity window. NIS: the mean normalised " +
  "innovation squared, 3 when the noise model is right; [lo-hi]: its chi-square 95% band for this many samples. " +
  "consistent: inside the band. model mismatch: above it (the robot does not do what the model says). " +
  "overconfident noise: below it (the noise model is more pessimistic than the robot). " +
  "A channel beyond 4σ for 2 s of robot time is in fault, named here and in the events.";

/** The consistency indicator's text and class for a status: "consistent · NIS 3.1 [2.6-3.5]", and
 * " · fault: ax, yaw" while channels are in fault (the class is then "bad" whatever the verdict).
 * @param {Status|null} s
 * @returns {{text: string, kind: string, verdict: string}} */
export function consistencyText(s) {
  const c = s && s.fidelity ? s.fidelity.consistency : null;
  if (!c) return { text: "NIS: -", kind: "", verdict: "" };
  const faults = c.faults && c.faults.length ? ` · fault: ${c.faults.map(ch => SHORT[ch] || ch).join(", ")}` : "";
  return { text: `${c.verdict} · NIS ${sig(c.mean_nis, 2)} [${sig(c.lo, 2)}-${sig(c.hi, 2)}]${faults}`,
           kind: c.faults && c.faults.length ? "bad" : VERDICT_CLASS[c.verdict] || "", verdict: c.verdict };
}

/** The header's indicator follows every status (twice a second). */
function setupConsistency() {
  const box = $("consistency");
  box.title = CONSISTENCY_HELP;
  on("status", /** @param {Status} s */ s => {
    const { text, kind, verdict } = consistencyText(s);
    setText(box, text);
    for (const k of ["ok", "warn", "bad"]) setClass(box, k, k === kind);
    if (box.dataset.verdict !== verdict) box.dataset.verdict = verdict;
  });
}
