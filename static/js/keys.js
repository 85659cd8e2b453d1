// @ts-check
// Keyboard: Esc is STOP everywhere (when a dialog is open, Esc closes the dialog first: then
// STOP is the header's button or a second Esc); Space pauses or resumes the charts (not while
// typing); Left and Right seek 5 s in a replay; n drops a note (an annotation) at the time shown.
import { replaying } from "./bus.js";
import { dialog, dialogOpen } from "./dialog.js";
import { $, el } from "./dom.js";

const TYPING = new Set(["text", "search", "url", "number", "email", "password", "tel", ""]);

function typing(target) {
  if (!(target instanceof HTMLElement)) return false;
  if (target.isContentEditable || target.tagName === "TEXTAREA" || target.tagName === "SELECT") return true;
  return target.tagName === "INPUT" && TYPING.has(/** @type {HTMLInputElement} */ (target).type);
}

/**
 * @param {{stop: () => void, togglePause: () => void, seekBy: (s: number) => void,
 *          note?: () => void}} actions
 */
export function setupKeys(actions) {
  document.addEventListener("keydown", e => {
    if (e.defaultPrevented || e.ctrlKey || e.metaKey || e.altKey) return;
    if (e.key === "Escape") {
      if (dialogOpen()) return;              // the dialog's own Esc: it closes
      e.preventDefault();
      actions.stop();
      return;
    }
    if (dialogOpen() || typing(e.target)) return;
    const onControl = e.target instanceof HTMLElement && (e.target.tagName === "BUTTON"
      || /** @type {HTMLInputElement} */ (e.target).type === "checkbox" || /** @type {HTMLInputElement} */ (e.target).type === "range");
    if (e.key === " " && !onControl) {
      e.preventDefault();
      actions.togglePause();
    } else if ((e.key === "n" || e.key === "N") && actions.note) {
      e.preventDefault();
      actions.note();
    } else if ((e.key === "ArrowLeft" || e.key === "ArrowRight") && replaying() && !onControl) {
      e.preventDefault();
      actions.seekBy(e.key === "ArrowLeft" ? -5 : 5);
    }
  });
}

/** The keys, in a dialog (the toolbar's ⌨ button). */
export function showKeys() {
  const item = (key, what) => el("li", {}, el("kbd", { text: key }), ` ${what}`);
  return dialog({ title: "Keyboard", body: [el("ul", { class: "keys-list" },
    item("Esc", "STOP, everywhere. When a dialog is open, Esc closes the dialog first: press Esc again (or the STOP button) to stop."),
    item("Space", "pause or resume the charts (not while typing in a field); the robot carries on"),
    item("← →", "seek 5 s back or forward in a replay"),
    item("n", "a note at the time shown, on the session recording (live) or replayed (needs control)"))],
    buttons: [{ label: "OK", value: true, submit: true, kind: "primary" }] });
}

export function setupKeysHelp() {
  $("keys-help").addEventListener("click", showKeys);
}
