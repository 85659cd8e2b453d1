// @ts-check
// Replay is a view: this tab alone shows a session (every chart and its 3D view), its live
// controls lock, and the timeline is the replay's (play/pause, scrubber with marks, speed,
// one "back to live"). Other tabs stay live.
import { api, errorText } from "./api.js";
import { emit, on, state } from "./bus.js";
import { $, $input, $select, el, fill, options, setText } from "./dom.js";
import { clock } from "./format.js";
import { notify } from "./notices.js";

/** @typedef {import('./stream-types.js').Replay} Replay */

const MARK_TITLES = { gait: "gait change", stop: "STOP", link_down: "link down", link_up: "link up", failsafe: "FAILSAFE", annotation: "note" };

export class ReplayView {
  /** @param {import('./board.js').Board} board */
  constructor(board) {
    this.board = board;
    this.info = null;              // GET /api/sessions/{id} of the session replayed
    this.scrubbing = false;
    this.position = 0;             // session time shown (from the samples)
    this.speeds = null;            // GET /api/replay/speeds: the server's bounds, default and choices
    this.loadSpeeds();
    $("live-back").addEventListener("click", () => this.stop());
    $("replay-play").addEventListener("click", () => this.togglePlay());
    $("replay-speed").addEventListener("change", e => this.call("/api/replay/speed", { speed: +/** @type {HTMLSelectElement} */ (e.target).value }));
    const scrub = $input("replay-scrub");
    scrub.addEventListener("input", () => { this.scrubbing = true; this.showTime(this.fromScrub()); });
    scrub.addEventListener("change", () => { this.scrubbing = false; this.seekTo(this.fromScrub()); });
    on("replay", m => this.onReplay(m));
    on("sample", m => { if (m.source === "replay" && m.session_s !== null) { this.position = m.session_s; this.showPosition(); } });
    // a lost connection keeps the replay: the server keeps it for this viewer's return (and
    // sends its state again then); a hello under a new id means it is gone
    on("hello", () => { if (!this.speeds) this.loadSpeeds(); if (!state.resumed && state.replay) this.ended(); });
  }

  /** The speed choices: the server's (its bounds are the rule; this select only offers them). */
  async loadSpeeds() {
    const res = await api("GET", "/api/replay/speeds");
    if (!res.ok || this.speeds) return;
    this.speeds = res.data;
    const sel = $select("replay-speed");
    const was = sel.value;
    options(sel, this.speeds.choices.map(s => [String(s), `${s}×`]), was || String(this.speeds.default));
    if (state.replay) sel.value = String(state.replay.speed);
  }

  async call(path, body = {}) {
    const res = await api("POST", path, { client_id: state.clientId, ...body });
    if (!res.ok) notify(`replay: ${errorText(res)}`, { kind: "warn" });
    return res;
  }

  /** Start replaying a session in this tab. */
  async play(id) {
    const speed = +$select("replay-speed").value;       // none before the choices load: the server's default
    const res = await this.call("/api/replay", { session_id: id, ...(speed ? { speed } : {}), start_s: 0 });
    if (!res.ok) return;
    const info = await api("GET", `/api/sessions/${id}`);
    this.info = info.ok ? info.data : null;
    this.drawMarks();
  }

  stop() { return this.call("/api/replay/stop"); }

  togglePlay() {
    const r = state.replay;
    if (!r) return;
    this.call(r.state === "playing" ? "/api/replay/pause" : "/api/replay/resume");
  }

  /** Seek by `ds` seconds (the arrow keys). */
  seekBy(ds) {
    const r = state.replay;
    if (!r) return;
    this.seekTo(Math.min(r.last_s - r.first_s, Math.max(0, this.position - r.first_s + ds)));
  }

  seekTo(fromStart) {
    return this.call("/api/replay/seek", { t_s: Math.max(0, fromStart) });
  }

  fromScrub() {
    const r = state.replay;
    return r ? (+$input("replay-scrub").value / 1000) * (r.last_s - r.first_s) : 0;
  }

  /** @param {Replay} m */
  onReplay(m) {
    const was = state.replay;
    if (m.state === "stopped") { this.ended(); return; }
    state.replay = m;
    if (!was || was.session_id !== m.session_id) {
      this.board.reset();                   // another robot time: a fresh history
      if (!this.info || this.info.id !== m.session_id) this.loadInfo(m.session_id);
    } else if (m.gap) {
      this.board.gap();
    }
    if (m.gap) this.position = m.position_s;
    $("timeline").hidden = false;
    setText($("replay-play"), m.state === "playing" ? "pause" : m.state === "ended" ? "play again" : "play");
    $("replay-play").setAttribute("aria-label", m.state === "playing" ? "pause the replay" : "play the replay");
    $select("replay-speed").value = String(m.speed);
    setText($("replay-name"), `replaying #${m.session_id} “${m.name}”${m.state === "ended" ? " (ended)" : m.state === "paused" ? " (paused)" : ""}`);
    this.showPosition();
    if (!was) emit("replay-state", true);
  }

  async loadInfo(id) {
    const info = await api("GET", `/api/sessions/${id}`);
    this.info = info.ok ? info.data : null;
    this.drawMarks();
  }

  ended() {
    const was = state.replay;
    state.replay = null;
    this.info = null;
    $("timeline").hidden = true;
    fill($("replay-marks"));
    if (was) {
      this.board.reset();                   // live again: the live robot's time
      emit("replay-state", false);
    }
  }

  showPosition() {
    const r = state.replay;
    if (!r || this.scrubbing) return;
    const span = (r.last_s - r.first_s) || 1;
    $input("replay-scrub").value = String(Math.round((1000 * (this.position - r.first_s)) / span));
    this.showTime(this.position - r.first_s);
  }

  showTime(fromStart) {
    const r = state.replay;
    if (r) setText($("replay-time"), `${clock(fromStart)} / ${clock(r.last_s - r.first_s)}`);
  }

  drawMarks() {
    const box = $("replay-marks");
    const info = this.info;
    if (!info || !info.duration_s) { fill(box); return; }
    const first = info.first_s || 0;
    fill(box, ...(info.marks || []).map(m => el("span", {
      class: `mark ${m.kind}`, title: `${clock(m.sess_s - first)}: ${m.label || MARK_TITLES[m.kind] || m.kind}`,
      style: { left: `${Math.max(0, Math.min(100, (100 * (m.sess_s - first)) / info.duration_s))}%` } })));
  }
}
