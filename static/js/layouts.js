// @ts-check
// Chart layouts: which charts are shown, the fields each has (the field picker: any number a
// Sample carries, fields.js) and the window, saved by name in this browser (localStorage) and
// restored on reload. What is read back is untrusted: a layout that does not check is ignored
// whole and the default shown (a notice says so), never an error.
import { ask, confirmDialog, dialog } from "./dialog.js";
import { $, $select, el, options } from "./dom.js";
import { FIELD_BY_ID, FIELD_GROUPS, FIELDS } from "./fields.js";
import { notify } from "./notices.js";

/** @typedef {import('./board.js').Board} Board */
/** @typedef {import('./charts.js').Chart} Chart */
/** @typedef {{chart: string, fields: string[]}} ChartEntry */
/** @typedef {{v: 1, window: number, charts: ChartEntry[]}} Layout */

const STORE_KEY = "fintwin-layouts";      // {name: layout}
const CURRENT_KEY = "fintwin-layout";     // the name of the layout shown ("" or none: the default)
const WINDOWS = [5, 10, 30, 60];          // the window select's choices (index.html)
const BUILTIN = ["fins", "ax", "ay", "gz", "thrust", "speed", "heading"];
const MAX_CHARTS = 24, MAX_FIELDS = 8, MAX_LAYOUTS = 50;
const SAVE = "\u0001save", DELETE = "\u0001delete";    // the select's actions (a name has no control character)
const NAME = /^[^\u0000-\u001f\u007f]{1,40}$/;

/** @type {Layout} */
export const DEFAULT_LAYOUT = Object.freeze({ v: 1, window: 10, charts: BUILTIN.map(chart => ({ chart, fields: [] })) });

const plain = x => typeof x === "object" && x !== null && !Array.isArray(x);

/** A layout from untrusted data (its own copy), or null if any part of it does not check.
 * @param {unknown} x
 * @returns {Layout | null} */
export function checkLayout(x) {
  if (!plain(x)) return null;
  const o = /** @type {Object<string, *>} */ (x);
  if (o.v !== 1 || !WINDOWS.includes(o.window) || !Array.isArray(o.charts) || o.charts.length > MAX_CHARTS) return null;
  /** @type {ChartEntry[]} */
  const charts = [];
  const seen = new Set();
  for (const c of o.charts) {
    if (!plain(c) || typeof c.chart !== "string" || !Array.isArray(c.fields) || c.fields.length > MAX_FIELDS) return null;
    if (c.chart !== "custom" && (!BUILTIN.includes(c.chart) || seen.has(c.chart))) return null;
    seen.add(c.chart);
    if (!c.fields.every(f => typeof f === "string" && FIELD_BY_ID.has(f))) return null;
    const fields = [...new Set(/** @type {string[]} */ (c.fields))];
    if (c.chart === "custom" && !fields.length) return null;
    charts.push({ chart: c.chart, fields });
  }
  return { v: 1, window: o.window, charts };
}

/** A layout's name from untrusted data, or null. @param {unknown} n */
function checkName(n) {
  return typeof n === "string" && NAME.test(n) && n.trim() === n && n.toLowerCase() !== "default" ? n : null;
}

/** localStorage, whose every call may throw (storage off, a quota). */
function read(key) {
  try { return localStorage.getItem(key); } catch { return null; }
}
function write(key, value) {
  try { localStorage.setItem(key, value); return true; } catch { return false; }
}

/** The saved layouts that check, and whether anything stored did not.
 * @returns {{layouts: Map<string, Layout>, bad: boolean}} */
export function readLayouts() {
  /** @type {Map<string, Layout>} */
  const layouts = new Map();
  const raw = read(STORE_KEY);
  if (raw === null) return { layouts, bad: false };
  let data;
  try { data = JSON.parse(raw); } catch { return { layouts, bad: true }; }
  if (!plain(data)) return { layouts, bad: true };
  let bad = false;
  for (const [name, value] of Object.entries(data)) {
    const n = checkName(name), l = checkLayout(value);
    if (n !== null && l && layouts.size < MAX_LAYOUTS) layouts.set(n, l);
    else bad = true;
  }
  return { layouts, bad };
}

export class Layouts {
  /** @param {Board} board */
  constructor(board) {
    this.board = board;
    this.select = $select("layout");
    const { layouts, bad } = readLayouts();
    this.layouts = layouts;
    const name = read(CURRENT_KEY) || "";
    const chosen = name ? this.layouts.get(name) : undefined;
    if (name && !chosen || bad) {
      notify(name && !chosen ? `the saved layout "${name}" could not be read: the default layout is shown`
                             : "some saved layouts could not be read and were left out", { kind: "warn", id: "layout" });
    }
    this.current = chosen ? name : "";
    this.fill();
    if (chosen) this.apply(chosen);
    else if (name) write(CURRENT_KEY, "");
    this.wire();
  }

  /** The select is also the menu: its last options save and delete (their values are no name). */
  fill() {
    options(this.select, [["", "layout: default"], ...[...this.layouts.keys()].sort().map(n => [n, `layout: ${n}`]),
      [SAVE, "save as…"], [DELETE, this.current ? `delete "${this.current}"…` : "delete…", !this.current]], this.current);
  }

