// @ts-check
// The gait panel follows the robot: its sliders show the gait the robot acked (whoever sent
// it). An edit is "pending" (marked, with the acked value's tick on the track) until the
// robot acks it or the server refuses it; a refusal names the slider that moved and the value
// refused ("refused frequency 3 Hz: ..."), highlights the field the server names, in the API's
// units, and goes when its cause does (the link back up, control back, another edit or ack).
// Edits go out at most 5 times a second, one request at a time, only the fields that changed.
// A gait loaded from the gait lab waits for "apply".
import { api, errorText, fieldErrors } from "./api.js";
import { mayChange, on, state } from "./bus.js";
import { $, el, say, setClass, setText } from "./dom.js";
import { num, stepDigits, withUnit } from "./format.js";
import { allowed } from "./perms.js";

/** @typedef {import('./stream-types.js').AckEvent} AckEvent */
/** @typedef {import('./stream-types.js').GaitState} GaitState */

const MIN_INTERVAL_MS = 200;     // at most 5 sends a second

export class GaitPanel {
  constructor() {
    this.fields = [];
    this.rows = {};
    /** @type {Object<string, number>|null} the gait the robot runs (null: none, after STOP or a pose) */
    this.acked = null;
    /** @type {Object<string, number>|null} the last gait acked, kept across STOP (FAILSAFE's resume) */
    this.lastAcked = null;
    this.defaults = {};
    this.pending = new Map();
    this.held = false;           // pending edits wait for "apply" (loaded from the gait lab)
    this.heldFrom = "";
    this.inFlight = false;
    this.lastSent = 0;
    this.timer = null;
    this.bad = null;             // {field, msg}: the field the last refusal named
    /** @type {{moved: Object<string, number>, cause: string, linkWasUp: boolean, at: number}|null} the last refusal: the edits refused, and
     * what would clear it ("link": the link is up again, "control": this viewer may change again, "value":
     * another edit or a gait acked) */
    this.refusal = null;
    this.edited = new Set();     // the fields the user moved since the last answer (not the whole gait sent)
    this.sent = 0;
    $("gait-apply").addEventListener("click", () => this.apply());
    $("gait-discard").addEventListener("click", () => this.discard());
    on("status", s => this.onStatus(s));
    on("event", e => { if (e.kind === "ack") this.onAck(e); });
    on("perm", can => { if (!can.live && this.pending.size && !this.held) { this.pending.clear(); this.render(); } });
  }

  /** Draw the sliders from GET /api/gait/fields (names, units, bounds, steps, defaults). */
  build(fields) {
    this.fields = fields;
    this.defaults = Object.fromEntries(fields.map(f => [f.name, f.default]));
    const box = $("gait-fields");
    box.replaceChildren();
    for (const f of fields) {
      const lo = f.min_open ? f.min + f.step : f.min, hi = f.max_open ? f.max - f.step : f.max;
      const unit = f.unit === "deg" ? "°" : f.unit;
      const range = `${f.min_open ? "(" : "["}${f.min}, ${f.max}${f.max_open ? ")" : "]"}${unit ? " " + unit : ""}`;
      const tip = `${f.label} (${f.name}): ${f.doc}. Range ${range}, step ${f.step}${unit ? " " + unit : ""}; default ${f.default}.`;
      const input = el("input", { id: `g-${f.name}`, name: f.name, type: "range", min: lo, max: hi, step: f.step,
                                  value: f.default, "aria-label": `${f.label} (${range})` });
      const out = el("output", { for: input.id });
      const tick = el("span", { class: "acked-tick", "aria-hidden": "true" });
      const mark = el("span", { class: "pending-mark", title: "pending: not acked yet", "aria-hidden": "true", text: "●" });
      const row = el("div", { class: "slider", title: tip, dataset: { field: f.name } },
        el("label", { for: input.id, text: f.label }), el("div", { class: "track" }, input, tick), out, mark);
      input.addEventListener("input", () => this.edit(f.name, +input.value));
      this.rows[f.name] = { f, input, out, tick, row, digits: stepDigits(f.step), lo, hi };
      box.appendChild(row);
    }
    this.render();
  }

  /** The gait the sliders start from: the acked one, else the last acked, else the defaults. */
  base() {
    return { ...this.defaults, ...(this.lastAcked || {}), ...(this.acked || {}) };
  }

  /** What the sliders show: the base with the pending edits. */
  shown() {
    const g = this.base();
    for (const [k, v] of this.pending) g[k] = v;
    return g;
  }

