// @ts-check
// Sessions: record (needs control, live), the list (names and notes are text, never markup),
// replay for this viewer alone, export (file names from the server), compare, and the
// session's own dialog: rename, notes, a video track, delete (need control).
import { api, download, errorText } from "./api.js";
import { emit, on, state } from "./bus.js";
import { confirmDialog, dialog } from "./dialog.js";
import { $, $input, el, fill, say, setText } from "./dom.js";
import { clock } from "./format.js";
import { notify } from "./notices.js";
import { allowed, applyPerms } from "./perms.js";

/** @typedef {import('./stream-types.js').SessionEvent} SessionEvent */
/** @typedef {import('./stream-types.js').RecordingState} RecordingState */

export class Sessions {
  /** @param {{play: (id: number) => Promise<void>, compare: (id: number) => void, fit: (id: number) => void}} actions */
  constructor(actions) {
    this.actions = actions;
    this.gen = 0;
    this.reloadTimer = null;
    $("record").addEventListener("click", () => this.toggleRecord());
    $("session-name").addEventListener("keydown", e => { if (e.key === "Enter") { e.preventDefault(); this.toggleRecord(); } });
    on("status", s => this.onStatus(s));
    on("event", e => { if (e.kind === "session") this.reloadSoon(); });
    on("hello", () => this.load());
  }

  message(text, kind = "") {
    say($("sessions-msg"), text, kind);
  }

  reloadSoon() {
    clearTimeout(this.reloadTimer);
    this.reloadTimer = setTimeout(() => this.load(), 150);
  }

  async load() {
    const gen = ++this.gen;                     // only the newest answer is drawn
    const res = await api("GET", "/api/sessions");
    if (gen !== this.gen) return;
    const ul = $("session-list");
    if (!res.ok) { fill(ul, el("li", { class: "note", text: errorText(res) })); return; }
    state.sessions = res.data.sessions;
    emit("sessions", state.sessions);
    fill(ul, ...state.sessions.map(s => this.item(s)));
    if (!state.sessions.length) ul.appendChild(el("li", { class: "note", text: "no sessions yet: record one" }));
    applyPerms(ul);
  }

  item(s) {
    const done = s.state !== "recording";
    const flag = s.state === "recording" ? " ● recording" : s.state === "interrupted" ? " (interrupted)"
      : s.cut_reason ? " (cut)" : "";
    const button = (text, aria, needs, fn, cls = "") => {
      const b = el("button", { type: "button", class: `small ${cls}`, text, "aria-label": aria, title: aria,
                               dataset: { needs } });
      b.addEventListener("click", fn);
      return b;
    };
    return el("li", { dataset: { id: String(s.id) } },
      el("span", { class: "name", title: s.notes || s.name, text: `${s.id}. ${s.name}` }),
      el("span", { class: "note", text: `${clock(s.duration_s)}${flag}` }),
      el("span", { class: "actions" },
        done ? button("▶ replay", `replay session ${s.id} in this tab`, "online", () => this.actions.play(s.id), "replay") : null,
        done ? button("compare", `compare the model with session ${s.id}`, "online", () => this.actions.compare(s.id)) : null,
        done ? button("fit", `calibrate the model on session ${s.id}`, "online", () => this.actions.fit(s.id)) : null,
        button("csv", `export session ${s.id} as CSV`, "online", () => this.export(s.id, "csv")),
        button("mcap", `export session ${s.id} as MCAP (Foxglove)`, "online", () => this.export(s.id, "mcap")),
        button("…", `rename, notes, video track or delete session ${s.id}`, "online", () => this.more(s))));
  }

  async export(id, format) {
    this.message(`exporting ${format}…`);
    const err = await download(`/api/sessions/${id}/export?format=${format}`);
    this.message(err ? `not exported: ${err}` : "", err ? "bad" : "");
  }

