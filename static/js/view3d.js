// The 3D view (viser) in an iframe, opened on this viewer's own path (/view/CLIENT_ID) so the
// server shows this viewer's replay there; it can be enlarged or made full screen.
import { token } from "./api.js";
import { on } from "./bus.js";
import { $, setClass, setText } from "./dom.js";

/** @typedef {import('./stream-types.js').Hello} Hello */

export function setupView3d() {
  const frame = $("viser");
  const cell = $("view3d");
  let src = "";
  on("hello", /** @param {Hello} m */ m => {
    if (!m.viser_port) {
      frame.src = "about:blank";
      setText($("view3d-note"), "no 3D view on this server (--no-viser)");
      return;
    }
    // through this server's own port and front door (viser itself listens on loopback only)
    const scheme = location.protocol === "https:" ? "wss:" : "ws:";
    const ws = `${scheme}//${location.host}/viser/view/${encodeURIComponent(m.client_id)}` +
      (token ? `?token=${encodeURIComponent(token)}` : "");
    const url = `/viser/?websocket=${encodeURIComponent(ws)}`;
    if (url !== src) { src = url; frame.src = url; }
    setText($("view3d-note"), "");
  });
  on("online", up => setClass(cell, "stale", !up));
  const enlarge = $("view3d-enlarge");
  enlarge.addEventListener("click", () => {
    const big = !document.body.classList.contains("view3d-big");
    setClass(document.body, "view3d-big", big);
    enlarge.setAttribute("aria-pressed", String(big));
    enlarge.textContent = big ? "smaller" : "enlarge";
    enlarge.setAttribute("aria-label", big ? "make the 3D view smaller" : "enlarge the 3D view");
  });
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