  edit(name, value) {
    this.pending.set(name, value);
    this.edited.add(name);
    if (this.refusal) this.clearRefusal();
    this.render();
    if (!this.held) this.pump();
  }

  /** Load a gait as pending edits that wait for "apply" (from the gait lab). */
  propose(gait, from) {
    const base = this.base();
    this.pending.clear();
    for (const [k, v] of Object.entries(gait)) {
      if (!(k in this.rows)) continue;
      if (Math.abs(v - base[k]) > this.rows[k].f.step / 2) this.pending.set(k, v);
    }
    this.held = this.pending.size > 0;
    this.heldFrom = from;
    this.bad = null;
    this.render();
  }

  apply() {
    this.held = false;
    this.render();
    this.pump();
  }

  discard() {
    this.pending.clear();
    this.held = false;
    this.render();
  }

  /** Send the pending edits when allowed (one request at a time, at most 5 a second). */
  pump() {
    clearTimeout(this.timer);
    if (this.inFlight || this.held || !this.pending.size) return;
    if (!allowed().live) return;
    const wait = this.lastSent + MIN_INTERVAL_MS - performance.now();
    if (wait > 0) { this.timer = setTimeout(() => this.pump(), wait); return; }
    const base = this.base();
    let body = {};
    for (const [k, v] of this.pending) if (Math.abs(v - base[k]) > 1e-9) body[k] = v;
    if (!Object.keys(body).length) { this.pending.clear(); this.render(); return; }
    // with no gait running the server starts from its defaults: send the whole gait shown
    if (!this.acked) body = this.shown();
    this.send(body);
  }

  /** PUT /api/gait with these fields (the server keeps the others as they are). */
  async send(body) {
    this.inFlight = true;
    this.lastSent = performance.now();
    this.sent++;
    const sentKeys = Object.keys(body);
    for (const k of sentKeys) if (this.rows[k]) this.rows[k].row.classList.add("sending");
    this.message(`sending ${sentKeys.length === this.fields.length ? "the gait" : sentKeys.join(", ")}…`, "");
    // the sliders the user moved (of what is sent: the whole gait when none runs)
    const moved = sentKeys.filter(k => this.edited.has(k));
    this.edited.clear();
    const res = await api("PUT", "/api/gait", body);
    this.inFlight = false;
    for (const k of sentKeys) if (this.rows[k]) this.rows[k].row.classList.remove("sending");
    if (res.ok) {
      this.setAcked(res.data.gait);
      this.clearRefusal(false);
      this.message(`acked: seq ${res.data.seq}, takes effect at robot t ${num(res.data.t_effective_s, 3)} s ` +
                   `(round trip ${num(res.data.rtt_ms, 0)} ms)`, "ok");
    } else {
      const errs = fieldErrors(res);
      const hit = errs.find(e => e.field in this.rows);
      this.bad = hit ? { field: hit.field, msg: hit.msg } : null;
      const refused = Object.fromEntries((moved.length ? moved : sentKeys).map(k => [k, body[k]]));
      const link = state.status && state.status.link;
      this.refusal = { moved: refused, cause: res.status === 503 || res.status === 504 ? "link"
        : res.status === 409 || res.status === 403 ? "control" : "value",
                       linkWasUp: !!link && link.state === "up", at: performance.now() };
      // the robot runs what it ran: the sliders go back to it
      this.pending.clear();
      this.held = false;
      const what = Object.entries(refused).filter(([k]) => this.rows[k])
        .map(([k, v]) => `${this.rows[k].f.label} ${withUnit(+v, this.rows[k].f.unit, this.rows[k].digits)}`).join(", ");
      const why = hit ? `${hit.field in refused && Object.keys(refused).length === 1 ? "" : `${this.rows[hit.field].f.label} (${hit.field}): `}${hit.msg}`
        : errorText(res);
      const back = Object.keys(refused).filter(k => this.rows[k]).map(k =>
        withUnit(this.base()[k], this.rows[k].f.unit, this.rows[k].digits)).join(", ");
      this.message(`refused ${what || "the gait"}: ${why}${back && this.acked ? ` (the robot runs ${back})` : ""}`, "bad");
    }
    this.render();
    if (this.pending.size) this.pump();
  }

  /** Re-send the last acked gait whole (after a FAILSAFE). */
  resume() {
    if (!this.lastAcked || this.inFlight) return;
    this.pending.clear();
    this.held = false;
    this.send({ ...this.lastAcked });
  }