  async toggleRecord() {
    const r = state.status && state.status.recording;
    const res = r
      ? await api("POST", `/api/sessions/${r.session_id}/stop`)
      : await api("POST", "/api/sessions", { name: $input("session-name").value.trim(), notes: "" });
    this.message(res.ok ? "" : errorText(res), res.ok ? "" : "bad");
    if (res.ok && !r) $input("session-name").value = "";
    this.reloadSoon();
  }

  /** @param {import('./stream-types.js').Status} s */
  onStatus(s) {
    /** @type {RecordingState|null} */
    const r = s.recording;
    setText($("record"), r ? "stop recording" : "record");
    $("record").classList.toggle("recording", !!r);
    setText($("recording"), r ? `recording “${r.name}” (#${r.session_id}): ${clock(r.duration_s)}, ${r.samples} samples` +
      (r.drops ? `, ${r.drops} dropped` : "") : "");
  }

  /** The session's own dialog: rename, notes, a Tracker track, delete. */
  async more(s) {
    const may = allowed().control;
    const name = el("input", { name: "name", value: s.name, maxlength: 200, disabled: !may });
    const notes = el("textarea", { name: "notes", rows: 4, value: s.notes || "", disabled: !may });
    const file = el("input", { type: "file", name: "track", accept: ".csv,.txt,text/csv", disabled: !may });
    const offset = el("input", { type: "number", name: "offset", step: "any", placeholder: "auto (cross-correlation)", disabled: !may });
    const body = [
      el("p", { class: "note", text: may ? `session ${s.id}, ${clock(s.duration_s)}, ${s.samples} samples`
                                         : "changing a session needs control: you can look, not change" }),
      el("label", { class: "dialog-field" }, "name", name),
      el("label", { class: "dialog-field" }, "notes", notes),
      el("fieldset", { class: "dialog-field" }, el("legend", { text: "video track (Tracker CSV: t, x, y)" }), file,
        el("label", {}, "offset (s) ", offset)),
    ];
    const choice = await dialog({ title: `Session ${s.id}`, body, buttons: [
      { label: "delete…", value: "delete", kind: "danger" },
      { label: "close", value: null },
      { label: "save", value: "save", submit: true, kind: "primary" },
    ], check: () => (may ? null : "changing a session needs control") });
    if (choice === "delete") return this.remove(s);
    if (choice !== "save" || !may) return;
    const patch = {};
    if (name.value.trim() && name.value.trim() !== s.name) patch.name = name.value.trim();
    if (notes.value !== (s.notes || "")) patch.notes = notes.value;
    if (Object.keys(patch).length) {
      const res = await api("PATCH", `/api/sessions/${s.id}`, patch);
      if (!res.ok) { this.message(`not saved: ${errorText(res)}`, "bad"); return; }
    }
    if (file.files && file.files[0]) {
      const form = new FormData();
      form.append("file", file.files[0]);
      if (offset.value !== "") form.append("offset_s", offset.value);
      this.message("importing the track…");
      const res = await api("POST", `/api/sessions/${s.id}/tracks`, form);
      if (!res.ok) { this.message(`track not imported: ${errorText(res)}`, "bad"); return; }
      const d = res.data;
      notify(`track “${d.name}”: ${d.frames} frames, offset ${Number(d.offset_s).toFixed(3)} s (${d.aligned_by})`);
    }
    this.message("");
    this.reloadSoon();
  }

  async remove(s) {
    if (!allowed().control) { this.message("deleting a session needs control", "bad"); return; }
    const ok = await confirmDialog({ title: "Delete the session?",
      text: `Session ${s.id} “${s.name}” (${clock(s.duration_s)}) and its tracks are deleted for good.`, ok: "delete", danger: true });
    if (!ok) return;
    const res = await api("DELETE", `/api/sessions/${s.id}`);
    this.message(res.ok ? "" : `not deleted: ${errorText(res)}`, res.ok ? "" : "bad");
    this.reloadSoon();
  }
}
