// What the dashboard's modules use from outside them, for tsc (static/jsconfig.json): only that,
// written by hand (no third-party types are copied here). Plotly is the page's global from the
// vendored plotly.js (/vendor/plotly.min.js, a classic script before the modules).

/** A plot's element once plotly has drawn into it: plotly adds its own event hook. */
interface PlotlyElement extends HTMLElement {
  on(event: string, handler: (event: any) => void): void;
}

/** The calls of plotly.js that the dashboard makes (data, layout and config are plotly's own). */
declare const Plotly: {
  newPlot(el: HTMLElement, data: object[], layout?: object, config?: object): Promise<PlotlyElement>;
  react(el: HTMLElement, data: object[], layout?: object, config?: object): Promise<PlotlyElement>;
  purge(el: HTMLElement): void;
  Plots: { resize(el: HTMLElement): Promise<void> };
};

/** What the browser tests read (tests/test_browser_*.py): set once by board.js, runs.js, stream.js. */
interface Window {
  fintwinStats: unknown;
  fintwinRuns: unknown;
  fintwinLinks: unknown;
}

/** The browser takes null for "no timer" (the HTML standard reads it as 0, which clears nothing);
 * the modules keep a timer as `number | null`. */
declare function clearTimeout(id: number | null | undefined): void;