  setAcked(gait) {
    this.acked = gait ? { ...gait } : null;
    if (gait) this.lastAcked = { ...gait };
    // pending edits the robot now runs are no longer pending
    for (const [k, v] of [...this.pending]) {
      if (this.acked && k in this.acked && Math.abs(this.acked[k] - v) <= this.rows[k].f.step / 2 && !this.held) {
        this.pending.delete(k);
      }
    }
    this.render();
  }

  /** @param {AckEvent} e */
  onAck(e) {
    if (e.command === "GAIT" && e.gait) {
      this.setAcked(e.gait);
      if (this.refusal && this.refusal.cause !== "control" && !this.inFlight) this.clearRefusal();   // the robot runs another gait
    }
    else if (e.command === "STOP" || e.command === "POSE") { this.acked = null; this.render(); }
  }

  /** @param {import('./stream-types.js').Status} s */
  onStatus(s) {
    const g = s.gait;
    const acked = g ? g.acked : null;
    const changed = JSON.stringify(acked) !== JSON.stringify(this.acked);
    if (changed && !this.inFlight) this.setAcked(acked);
    // a refusal goes with its cause: the link is up again, this viewer may change things again,
    // or the robot runs another gait (someone sent one)
    const r = this.refusal;
    const up = s.link && s.link.state === "up";
    if (r && r.cause === "link" && !up) r.linkWasUp = false;
    // (a link that was up when it answered 503 or 504, busy or slow, counts as back after 3 s)
    const linkBack = up && (!r || !r.linkWasUp || performance.now() - r.at > 3000);
    if (r && !this.inFlight && (r.cause === "link" && linkBack
        || r.cause === "control" && mayChange() || r.cause === "value" && changed && acked)) this.clearRefusal();
  }

  /** Forget the last refusal: its slider marks, and its message (unless `message` is false). */
  clearRefusal(message = true) {
    const had = this.refusal !== null || this.bad !== null;
    this.refusal = null;
    this.bad = null;
    if (had && message && $("gait-msg").classList.contains("bad")) this.message("", "");
    this.render();
  }

  message(text, kind = "") {
    say($("gait-msg"), text, kind);
  }

  render() {
    const base = this.base(), shown = this.shown();
    for (const [name, r] of Object.entries(this.rows)) {
      const v = shown[name];
      const pending = this.pending.has(name);
      if (!pending || document.activeElement !== r.input) r.input.value = v;   // never fight a drag
      setText(r.out, withUnit(+v, r.f.unit, r.digits));
      setClass(r.row, "pending", pending);
      setClass(r.row, "bad", !!this.bad && this.bad.field === name);
      r.row.dataset.acked = String(base[name]);
      r.tick.hidden = !pending;
      r.tick.style.left = `${(100 * (base[name] - r.lo)) / ((r.hi - r.lo) || 1)}%`;
      r.row.querySelector(".pending-mark").title = pending ? `pending: the robot runs ${withUnit(base[name], r.f.unit, r.digits)}` : "";
      if (this.bad && this.bad.field === name) r.row.dataset.error = this.bad.msg; else delete r.row.dataset.error;
      const refused = this.refusal && name in this.refusal.moved;     // the slider that moved, and what it asked
      setClass(r.row, "refused", !!refused);
      if (refused) r.row.dataset.refused = String(this.refusal?.moved[name]); else delete r.row.dataset.refused;
    }
    const box = $("gait-pending");
    box.hidden = !this.held;
    setText($("gait-pending-text"), this.held
      ? `${this.pending.size} change(s) from ${this.heldFrom} wait: ${[...this.pending.keys()].join(", ")}` : "");
    setClass($("gait-section"), "has-pending", this.pending.size > 0);
    setClass($("gait-section"), "no-gait", !this.acked);
  }
}

/** The gait state beside the title: the robot's state and phase, never frozen during an outage. */
export function gaitState(s, stale) {
  const g = s && s.gait;
  const link = s && s.link;
  const up = link && link.state === "up";
  let text, cls;
  if (!state.online) { text = "server lost"; cls = "stale"; }
  else if (!up) { text = `no data (link ${link ? link.state : "none"})`; cls = "stale"; }
  else if (stale) { text = `${g.robot_state || "?"}: no data`; cls = "stale"; }
  else {
    const rs = g.robot_state || "?";
    text = rs === "RUN" && g.phase !== null ? `RUN · phase ${num(g.phase, 2)}` : rs;
    cls = rs === "FAILSAFE" ? "bad" : rs === "RUN" ? "ok" : "";
  }
  const badge = $("gait-state");
  setText(badge, text);
  badge.className = "badge " + cls;
}
