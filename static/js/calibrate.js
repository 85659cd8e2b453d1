// @ts-check
// Calibration: fit model parameters to a recorded session (a job on the server; its progress
// and report arrive as `fit` messages), the report (fitted values with 95% intervals, RMSE
// before and after on the fitted and the held-out data, warnings), the residual over the
// session and the phase-folded IMU against the model before and after; "save as profile",
// and deleting a saved profile. Also the header's live fidelity.
import { api, errorText, fieldErrors } from "./api.js";
import { on, state } from "./bus.js";
import { fillSessionSelect, mids } from "./compare.js";
import { ask, confirmDialog } from "./dialog.js";
import { $, $input, $select, el, fill, options, say, setText } from "./dom.js";
import { num, pct, sig } from "./format.js";
import { progressText } from "./jobs.js";
import { loadProfiles, PROFILE_HINT, PROFILE_NAME } from "./model.js";
import { notify } from "./notices.js";
import { allowed, applyPerms } from "./perms.js";
import { baseLayout, clearPlot, draw } from "./plots.js";
import { palette } from "./theme.js";

/** @typedef {import('./stream-types.js').Fit} Fit */
/** @typedef {import('./stream-types.js').Fidelity} Fidelity */

const CHANNELS = [["accel_x", "forward accel.", "m/s²"], ["accel_y", "lateral accel.", "m/s²"], ["yaw_rate", "yaw rate", "rad/s"]];

/** The header's live fidelity: "fit ax r=0.97 rmse 0.05 · ay ... · yaw ...". @param {Fidelity|null} f */
export function fidelityText(f) {
  if (!f) return "fit: - (no prediction to compare)";
  const part = (label, c) => `${label} r=${c && c.correlation !== null ? num(c.correlation, 2) : "-"} rmse ${c ? sig(c.rmse, 2) : "-"}`;
  return `fit ${part("ax", f.accel_x)} · ${part("ay", f.accel_y)} · ${part("yaw", f.yaw_rate)}`;
}

export class Calibrate {
  constructor() {
    this.sessionId = null;
    this.job = null;              // the job shown (running or done)
    this.shownReport = null;
    this.shown = null;            // the report shown, whose profile line follows the profiles list
    this.listedSince = false;     // whether a list of profiles came after it was shown (or saved)
    this.relists = 0;             // fetches of that list asked for (only the newest counts)
    this.ticker = null;           // while a fit runs: its status line's clock
    /** @type {{id: string, t: number} | null} */
    this.since = null;            // {id, t}: when this page first saw the running fit (its clock)
    $("fit-form").addEventListener("submit", e => { e.preventDefault(); this.start(); });
    $("fit-cancel").addEventListener("click", () => this.cancel());
    $("fit-session").addEventListener("change", e => { this.sessionId = +/** @type {HTMLSelectElement} */ (e.target).value || null; this.latest(); });
    on("sessions", () => this.fillSessions());
    $("profile-delete").addEventListener("click", () => this.deleteProfile());
    on("profiles", () => { this.fillFrom(); this.fillProfiles(); this.reportAction(); });
    // a profile saved or deleted anywhere (another tab, a fit, a script): every tab's lists follow
    on("event", e => { if (e.kind === "profiles") loadProfiles(); });
    on("fit", m => this.onFit(m));
    on("status", s => setText($("fidelity"), fidelityText(s.fidelity)));
    this.fillFrom();
    this.fillProfiles();
  }

  message(text, kind = "") {
    say($("fit-msg"), text, kind);
  }

  fillSessions() {
    this.sessionId = fillSessionSelect($select("fit-session"), this.sessionId);
  }

  fillFrom() {
    const sel = $select("fit-from");
    const was = sel.value;
    options(sel, [["", "the better variant for the session"],
      { group: "variants", options: state.variants.map(v => [v, v]) },
      { group: "profiles", options: state.profiles.length ? state.profiles.map(p => [p.name, p.name]) : [["-", "no profiles yet", true]] }]);
    const kept = [...sel.options].some(o => o.value === was);
    sel.value = kept ? was : "";
    if (!kept && was && was !== "-") this.message(`profile ${was} is gone: a fit now starts from the better variant for the session`, "bad");
  }

