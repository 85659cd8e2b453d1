// @ts-check
// The bottom drawer's tabs (compare, calibrate, gait lab, events): one open at a time, in
// the page's flow (the charts and the 3D view shrink; nothing is covered).
import { emit } from "./bus.js";
import { $ } from "./dom.js";
import { resizeWithin } from "./plots.js";

let current = null;

/** Open the drawer at a tab (or close it with null). */
export function openTab(name) {
  current = name;
  const drawer = $("drawer");
  drawer.hidden = !name;
  document.body.classList.toggle("drawer-open", !!name);
  for (const c of [...document.body.classList]) if (c.startsWith("tab-")) document.body.classList.remove(c);
  if (name) document.body.classList.add(`tab-${name}`);
  for (const b of /** @type {NodeListOf<HTMLElement>} */ (document.querySelectorAll("#drawer [role=tab]"))) b.setAttribute("aria-selected", String(b.dataset.tab === name));
  for (const b of /** @type {NodeListOf<HTMLElement>} */ (document.querySelectorAll(".drawer-open"))) b.setAttribute("aria-pressed", String(b.dataset.tab === name));
  for (const panel of /** @type {NodeListOf<HTMLElement>} */ (drawer.querySelectorAll(".tabpanel"))) panel.hidden = panel.id !== name;
  if (name) requestAnimationFrame(() => resizeWithin($(name)));
  emit("tab", name);
}

export function setupDrawer() {
  for (const b of /** @type {NodeListOf<HTMLElement>} */ (document.querySelectorAll("#drawer [role=tab], .drawer-open"))) {
    b.addEventListener("click", () => openTab(b.classList.contains("drawer-open") && current === b.dataset.tab ? null : b.dataset.tab));
  }
  $("drawer-close").addEventListener("click", () => openTab(null));
}
