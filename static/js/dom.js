// @ts-check
// The only way this dashboard builds DOM from data: elements and text nodes, never HTML.
// Session names, notes, robot text, errors and profile names are all shown as text.

/**
 * An element with attributes, properties, listeners and children.
 * - `class`, `text`, `style` (an object), `dataset` (an object), `on` ({event: handler});
 * - a key naming a DOM property (`value`, `checked`, `disabled`, `hidden`, ...) sets it;
 * - anything else is an attribute (`aria-label`, `title`, `for`, `type`, ...);
 * - children: nodes, or strings/numbers (text nodes); null/undefined/false are skipped.
 * @template {keyof HTMLElementTagNameMap} K
 * @param {K} tag
 * @param {Object<string, *>} [attrs]
 * @param {...(Node|string|number|null|undefined|false|Array<*>)} children
 * @returns {HTMLElementTagNameMap[K]}
 */
export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs || {})) {
    if (value === undefined || value === null || value === false && !(key in PROPS)) continue;
    if (key === "class") node.className = value;
    else if (key === "text") node.textContent = String(value);
    else if (key === "style") Object.assign(node.style, value);
    else if (key === "dataset") Object.assign(node.dataset, value);
    else if (key === "on") for (const [ev, fn] of Object.entries(value)) node.addEventListener(ev, fn);
    else if (key in PROPS) /** @type {Object<string, *>} */ (node)[key] = value;
    else node.setAttribute(key, value === true ? "" : String(value));
  }
  append(node, children);
  return node;
}

const PROPS = { value: 1, checked: 1, disabled: 1, hidden: 1, selected: 1, min: 1, max: 1, step: 1, open: 1 };

function append(node, children) {
  for (const c of children) {
    if (c === null || c === undefined || c === false) continue;
    if (Array.isArray(c)) append(node, c);
    else node.appendChild(c instanceof Node ? c : document.createTextNode(String(c)));
  }
}

/** Replace a node's children (text or nodes). */
export function fill(node, ...children) {
  node.replaceChildren();
  append(node, children);
  return node;
}

/** The element with this id (throws if the page lacks it: a typo shows at once). */
export function $(id) {
  const node = document.getElementById(id);
  if (!node) throw new Error(`no element #${id}`);
  return node;
}

/** The <input> (or <textarea>) with this id: `$`, typed for its `value` and `checked`.
 * @param {string} id
 * @returns {HTMLInputElement} */
export function $input(id) {
  return /** @type {HTMLInputElement} */ ($(id));
}

/** The <select> with this id: `$`, typed for its `value` and `options`.
 * @param {string} id
 * @returns {HTMLSelectElement} */
export function $select(id) {
  return /** @type {HTMLSelectElement} */ ($(id));
}

/** Set text only when it changed (status arrives twice a second; most of it does not change). */
export function setText(node, text) {
  const t = String(text);
  if (node.textContent !== t) node.textContent = t;
}

/** A message line: its text, and its kind ("", "ok", "bad", ...) as a class beside "msg". */
export function say(node, text, kind = "") {
  setText(node, text);
  node.className = "msg" + (kind ? " " + kind : "");
}

/** Toggle a class only when needed. */
export function setClass(node, name, on) {
  if (node.classList.contains(name) !== !!on) node.classList.toggle(name, !!on);
}

/** A <select>'s options from [value, label] pairs or option groups {group, options}. */
export function options(select, items, selected) {
  const make = ([value, label, disabled]) => el("option", { value, text: label ?? value, disabled: !!disabled });
  fill(select, ...items.map(it => it.group
    ? el("optgroup", { label: it.group }, ...it.options.map(make))
    : make(it)));
  if (selected !== undefined) select.value = selected;
}