  /** The saved profiles, to delete one. */
  fillProfiles() {
    const sel = $select("profile-pick");
    const was = sel.value;
    const names = state.profiles.map(p => p.name);
    options(sel, names.length ? names.map(n => [n, n]) : [["", "no profiles yet"]]);
    if (names.includes(was)) sel.value = was;
    $("profile-delete").dataset.busy = names.length ? "0" : "1";
    applyPerms($("fit-form"));
  }

  async deleteProfile() {
    const name = $select("profile-pick").value;
    if (!name) return;
    const predicting = state.status && state.status.model && state.status.model.profile === name;
    const ok = await confirmDialog({ title: "Delete the profile?", ok: "delete", danger: true,
      text: `Profile “${name}” is deleted for good.` + (predicting ? " It predicts now: the prediction keeps its parameters." : "") });
    if (!ok) return;
    const res = await api("DELETE", `/api/profiles/${encodeURIComponent(name)}`);
    this.message(res.ok ? `profile ${name} deleted` : `not deleted: ${errorText(res)}`, res.ok ? "" : "bad");
    if (!res.ok) loadProfiles();          // deleted, the server's profiles event reloads every tab's lists
  }

  /** Open on a session (from the session list). */
  show(id) {
    this.sessionId = id;
    this.fillSessions();
    $select("fit-session").value = String(id);
    this.latest();
  }

  /** The session's latest fit, if one ran since the server started. */
  async latest() {
    if (!this.sessionId) return;
    const res = await api("GET", `/api/sessions/${this.sessionId}/fit`);
    if (res.ok) this.onFit(res.data.job);
    else { this.job = null; this.progress(null); this.shown = null; fill($("fit-report")); this.clearPlots(); }
  }

  params() {
    const names = [.../** @type {NodeListOf<HTMLInputElement>} */ ($("fit-form").querySelectorAll("input[name=param]:checked"))].map(i => i.value);
    for (const extra of $input("fit-extra").value.split(/[,\s]+/)) if (extra.trim()) names.push(extra.trim());
    return [...new Set(names)];
  }

  async start() {
    const id = this.sessionId;
    if (!id) { this.message("choose a session first", "bad"); return; }
    const params = this.params();
    if (!params.length) { this.message("choose at least one parameter", "bad"); return; }
    const body = { params, holdout: +$input("fit-holdout").value };
    if ($select("fit-from").value) body.from = $select("fit-from").value;
    const save = $input("fit-save").value.trim();
    if (save) {
      if (!PROFILE_NAME.test(save)) { this.message(`profile name: ${PROFILE_HINT}`, "bad"); return; }
      if (!allowed().control) { this.message("saving a profile needs control (fit without a name, save it after)", "bad"); return; }
      body.save = save;
    }
    this.message("starting…");
    const res = await api("POST", `/api/sessions/${id}/fit`, body);
    if (!res.ok) {
      const errs = fieldErrors(res);
      const hit = errs.find(e => e.field === "params");
      this.message(hit ? `parameter ${params[hit.path[1]] ?? ""}: ${hit.msg}` : errorText(res), "bad");
      return;
    }
    this.message("");
    this.onFit(res.data.job);
  }

  async cancel() {
    if (!this.job) return;
    const res = await api("DELETE", `/api/sessions/${this.job.session_id}/fit`);
    if (!res.ok) this.message(errorText(res), "bad");
  }

  /** @param {Fit} m */
  onFit(m) {
    if (!m || m.session_id === null || m.session_id !== this.sessionId) return;      // another session's, or the live refit's
    this.job = m;
    this.progress(m);
    if (m.state === "done" && m.report && this.shownReport !== m.job_id) {
      this.shownReport = m.job_id;
      this.report(m.report);
    }
    if (m.state === "failed") this.message(`the fit failed: ${m.error || "no reason given"}`, "bad");
    if (m.state === "cancelled") this.message("cancelled");
  }

  progress(m) {
    const bar = $("fit-progress");
    const running = !!m && m.state === "running";
    bar.hidden = !running;
    /** @type {HTMLButtonElement} */ ($("fit-cancel")).disabled = !running;
    $("fit-start").dataset.busy = running ? "1" : "0";
    applyPerms($("fit-form"));
    const p = m && m.progress;
    // the time so far by this page's clock (the server's may differ), from when it first saw the job
    if (running && (!this.since || this.since.id !== m.job_id)) {
      this.since = { id: m.job_id, t: Date.now() / 1000 - ((p && p.elapsed_s) || 0) };
    }
    const since = running ? Date.now() / 1000 - /** @type {{t: number}} */ (this.since).t : undefined;
    setText($("fit-status"), !m ? "" : running
      ? `fitting: ${progressText(p, since)}`
      : m.state === "done" ? `done in ${num(m.report && m.report.elapsed_s, 1)} s` : m.state);
    // between the job's reports (the first may take long: the model compiles), the time so far moves on
    if (running && !this.ticker) this.ticker = setInterval(() => { if (this.job) this.progress(this.job); }, 1000);
    if (!running && this.ticker) { clearInterval(this.ticker); this.ticker = null; }
  }