  /** @param {Layout} layout */
  apply(layout) {
    this.board.setCharts(layout.charts);
    $select("window").value = String(layout.window);
    this.board.setWindow(layout.window);
  }

  /** What is shown now, as a layout. @returns {Layout} */
  shown() {
    return { v: 1, window: this.board.windowS, charts: this.board.chartEntries().map(({ chart, fields }) => ({ chart, fields })) };
  }

  /** @param {string} name */
  choose(name) {
    const layout = name ? this.layouts.get(name) : DEFAULT_LAYOUT;
    if (!layout) return;
    this.current = name;
    write(CURRENT_KEY, name);
    this.apply(layout);
    this.fill();
  }

  store() {
    if (!write(STORE_KEY, JSON.stringify(Object.fromEntries(this.layouts)))) {
      notify("the layout could not be saved in this browser (its storage is off or full)", { kind: "warn", id: "layout" });
    }
  }

  async save() {
    const name = await ask({ title: "Save the layout", label: "name", value: this.current, ok: "save",
      text: "The charts shown, their fields and the window, kept under this name in this browser.",
      pattern: NAME, hint: "1 to 40 characters, no control characters" });
    if (name === null) return;
    if (!checkName(name)) { notify(`"${name}" cannot name a layout`, { kind: "warn", id: "layout" }); return; }
    if (!this.layouts.has(name) && this.layouts.size >= MAX_LAYOUTS) {
      notify(`at most ${MAX_LAYOUTS} layouts: delete one first`, { kind: "warn", id: "layout" });
      return;
    }
    this.layouts.set(name, this.shown());
    this.store();
    this.current = name;
    write(CURRENT_KEY, name);
    this.fill();
  }

  async remove() {
    const name = this.current;
    if (!name || !await confirmDialog({ title: "Delete the layout", text: `Forget the layout "${name}"?`,
                                        ok: "delete", danger: true })) return;
    this.layouts.delete(name);
    this.store();
    this.choose("");
  }

  /** The fields of a chart (or of a new one); "remove" or null (cancelled) otherwise.
   * @param {string} title @param {string[]} chosen @param {boolean} removable @param {boolean} needOne
   * @returns {Promise<string[] | "remove" | null>} */
  pick(title, chosen, removable, needOne) {
    const box = el("div", { class: "field-picker" }, ...FIELD_GROUPS.map(group => el("fieldset", {},
      el("legend", { text: group }),
      ...FIELDS.filter(f => f.group === group).map(f => el("label", { title: `${f.path}${f.unit ? ` (${f.unit})` : ""}` },
        el("input", { type: "checkbox", name: "field", value: f.id, checked: chosen.includes(f.id) }),
        `${f.label}${f.unit ? ` (${f.unit})` : ""}`)))));
    const ticked = () => [...box.querySelectorAll("input[name=field]")]
      .filter(i => /** @type {HTMLInputElement} */ (i).checked).map(i => /** @type {HTMLInputElement} */ (i).value);
    return dialog({ title, body: [box],
      buttons: [...(removable ? [{ label: "remove chart", value: "remove", kind: "danger" }] : []),
                { label: "cancel", value: null }, { label: "apply", submit: true, kind: "primary" }],
      check: () => {
        const n = ticked().length;
        if (n > MAX_FIELDS) return `at most ${MAX_FIELDS} fields on one chart (${n} ticked)`;
        if (needOne && !n) return "tick at least one field";
        return null;
      },
      result: ticked });
  }

  /** Change a chart's fields (or remove it). @param {Chart} c */
  async edit(c) {
    const custom = c.key === "custom";
    const got = await this.pick(custom ? "Fields of this chart" : `Fields added to "${c.title}"`, c.fields, true, false);
    if (got === null) return;
    const entries = this.board.chartEntries();
    const i = this.board.charts.indexOf(c);
    if (i < 0) return;
    if (got === "remove" || custom && !got.length) entries.splice(i, 1);
    else entries[i] = { chart: c.key, fields: got };
    this.board.setCharts(entries);
  }

  async add() {
    if (this.board.charts.length >= MAX_CHARTS) {
      notify(`at most ${MAX_CHARTS} charts`, { kind: "warn", id: "layout" });
      return;
    }
    const got = await this.pick("A new chart: its fields", [], false, true);
    if (got === null || got === "remove" || !got.length) return;
    this.board.setCharts([...this.board.chartEntries(), { chart: "custom", fields: got }]);
  }

  wire() {
    this.select.addEventListener("change", () => {
      const v = this.select.value;
      this.select.value = this.current;             // an action leaves the select on the layout shown
      if (v === SAVE) this.save();
      else if (v === DELETE) this.remove();
      else this.choose(v);
    });
    $("chart-add").addEventListener("click", () => this.add());
    $("grid").addEventListener("click", e => {
      const b = e.target instanceof Element ? e.target.closest("button.chart-fields") : null;
      const plot = b && b.parentElement && b.parentElement.parentElement
        ? b.parentElement.parentElement.querySelector(".chart") : null;
      const c = plot ? this.board.byEl.get(/** @type {HTMLElement} */ (plot)) : undefined;
      if (c) this.edit(c);
    });
  }
}
