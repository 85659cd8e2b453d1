// @ts-check
// The 3D view (viser) in an iframe, opened on this viewer's own path (/view/CLIENT_ID) so the
// server shows this viewer's replay there; it can be enlarged, made full screen, or switched off
// (the 2D path beside it stays: track2d.js). In the dashboard's cell the fish comes first: viser's
// control panel starts folded (the server minimises it), its notices (such as "Software WebGL
// rendering detected") are hidden unless "3D notices" is on, and the page's dark theme reaches
// the view (viser's own `?darkMode`), following the system's scheme as the charts do.
import { token } from "./api.js";
import { on } from "./bus.js";
import { $, $input, setClass, setText } from "./dom.js";
import { isDark, onThemeChange } from "./theme.js";
import { Track2D } from "./track2d.js";

/** @typedef {import('./stream-types.js').Hello} Hello */

const OFF_KEY = "fintwin-3d-off";
const NOTICES_KEY = "fintwin-3d-notices";
// viser's client draws its notices with Mantine's Notifications (viser/client/src/App.tsx)
const HIDE_NOTICES = ".mantine-Notifications-root { display: none !important; }";

export function setupView3d() {
  const frame = /** @type {HTMLIFrameElement} */ ($("viser"));
  const cell = $("view3d");
  new Track2D(/** @type {HTMLCanvasElement} */ ($("track2d")));
  /** @type {Hello | null} */
  let hello = null;
  let src = "";
  const notices = () => localStorage.getItem(NOTICES_KEY) === "show";
  const off = () => localStorage.getItem(OFF_KEY) === "1";

  function load() {
    const m = hello;
    if (!m) return;
    if (!m.viser_port) {
      frame.src = "about:blank";
      setText($("view3d-note"), "no 3D view on this server (--no-viser)");
      return;
    }
    setClass(document.body, "view3d-off", off());
    if (off()) {
      src = "";
      frame.src = "about:blank";
      setText($("view3d-note"), "3D view off: the path from above below");
      return;
    }
    // through this server's own port and front door (viser itself listens on loopback only)
    const scheme = location.protocol === "https:" ? "wss:" : "ws:";
    const ws = `${scheme}//${location.host}/viser/view/${encodeURIComponent(m.client_id)}` +
      (token ? `?token=${encodeURIComponent(token)}` : "");
    const url = `/viser/?websocket=${encodeURIComponent(ws)}` + (isDark() ? "&darkMode" : "");
    if (url !== src) { src = url; frame.src = url; }
    setText($("view3d-note"), "");
  }

  /** The cell's own style inside viser's page (same origin: /viser/ is this server's). */
  function styleFrame() {
    /** @type {Document | null} */
    let d = null;
    try { d = frame.contentDocument; } catch { d = null; }
    if (!d || !d.head || d.location.href === "about:blank") return;
    let st = d.getElementById("fintwin-cell");
    if (!st) { st = d.createElement("style"); st.id = "fintwin-cell"; d.head.appendChild(st); }
    st.textContent = notices() ? "" : HIDE_NOTICES;
  }
  /** Fold viser's control panel once it is drawn, in a cell as narrow as the dashboard's: viser
   * draws it there as its mobile bottom sheet, which opens unfolded whatever the server says
   * (viser/client/src/ControlPanel/BottomPanel.tsx); its handle folds it, as a user's tap would.
   * (Wider, it is the floating panel, which the server has minimised.) */
  function foldPanel(tries = 60) {
    /** @type {Document | null} */
    let d = null;
    try { d = frame.contentDocument; } catch { d = null; }
    if (!d || !d.body || d.location.href === "about:blank") return;
    const sheet = [.../** @type {NodeListOf<HTMLElement>} */ (d.querySelectorAll(".mantine-Paper-root"))].find(n => n.style.position === "fixed" && n.style.bottom === "0px");
    const handle = sheet && [...sheet.querySelectorAll("div")].find(n => n.style.cursor === "pointer" && n.style.height === "3.5em");
    if (!handle || !sheet.textContent.includes("clear the trail")) {       // not drawn yet, or not all of it
      if (tries > 0 && d.defaultView && d.defaultView.innerWidth > 0) setTimeout(() => foldPanel(tries - 1), 250);
      if (!sheet && d.defaultView && d.defaultView.innerWidth > 576) cell.dataset.panel = "floating";
      return;
    }
    if (sheet.getBoundingClientRect().height > 80) handle.click();
    cell.dataset.panel = "folded";
  }
  frame.addEventListener("load", () => { styleFrame(); delete cell.dataset.panel; foldPanel(); });

  on("hello", /** @param {Hello} m */ m => { hello = m; load(); });
  onThemeChange(() => load());
  on("online", up => setClass(cell, "stale", !up));
  const enlarge = $("view3d-enlarge");
  enlarge.addEventListener("click", () => {
    const big = !document.body.classList.contains("view3d-big");
    setClass(document.body, "view3d-big", big);
    enlarge.setAttribute("aria-pressed", String(big));
    enlarge.textContent = big ? "smaller" : "enlarge";
    enlarge.setAttribute("aria-label", big ? "make the 3D view smaller" : "enlarge the 3D view");
  });
  const toggle = $("view3d-toggle");
  const showToggle = () => {
    toggle.textContent = off() ? "3D on" : "3D off";
    toggle.setAttribute("aria-pressed", String(off()));
    toggle.setAttribute("aria-label", off() ? "switch the 3D view on" : "switch the 3D view off (the 2D path stays)");
  };
  toggle.addEventListener("click", () => { localStorage.setItem(OFF_KEY, off() ? "0" : "1"); showToggle(); load(); });
  showToggle();
  const noticeBox = $input("view3d-notices");
  noticeBox.checked = notices();
  noticeBox.addEventListener("change", () => { localStorage.setItem(NOTICES_KEY, noticeBox.checked ? "show" : "hide"); styleFrame(); });
  $("view3d-fullscreen").addEventListener("click", () => {
    if (document.fullscreenElement) document.exitFullscreen();
    else if (cell.requestFullscreen) cell.requestFullscreen().catch(err => setText($("view3d-note"), `full screen refused: ${err.message}`));
  });
  document.addEventListener("fullscreenchange", () => {
    const full = document.fullscreenElement === cell;
    $("view3d-fullscreen").setAttribute("aria-label", full ? "leave full screen" : "show the 3D view full screen");
    $("view3d-fullscreen").textContent = full ? "leave full screen" : "full screen";
  });
}
