// @ts-check
// Control: one viewer at a time may change shared state, by a name the user chose (kept in
// localStorage and shown to everyone). Taking it from someone asks first and uses `force`;
// the viewer that lost it is told at once; STOP needs none of this.
import { api, errorText } from "./api.js";
import { holder, iHold, on, state } from "./bus.js";
import { confirmDialog } from "./dialog.js";
import { $, $input, setText } from "./dom.js";
import { wall } from "./format.js";
import { notify } from "./notices.js";

/** @typedef {import('./stream-types.js').ControlEvent} ControlEvent */

const NAME_KEY = "fintwin-name";
const AUTO_KEY = "fintwin-auto-control";

export function userName() {
  return (localStorage.getItem(NAME_KEY) || "").trim();
}

function label() {
  return userName() || `viewer ${state.clientId}`;
}

/** Take control (asking first when someone else holds it). */
export async function takeControl({ quiet = false } = {}) {
  const h = holder();
  let force = false;
  if (h && h.client_id !== state.clientId) {
    if (quiet) return false;
    const ok = await confirmDialog({
      title: "Take control?",
      text: `${h.label} holds control since ${wall(h.since_wall_s)}. Take it over? They will be told at once, ` +
            "and their gait, link and model controls will lock.",
      ok: "take control", danger: true });
    if (!ok) return false;
    force = true;
  }
  const res = await api("POST", "/api/control", { client_id: state.clientId, label: label(), force });
  if (!res.ok && !quiet) setText($("control-detail"), `not taken: ${errorText(res)}`);
  if (res.ok) sessionStorage.setItem(AUTO_KEY, "1");
  return res.ok;
}

export async function releaseControl() {
  const res = await api("DELETE", "/api/control");
  if (!res.ok) setText($("control-detail"), `not released: ${errorText(res)}`);
  else sessionStorage.setItem(AUTO_KEY, "0");       // do not take it back on the next reconnect
}

function show() {
  const h = holder();
  const box = $("control");
  const mine = !!h && iHold();     // (iHold() implies a holder: said here for tsc)
  // "you have control" is what scripts and the benchmark look for
  setText(box, !state.online ? "control: -" : mine ? `you have control (${h.label})`
    : h ? `control: ${h.label}` : "control: free");
  box.className = "control" + (mine ? " mine" : h ? " other" : "");
  setText($("take-control"), h && !mine ? `take control from ${h.label}` : "take control");
  $("take-control").hidden = mine;
  $("release-control").hidden = !mine;
  setText($("control-detail"), !state.online ? "" : mine ? `you hold control since ${wall(h.since_wall_s)}; others see “${h.label}”`
    : h ? `${h.label} holds control since ${wall(h.since_wall_s)}: the gait, link, model and recording are theirs; STOP is everyone's`
    : "nobody holds control: anyone may change things");
}

/** @param {ControlEvent} e */
function onControlEvent(e) {
  const me = state.clientId;
  if (e.previous && e.previous.client_id === me && (!e.holder || e.holder.client_id !== me)) {
    if (e.holder) {
      notify(`${e.holder.label} took control from you at ${wall(e.wall_s)}. Your gait, link and model controls are locked.`,
             { kind: "warn", id: "control-lost", sticky: true });
    } else if (e.detail !== "released") {
      notify(`you lost control (${e.detail || "released"})`, { kind: "warn", id: "control-lost" });
    }
  } else if (e.holder && e.holder.client_id === me && e.previous) {
    notify(`you took control from ${e.previous.label}`, { id: "control-lost", timeoutMs: 4000 });
  }
}

export function setupControl() {
  const name = $input("user-name");
  name.value = userName();
  name.addEventListener("change", () => {
    localStorage.setItem(NAME_KEY, name.value.trim());
    if (iHold()) takeControl();                   // the new name shows to everyone
  });
  $("take-control").addEventListener("click", () => takeControl());
  $("release-control").addEventListener("click", () => releaseControl());
  on("status", show);
  on("online", up => {
    if (!up) state.heldWhenLost = iHold();      // the status still says who held it
    show();
  });
  on("event", e => { if (e.kind === "control") onControlEvent(e); });
  let first = true;
  on("hello", m => {
    const h = m.status && m.status.control ? m.status.control.holder : null;
    const wasFirst = first;
    first = false;
    if (state.resumed) return;                   // the same viewer: the server kept its control
    if (wasFirst) {
      // a freshly opened dashboard takes control when it is free, unless this tab gave it up
      if (!h && sessionStorage.getItem(AUTO_KEY) !== "0") takeControl({ quiet: true });
      return;
    }
    // a new identity after a reconnect (the server restarted, or this tab was away past its grace
    // period): control is taken back only by the tab that held it, and never moves silently
    if (!state.heldWhenLost) return;
    if (!h) {
      takeControl({ quiet: true }).then(ok => notify(ok
        ? "the connection was lost and came back as a new viewer: you have control again"
        : "the connection was lost: you no longer hold control", { kind: "warn", id: "control-lost" }));
    } else {
      notify(`the connection was lost for too long: ${h.label} holds control now`,
             { kind: "warn", id: "control-lost", sticky: true });
    }
  });
}
