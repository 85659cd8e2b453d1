// @ts-check
// The live stream (/ws/live): hello first (this viewer's id), then messages one per frame or
// in arrays. A closed socket is "server lost": everything waits, and the page reconnects with a
// growing delay, as the same viewer (resume: its id, control and replay kept by the server for a
// grace period). The server's protocol pings decide whether a client is gone; the page closes a
// socket only after SILENCE_MS of silence counted in time the page itself was running: a page
// whose main thread was busy (its timers late) has not heard what waits in its queue yet.
import { liveUrl, setClientId } from "./api.js";
import { emit, state } from "./bus.js";
import { STREAM_VERSION } from "./stream-types.js";

/** @typedef {import('./stream-types.js').Hello} Hello */

const SILENCE_MS = 12000;       // status comes twice a second: this long without a word (awake) is a dead socket
const PING_MS = 2000;
const LATE_MS = PING_MS * 1.5;  // a tick this late: the page was busy, its silence is not the server's
const BACKOFF_MS = [500, 1000, 2000, 4000, 8000];
const RESUMED_BY_ANOTHER = 4001; // the server: another socket resumed this viewer (app/api/live.py)

/** @type {WebSocket | null} */
let ws = null;
let attempt = 0;
let lastHeard = 0;
let quietMs = 0;                // silence so far, in time the page was awake
let lastTick = performance.now();
/** @type {number | null} */
let timer = null;
let resume = false;             // reconnect as the same viewer (false after the server said another socket took it)
export const reconnect = { at: 0, attempt: 0 };
/** For scripts and tests: sockets opened, and hellos that kept this viewer's id. */
export const links = window.fintwinLinks = { opened: 0, resumed: 0, closedBySilence: 0 };

function handle(m, stats) {
  stats.messages++;
  switch (m.type) {
    case "hello": onHello(m); break;
    case "status": state.status = m; emit("status", m); break;
    case "sample": emit("sample", m); break;
    case "fins": emit("fins", m); break;
    case "event": emit("event", m); break;
    case "replay": emit("replay", m); break;
    case "fit": emit("fit", m); break;
    case "suggestion": emit("suggestion", m); break;
    case "pong": break;
    default: break;
  }
}

/** @param {Hello} m */
function onHello(m) {
  if (m.stream_version !== STREAM_VERSION) {
    console.warn(`fintwin: the server speaks stream version ${m.stream_version}, this page ${STREAM_VERSION}`);
  }
  const again = state.clientId !== "" && m.client_id === state.clientId;
  if (again) links.resumed++;
  state.resumed = again;
  state.hello = m;
  state.clientId = m.client_id;
  setClientId(m.client_id, m.client_secret);
  state.status = m.status;
  state.online = true;
  attempt = 0;
  emit("hello", m);
  emit("status", m.status);
  emit("online", true);
}

function lost() {
  const was = state.online;
  state.online = false;
  if (was) emit("online", false);       // a viewer's replay ends with its connection (replay.js)
  const delay = BACKOFF_MS[Math.min(attempt, BACKOFF_MS.length - 1)];
  attempt++;
  reconnect.at = performance.now() + delay;
  reconnect.attempt = attempt;          // the banner reads `reconnect` as it redraws (banner.js)
  clearTimeout(timer);
  timer = setTimeout(() => connect(reconnect.stats), delay);
}

/** Open the stream (again); `stats` counts messages. */
export function connect(stats) {
  reconnect.stats = stats;
  const sock = new WebSocket(liveUrl(resume));
  resume = true;
  ws = sock;
  links.opened++;
  lastHeard = performance.now();
  quietMs = 0;
  sock.onmessage = e => {
    lastHeard = performance.now();
    if (typeof e.data !== "string") return;
    let d;
    try { d = JSON.parse(e.data); } catch { return; }
    if (Array.isArray(d)) for (const m of d) handle(m, stats); else handle(d, stats);
  };
  sock.onclose = e => {
    if (ws !== sock) return;
    ws = null;
    if (e.code === RESUMED_BY_ANOTHER) resume = false;    // never steal it back: a new viewer
    lost();
  };
  sock.onerror = () => { /* onclose follows */ };
}

/** Keep-alive: a ping when quiet, and a socket silent for SILENCE_MS of the page's awake time
 * closed (it may be half-open). A late tick (the page was busy) counts no silence. */
setInterval(() => {
  const now = performance.now();
  const dt = now - lastTick;
  lastTick = now;
  if (!ws || ws.readyState !== WebSocket.OPEN) return;
  const quiet = now - lastHeard;
  if (quiet < dt) quietMs = quiet;               // heard since the last tick
  else if (dt <= LATE_MS) quietMs += dt;         // a whole tick of silence, awake
  if (quietMs > SILENCE_MS) { const dead = ws; ws = null; links.closedBySilence++; dead.close(); lost(); return; }
  if (quiet > PING_MS / 2) ws.send("ping");
}, PING_MS);

// a page that closes (or goes into the back-forward cache) says so: the server releases its
// control at once instead of keeping it for the grace period of a connection that was lost
addEventListener("pagehide", () => {
  if (ws && ws.readyState === WebSocket.OPEN) { resume = false; ws.send("bye"); }
});

/** Reconnect now (the banner's "retry"). */
export function retryNow() {
  if (state.online || !reconnect.stats) return;
  clearTimeout(timer);
  connect(reconnect.stats);
}
