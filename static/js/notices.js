// @ts-check
// Notices: short messages in the corner (control lost, a profile saved...), dismissible.
import { $, el } from "./dom.js";

/**
 * Show a notice; one with the same id replaces the older.
 * @param {string} text
 * @param {{kind?: string, id?: string, sticky?: boolean, timeoutMs?: number}} [opts]
 */
export function notify(text, { kind = "info", id, sticky = false, timeoutMs = 8000 } = {}) {
  const box = $("notices");
  if (id) {
    const old = box.querySelector(`[data-id="${CSS.escape(id)}"]`);
    if (old) old.remove();
  }
  const close = el("button", { type: "button", class: "icon", "aria-label": "dismiss", text: "✕" });
  const node = el("div", { class: `notice ${kind}`, role: kind === "warn" ? "alert" : "status", dataset: id ? { id } : {} },
    el("span", { text }), close);
  close.addEventListener("click", () => node.remove());
  box.appendChild(node);
  if (!sticky) setTimeout(() => node.remove(), timeoutMs);
  return node;
}