  report(r) {
    const fitted = Object.entries(r.fitted || {});
    // a value the warnings name (at a bound, a bias beyond a sensor's, not identifiable) is marked in its row
    const flagged = name => (r.warnings || []).filter(w => w.startsWith(`${name} = `) || w.includes(`${name} and `) || w.includes(`${name}, `));
    const valueRows = fitted.map(([name, v]) => {
      const [lo, hi] = v.ci95 || [null, null];
      const half = lo !== null && hi !== null ? (hi - lo) / 2 : null;
      const flags = flagged(name);
      const note = flags.some(w => w.includes("bound")) ? "⚠ at a bound" : flags.some(w => w.includes("plausibly")) ? "⚠ beyond a sensor's bias"
        : flags.length ? "⚠ see the warnings" : "";
      return el("tr", { class: note ? "warn" : "", title: flags.join("\n") }, el("th", { text: name }), el("td", { text: sig(v.value, 4) }),
        el("td", { text: half === null ? "-" : `± ${sig(half, 2)}` }), el("td", { text: `[${sig(lo, 3)}, ${sig(hi, 3)}]` }),
        el("td", { text: v.method || "jacobian" }), el("td", { class: "note", text: note }));
    });
    const rmse = (part, set, ch) => r[part] && r[part][set] ? r[part][set][ch] : null;
    const rmseRows = CHANNELS.map(([ch, label, unit]) => {
      const cut = (set) => {
        const b = rmse("before", set, ch), a = rmse("after", set, ch);
        return b && a !== null ? pct(1 - a / b) : "-";
      };
      return el("tr", {}, el("th", { text: `${label} (${unit})` }),
        el("td", { text: sig(rmse("before", "fit", ch)) }), el("td", { text: sig(rmse("after", "fit", ch)) }), el("td", { text: cut("fit") }),
        el("td", { text: sig(rmse("before", "holdout", ch)) }), el("td", { text: sig(rmse("after", "holdout", ch)) }), el("td", { text: cut("holdout") }));
    });
    this.shown = r;
    this.listedSince = false;
    fill($("fit-report"),
      el("table", { class: "table" }, el("caption", { text: `fitted (from ${r.from}, holdout ${pct(r.holdout)})` }),
        el("thead", {}, el("tr", {}, el("th", { text: "parameter" }), el("th", { text: "value" }), el("th", { text: "95%" }), el("th", { text: "interval" }),
          el("th", { text: "method" }), el("th", { text: "" }))),
        el("tbody", {}, ...valueRows)),
      el("table", { class: "table" }, el("caption", { text: "RMSE before → after" }),
        el("thead", {}, el("tr", {}, el("th", { text: "channel" }), el("th", { text: "fit: before" }), el("th", { text: "after" }), el("th", { text: "cut" }),
          el("th", { text: "holdout: before" }), el("th", { text: "after" }), el("th", { text: "cut" }))),
        el("tbody", {}, ...rmseRows)),
      (r.warnings || []).length ? el("ul", { class: "warnings" }, ...r.warnings.map(w => el("li", { text: w }))) : null,
      el("div", { class: "row", id: "fit-report-action" }));
    this.reportAction();
    this.relist(r);
    this.plots(r);
  }

  /** Fetch the profiles afresh; from then on a profile the report names and the list lacks is
   * one deleted (a fit saved under a name is listed before its report arrives). */
  async relist(r) {
    const asked = ++this.relists;
    await loadProfiles();
    if (this.shown !== r || asked !== this.relists) return;       // another report, or a newer fetch
    this.listedSince = true;
    this.reportAction();
  }

