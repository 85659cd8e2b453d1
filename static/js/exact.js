// @ts-check
// An exact value for any slider: double-click its value (or press Enter on the slider) and type
// it. The value is checked against the slider's own range and step before it is set; it then
// goes the way a drag goes (the slider's "input" event), so the panel that owns the slider
// applies it as it applies a drag.
import { dialog } from "./dialog.js";
import { el } from "./dom.js";

/** @param {HTMLInputElement} slider */
export async function askExact(slider) {
  if (slider.disabled) return;
  const lo = +slider.min, hi = +slider.max, step = slider.step === "any" ? 0 : +slider.step;
  const label = slider.getAttribute("aria-label") || slider.name || "value";
  // no min, max or step on the box: the browser would refuse silently; the check below says why
  const box = el("input", { type: "number", name: "value", id: "exact-value", step: "any", value: slider.value,
                            "aria-label": label });
  const ok = await dialog({ title: `Exact value: ${label}`, body: [
    el("p", { class: "note", text: `from ${lo} to ${hi}${step ? `, in steps of ${step}` : ""}` }),
    el("label", { class: "dialog-field" }, "value", box)],
  buttons: [{ label: "cancel", value: null }, { label: "set", value: "set", submit: true, kind: "primary" }],
  check: () => {
    const v = box.value.trim() === "" ? NaN : +box.value;
    if (!Number.isFinite(v)) return "type a number";
    if (v < lo || v > hi) return `${v} is outside ${lo} to ${hi}`;
    if (step && Math.abs(Math.round((v - lo) / step) * step + lo - v) > step * 1e-6) return `${v} is not a multiple of the step ${step} from ${lo}`;
    return null;
  } });
  if (ok !== "set") return;
  slider.value = box.value;
  slider.dispatchEvent(new Event("input", { bubbles: true }));
  slider.dispatchEvent(new Event("change", { bubbles: true }));
}

export function setupExact() {
  document.addEventListener("dblclick", e => {
    const out = e.target instanceof Element ? e.target.closest("output[for]") : null;
    const slider = out ? document.getElementById(out.getAttribute("for") || "") : null;
    if (slider instanceof HTMLInputElement && slider.type === "range") askExact(slider);
  });
  document.addEventListener("keydown", e => {
    const t = e.target;
    if (e.key === "Enter" && t instanceof HTMLInputElement && t.type === "range" && !e.ctrlKey && !e.metaKey && !e.altKey) {
      e.preventDefault();
      askExact(t);
    }
  });
}
