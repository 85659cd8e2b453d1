// @ts-check
// What this viewer may do, applied to every element that says what it needs:
//   data-needs="online"   the server is there (viewing, exporting, replaying, comparing, fitting)
//   data-needs="control"  and this viewer holds control, or nobody does (rename, delete, tracks, profiles)
//   data-needs="live"     and this tab is live, not replaying (gait, pose, link, model, record)
// STOP needs nothing: it is never disabled.
import { emit, holder, mayChange, on, replaying, state } from "./bus.js";
import { setClass } from "./dom.js";

let lastKey = "";

/** Which of online, control, live hold now. */
export function allowed() {
  const online = state.online;
  const control = online && mayChange();
  return { online, control, live: control && !replaying() };
}

/** Apply to the page (or to a part just drawn).
 * @param {ParentNode} [root] */
export function applyPerms(root = document) {
  const can = allowed();
  const h = holder();
  const why = !can.online ? "the server is not connected"
    : !can.control ? `control is held by ${h ? h.label : "another viewer"}: take control first`
    : "this tab replays a session: back to live first";
  /** @type {NodeListOf<HTMLButtonElement | HTMLInputElement | HTMLSelectElement>} */
  const needy = root.querySelectorAll("[data-needs]");      // controls: buttons, inputs, selects
  for (const node of needy) {
    const need = node.dataset.needs;
    const ok = !!can[need];
    // an element may also be disabled for its own reasons (data-busy): both must allow
    const off = !ok || node.dataset.busy === "1";
    if (node.disabled !== off) node.disabled = off;
    if (!ok) node.dataset.why = why; else delete node.dataset.why;
  }
  setClass(document.body, "offline", !can.online);
  setClass(document.body, "replaying", replaying());
  setClass(document.body, "no-control", can.online && !can.control);
}

/** Re-apply whenever what decides it may have changed (only when it did). */
export function watchPerms() {
  const check = () => {
    const can = allowed();
    const h = holder();
    const key = `${can.online}|${can.control}|${can.live}|${replaying()}|${h ? h.client_id : ""}`;
    if (key === lastKey) return;
    lastKey = key;
    applyPerms();
    emit("perm", can);
  };
  for (const topic of ["status", "online", "replay-state", "hello"]) on(topic, check);
  check();
}