  /** Under the report: the profile it was saved as, or (never saved, or that profile since
   * deleted) the button that saves it. */
  reportAction() {
    const r = this.shown, row = document.getElementById("fit-report-action");
    if (!r || !row) return;
    const gone = !!r.profile && this.listedSince && !state.profiles.some(p => p.name === r.profile);
    const saveBtn = r.profile && !gone ? null
      : el("button", { type: "button", class: "primary", text: "save as profile", dataset: { needs: "control" } });
    if (saveBtn) saveBtn.addEventListener("click", () => this.saveProfile(r));
    fill(row, gone ? el("span", { class: "note", text: `was saved as profile ${r.profile}, since deleted` }) : null,
      r.profile && !gone ? el("span", { class: "note", text: `saved as profile ${r.profile}` }) : saveBtn);
    applyPerms($("fit-report"));
  }

  async saveProfile(r) {
    const name = await ask({ title: "Save the fit as a profile", label: "profile name", pattern: PROFILE_NAME, hint: PROFILE_HINT,
      text: "The fitted model is kept by this name; the model box can then predict with it.", ok: "save" });
    if (!name) return;
    const session = state.sessions.find(s => s.id === r.session_id);
    const res = await api("POST", "/api/profiles", { fintwin_profile: 1, name, params: r.params, fit: r, notes: "",
      source: { session_id: r.session_id, session_name: session ? session.name : null } });
    if (!res.ok) { this.message(`not saved: ${errorText(res)}`, "bad"); return; }
    notify(`profile ${name} saved`);
    r.profile = name;
    this.listedSince = false;
    this.reportAction();
    this.relist(r);
  }

  clearPlots() {
    clearPlot($("fit-residual"));
    clearPlot($("fit-fold"));
  }

  /** The residual over the session and the folded cycle, before and after (two what-ifs). */
  async plots(r) {
    const id = r.session_id;
    const from = r.from;
    const isVariant = state.variants.includes(from);
    const before = isVariant ? { variant: from } : { profile: from };
    // the fitted parameters are whole (every option flag too): the base variant adds nothing to them
    const after = { ...(isVariant ? { variant: from } : {}), params: r.params };
    const [data, cmp, wb, wa] = await Promise.all([
      api("GET", `/api/sessions/${id}/data?max_points=1500`), api("GET", `/api/sessions/${id}/compare`),
      api("POST", `/api/sessions/${id}/whatif?max_points=1500`, before),
      api("POST", `/api/sessions/${id}/whatif?max_points=1500`, after)]);
    if (!data.ok || !wb.ok || !wa.ok) {
      this.message(`plots: ${errorText([data, wb, wa].find(x => !x.ok))}`, "bad");
      return;
    }
    const bias = r.fitted && r.fitted["bias.accel_x_m_s2"] ? r.fitted["bias.accel_x_m_s2"].value : 0;
    const p = palette();
    const d = data.data, meas = mids(d.channels.ax);
    const residual = (w, b) => {
      const pred = mids(w.what_if.pred_ax);
      const sameGrid = w.what_if.t_s.length === d.t_s.length;
      return meas.map((m, i) => (m === null || !sameGrid || pred[i] === null ? null : m - pred[i] - b));
    };
    draw($("fit-residual"), [
      { type: "scatter", mode: "lines", x: d.t_s, y: residual(wb.data, 0), name: `before (${from})`, line: { color: p.pred, width: 1 } },
      { type: "scatter", mode: "lines", x: d.t_s, y: residual(wa.data, bias), name: "after (with the fitted IMU bias)", line: { color: p.other[0], width: 1 } },
    ], baseLayout("forward acceleration residual, IMU − model", "session time (s)", "a_x residual (m/s²)"));
    const f = cmp.ok ? cmp.data.folding : null;
    const fb = wb.data.folding, fa = wa.data.folding;
    const traces = [];
    if (f) traces.push({ type: "scatter", mode: "lines", x: f.phase, y: f.mean_0, name: "IMU", line: { color: p.meas, width: 2 } });
    if (fb) traces.push({ type: "scatter", mode: "lines", x: fb.phase, y: fb.mean_1, name: "before", line: { color: p.pred, width: 2 } });
    if (fa) traces.push({ type: "scatter", mode: "lines", x: fa.phase, y: fa.mean_1.map(v => (v === null ? null : v + bias)),
                          name: "after", line: { color: p.other[0], width: 2, dash: "dot" } });
    draw($("fit-fold"), traces, baseLayout("one fin beat, phase-folded", "phase of the fin beat", "a_x (m/s²)"));
  }
}
