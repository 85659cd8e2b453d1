// @ts-check
// Light or dark, following the system (prefers-color-scheme); the plots follow too.
const query = window.matchMedia("(prefers-color-scheme: dark)");
const subscribers = new Set();

const LIGHT = { bg: "#ffffff", ink: "#1d2733", muted: "#6b7785", grid: "#e3e8ee", zero: "#b9c2cc",
                legend: "rgba(255,255,255,0.75)", meas: "#1f77b4", pred: "#e4690b", resid: "#7a52c7",
                other: ["#2ca02c", "#9467bd", "#8c564b", "#17becf", "#bcbd22", "#d62728"], hatch: "#3a3a3a" };
const DARK = { bg: "#1b2430", ink: "#dbe3ec", muted: "#93a1b0", grid: "#2c3848", zero: "#4a5a6d",
               legend: "rgba(27,36,48,0.75)", meas: "#5aa9e6", pred: "#ff9f43", resid: "#b39ddb",
               other: ["#6fcf6f", "#c3a6ff", "#d9a67e", "#4dd6e8", "#e3e36b", "#ff6b6b"], hatch: "#e6e6e6" };

/** Whether the page is dark now. */
export function isDark() {
  return query.matches;
}

/** The current palette. */
export function palette() {
  return query.matches ? DARK : LIGHT;
}

/** The themed parts of a plotly layout (merge into every layout). */
export function plotTheme() {
  const p = palette();
  const axis = { gridcolor: p.grid, zerolinecolor: p.zero, linecolor: p.grid, tickfont: { size: 10, color: p.muted },
                 title: { font: { size: 10, color: p.muted } } };
  return {
    paper_bgcolor: p.bg, plot_bgcolor: p.bg, font: { color: p.ink, size: 11,
      family: "system-ui, -apple-system, Segoe UI, Roboto, sans-serif" },
    xaxis: axis, yaxis: axis, legend: { bgcolor: p.legend, font: { size: 10, color: p.ink } },
  };
}

/** Deep-merge plain objects (b wins); arrays and other values are replaced. */
export function merge(a, b) {
  const out = { ...a };
  for (const [k, v] of Object.entries(b || {})) {
    out[k] = v && typeof v === "object" && !Array.isArray(v) && a && typeof a[k] === "object" && !Array.isArray(a[k])
      ? merge(a[k], v) : v;
  }
  return out;
}

/** A layout with the theme under it (the layout's own settings win). */
export function themed(layout) {
  const t = plotTheme();
  const out = merge(t, layout);
  for (const key of Object.keys(layout)) {          // every axis (xaxis2, yaxis2...) gets the axis theme
    if (/^[xy]axis\d*$/.test(key)) out[key] = merge(t.xaxis, layout[key]);
  }
  return out;
}

/** Call fn when the scheme changes. */
export function onThemeChange(fn) {
  subscribers.add(fn);
}

query.addEventListener("change", () => { for (const fn of subscribers) fn(palette()); });

/** The plotly config every plot of the page uses. */
export const PLOT_CONFIG = { displaylogo: false, responsive: false, scrollZoom: false,
  modeBarButtonsToRemove: ["lasso2d", "select2d", "autoScale2d"],
  toImageButtonOptions: { format: "png", filename: "fintwin-chart", scale: 2 } };   // the camera: a PNG of the plot
