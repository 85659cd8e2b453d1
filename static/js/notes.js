// @ts-check
// Annotations: a time-stamped note on the session this tab shows (the one recording, live; the
// one replayed, in a replay). Key `n` (or the toolbar's "note" button) takes the time at once
// and asks for the text; saving needs control. The side panel lists the session's notes (a
// click seeks the replay there); every chart draws them as vertical lines (``chartNotes``,
// read by charts.js). The text is always text, never markup.
import { api, errorText } from "./api.js";
import { on, state } from "./bus.js";
import { dialog } from "./dialog.js";
import { $, el, fill, say, setText } from "./dom.js";
import { clock } from "./format.js";
import { notify } from "./notices.js";
import { allowed, applyPerms } from "./perms.js";

export const MAX_CHARS = 500;

/** The notes the charts draw: robot time (their x axis) and a label; `version` changes with them. */
export const chartNotes = {
  version: 0,
  /** @type {Array<{t_s: number, label: string}>} */ list: [],
};

export class Notes {
  /** @param {{seek: (s: number) => void}} replay - seek(seconds from the session's start) */
  constructor(replay) {
    this.replay = replay;
    this.sessionId = null;          // the session whose notes are listed
    this.info = null;               // {first_s} of that session
    this.notes = [];
    this.last = null;               // the newest sample shown: {t_s, session_s, source}
    this.gen = 0;
    $("note-add").addEventListener("click", () => this.begin());
    on("sample", m => { this.last = m; });
    on("status", () => this.follow());
    on("replay", () => this.follow());
    on("replay-state", () => this.follow());
    on("event", e => { if (e.kind === "annotation" && e.session_id === this.sessionId) this.load(); });
    on("hello", () => this.follow());
  }

  /** The session this tab shows: the replayed one, else the one recording (null: none). */
  shown() {
    if (state.replay) return state.replay.session_id;
    const r = state.status && state.status.recording;
    return r ? r.session_id : null;
  }

  follow() {
    const id = this.shown();
    if (id === this.sessionId) return;
    this.sessionId = id;
    this.load();
  }

  message(text, kind = "") { say($("notes-msg"), text, kind); }

  async load() {
    const gen = ++this.gen;
    const id = this.sessionId;
    if (id === null) { this.notes = []; this.info = null; this.draw(); return; }
    const res = await api("GET", `/api/sessions/${id}`);
    if (gen !== this.gen) return;
    if (!res.ok) { this.message(errorText(res), "bad"); return; }
    this.info = { first_s: res.data.first_s || 0 };
    this.notes = res.data.annotations || [];
    this.draw();
  }

  draw() {
    const ul = $("note-list");
    const id = this.sessionId;
    setText($("notes-title"), id === null ? "no session shown: record one, or replay one" :
      `session ${id}${state.replay ? " (replayed)" : " (recording)"}: ${this.notes.length} note(s)`);
    fill(ul, ...this.notes.map(a => this.item(a)));
    applyPerms(ul);
    chartNotes.list = this.notes.filter(a => a.t_s !== null).map(a => ({ t_s: a.t_s, label: `${a.author}: ${a.text}` }));
    chartNotes.version++;
  }

  item(a) {
    const first = this.info ? this.info.first_s : 0;
    const go = el("button", { type: "button", class: "link note-seek", text: `${clock(a.sess_s - first)} ${a.author}: ${a.text}`,
                              title: state.replay ? "seek the replay here" : "replay the session to seek here" });
    go.addEventListener("click", () => {
      if (state.replay && state.replay.session_id === a.session_id) this.replay.seek(Math.max(0, a.sess_s - first - 1));
    });
    const del = el("button", { type: "button", class: "small", text: "✕", "aria-label": "delete this note",
                               title: "delete this note (needs control)", dataset: { needs: "control" } });
    del.addEventListener("click", () => this.remove(a));
    return el("li", { dataset: { id: String(a.id) } }, go, del);
  }

  /** Key `n`: the time now, then the text. */
  async begin() {
    const id = this.shown();
    if (id === null) { notify("a note is kept with a session: start recording, or replay one", { kind: "warn" }); return; }
    if (!allowed().control) { notify("a note needs control: take control first", { kind: "warn" }); return; }
    const m = this.last;
    const at = state.replay
      ? (m && m.source === "replay" && m.session_s !== null ? { session_s: m.session_s } : { session_s: state.replay.position_s })
      : (m && m.source === "live" ? { t_s: m.t_s } : {});
    const where = at.session_s !== undefined ? `session time ${clock(at.session_s - (this.info ? this.info.first_s : 0))}`
      : at.t_s !== undefined ? `robot time ${at.t_s.toFixed(2)} s` : "now";
    const text = el("textarea", { name: "text", rows: 3, maxlength: MAX_CHARS, id: "note-text",
                                  placeholder: "what happened here (shown to everyone)" });
    const ok = await dialog({ title: `Note at ${where}`, body: [el("label", { class: "dialog-field" }, "note", text)],
      buttons: [{ label: "cancel", value: null }, { label: "save", value: "save", submit: true, kind: "primary" }],
      check: () => (!text.value.trim() ? "write something first" : text.value.length > MAX_CHARS ?
        `at most ${MAX_CHARS} characters` : null) });
    setTimeout(() => text.focus(), 0);
    if (ok !== "save") return;
    const res = await api("POST", `/api/sessions/${id}/annotations`, { text: text.value, ...at });
    if (!res.ok) { this.message(`not saved: ${errorText(res)}`, "bad"); return; }
    this.message("");
    if (id === this.sessionId) this.load();
  }

  async remove(a) {
    const res = await api("DELETE", `/api/sessions/${a.session_id}/annotations/${a.id}`);
    this.message(res.ok ? "" : `not deleted: ${errorText(res)}`, res.ok ? "" : "bad");
    if (res.ok) this.load();
  }
}

/**
 * Plotly shapes and labels for the notes within `range` (robot time): a dotted vertical line each.
 * @param {number[]} range
 * @param {string} color
 */
export function noteShapes(range, color) {
  const shapes = [], annotations = [];
  for (const n of chartNotes.list) {
    if (n.t_s < range[0] || n.t_s > range[1]) continue;
    shapes.push({ type: "line", xref: "x", yref: "paper", x0: n.t_s, x1: n.t_s, y0: 0, y1: 1,
                  line: { color, width: 1.2, dash: "dot" } });
    annotations.push({ x: n.t_s, xref: "x", y: 1, yref: "paper", yanchor: "top", xanchor: "left", showarrow: false,
                       text: "✎", hovertext: n.label.replace(/[<>&]/g, c => ({ "<": "&lt;", ">": "&gt;", "&": "&amp;" })[c]),
                       font: { size: 10, color } });
  }
  return { shapes, annotations };
}
