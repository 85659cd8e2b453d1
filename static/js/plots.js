// @ts-check
// Static plots (compare, calibration, gait lab): drawn once per answer with Plotly.react,
// resized only when their box changes size, re-themed with the system, never redrawn on
// a timer.
import { onThemeChange, PLOT_CONFIG, themed } from "./theme.js";

const plots = new Map();        // element -> {data, layout}
/** @type {Map<Element, number> | null} */
let pending = null;

const ro = new ResizeObserver(entries => {
  const first = pending === null;
  pending = pending || new Map();
  for (const e of entries) pending.set(e.target, e.contentRect.width);     // no layout read here
  if (!first) return;
  requestAnimationFrame(() => {
    const todo = /** @type {Map<Element, number>} */ (pending);
    pending = null;
    for (const [node, width] of todo) if (plots.has(node) && width > 20) Plotly.Plots.resize(/** @type {HTMLElement} */ (node));
  });
});

/** The layout every static plot shares: title at the top left, legend below the plot.
 * @returns {Object<string, *>} plotly's layout (a caller changes or adds any part) */
export function baseLayout(title, xTitle, yTitle) {
  return {
    title: { text: title, font: { size: 12 }, x: 0, xref: "container", xanchor: "left", y: 1, yref: "container",
             yanchor: "top", pad: { t: 5, l: 8 } },
    margin: { l: 52, r: 12, t: 26, b: 40 },
    xaxis: { title: { text: xTitle, standoff: 4 }, tickformat: ".3~f", automargin: true },
    yaxis: { title: { text: yTitle, standoff: 4 }, tickformat: ".3~g", automargin: true },
    legend: { orientation: "h", x: 0, xanchor: "left", y: -0.22, yanchor: "top", font: { size: 10 }, traceorder: "normal" },
    autosize: true, hovermode: "closest",
  };
}

/** Text as plotly draws it: it reads trace names as markup (<a href>, <b>, <br>), and decodes
 * entities, so a name escaped this way shows its characters, whatever they are. */
export function plotText(text) {
  return String(text).replace(/&/g, "&amp;").replace(/</g, "&lt;").replace(/>/g, "&gt;");
}

/** Draw (or redraw with new data) a static plot. Every trace's name is text, never markup (a
 * video track's or a profile's name is the user's). */
export function draw(el, data, layout, config = {}) {
  data = data.map(t => (typeof t.name === "string" ? { ...t, name: plotText(t.name) } : t));
  plots.set(el, { data, layout });
  Plotly.react(el, data, themed(layout), { ...PLOT_CONFIG, responsive: false, ...config });
  ro.observe(el);
}

/** Remove a static plot. */
export function clearPlot(el) {
  if (plots.has(el)) {
    Plotly.purge(el);
    plots.delete(el);
    ro.unobserve(el);
  }
}

/** Resize the plots inside a box that just appeared (a tab shown). */
export function resizeWithin(box) {
  for (const node of plots.keys()) if (box.contains(node) && node.clientWidth > 20) Plotly.Plots.resize(node);
}

onThemeChange(() => {
  for (const [node, p] of plots) Plotly.react(node, p.data, themed(p.layout), PLOT_CONFIG);
});
