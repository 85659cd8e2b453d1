// @ts-check
// Dialogs on <dialog> (modal, focus kept inside, Esc cancels): instead of prompt(), alert()
// and confirm(). Esc closes an open dialog first; STOP is then the header's button.
import { el } from "./dom.js";

/**
 * Show a modal dialog; resolves with the value of the button pressed, or null when cancelled.
 * @param {Object} opts
 * @param {string} opts.title
 * @param {Array<Node|string|null>} [opts.body] - (null: skipped)
 * @param {Array<{label: string, value?: *, kind?: string, submit?: boolean}>} opts.buttons
 * @param {(form: HTMLFormElement) => string | null} [opts.check] - a reason to refuse the submit, or null
 * @param {(form: HTMLFormElement) => *} [opts.result] - the value of a submit (default: the button's)
 * @returns {Promise<*>}
 */
export function dialog({ title, body = [], buttons, check, result }) {
  return new Promise(resolve => {
    const error = el("p", { class: "dialog-error", role: "alert" });
    const form = el("form", { method: "dialog" },
      el("h3", { text: title }), ...body, error,
      el("div", { class: "dialog-buttons" }, ...buttons.map(b => el("button", {
        type: b.submit ? "submit" : "button", class: b.kind || "", value: b.submit ? "submit" : "",
        text: b.label, dataset: { index: String(buttons.indexOf(b)) } }))));
    const dlg = el("dialog", { class: "dialog", "aria-label": title }, form);
    let value = null;
    form.addEventListener("click", e => {
      /** @type {HTMLButtonElement | null} */
      const b = /** @type {Element} */ (e.target).closest("button[data-index]");
      if (!b || b.type === "submit") return;
      value = buttons[+/** @type {string} */ (b.dataset.index)].value;
      dlg.close();
    });
    form.addEventListener("submit", e => {
      const reason = check ? check(form) : null;
      if (reason) {
        e.preventDefault();
        error.textContent = reason;
        return;
      }
      const submitter = e.submitter && e.submitter.dataset.index !== undefined ? buttons[+e.submitter.dataset.index] : null;
      value = result ? result(form) : submitter ? submitter.value : true;
    });
    dlg.addEventListener("close", () => { dlg.remove(); resolve(value); });
    document.body.appendChild(dlg);
    dlg.showModal();
    /** @type {HTMLElement | null} */
    const first = form.querySelector("input, textarea, select") || form.querySelector("button[type=submit]");
    if (first) first.focus();
  });
}

/** Ask yes or no. */
export function confirmDialog({ title, text, ok = "OK", cancel = "Cancel", danger = false }) {
  return dialog({ title, body: [el("p", { text })],
    buttons: [{ label: cancel, value: false }, { label: ok, value: true, submit: true, kind: danger ? "danger" : "primary" }] })
    .then(v => v === true);
}

/**
 * Ask for one line of text; resolves with it (trimmed), or null when cancelled.
 * @param {Object} opts
 * @param {string} opts.title
 * @param {string} opts.label
 * @param {string} [opts.value]
 * @param {string} [opts.text] - a sentence above the field
 * @param {RegExp} [opts.pattern] - the text must match it whole
 * @param {string} [opts.hint] - why a text that does not match is refused
 * @param {string} [opts.ok]
 * @param {boolean} [opts.multiline]
 * @param {boolean} [opts.allowEmpty]
 */
export function ask({ title, label, value = "", text, pattern, hint, ok = "OK", multiline = false, allowEmpty = false }) {
  const input = multiline
    ? el("textarea", { name: "value", rows: 5, value })
    : el("input", { name: "value", value, spellcheck: "false", autocomplete: "off" });
  return dialog({
    title, body: [text ? el("p", { text }) : null, el("label", { class: "dialog-field" }, label, input)],
    buttons: [{ label: "Cancel", value: null }, { label: ok, submit: true, kind: "primary" }],
    check: () => {
      const v = input.value.trim();
      if (!v && !allowEmpty) return "this cannot be empty";
      if (pattern && v && !pattern.test(v)) return hint || "not a valid value";
      return null;
    },
    result: () => multiline ? input.value : input.value.trim(),
  });
}

/** Is a dialog open (Esc is then the dialog's)? */
export function dialogOpen() {
  return document.querySelector("dialog[open]") !== null;
}
