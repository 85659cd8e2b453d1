// The live stream (/ws/live): hello first (this viewer's id), then messages one per frame or
// in arrays. A closed or silent socket is "server lost": everything waits, and the page
// reconnects with a growing delay.
import { liveUrl, setClientId } from "./api.js";
import { emit, state } from "./bus.js";
import { STREAM_VERSION } from "./stream-types.js";

/** @typedef {import('./stream-types.js').Hello} Hello */

const SILENCE_MS = 4000;        // status comes twice a second: this long without a word is a dead socket
const PING_MS = 2000;
const BACKOFF_MS = [500, 1000, 2000, 4000, 8000];

let ws = null;
let attempt = 0;
let lastHeard = 0;
let timer = null;
export const reconnect = { at: 0, attempt: 0 };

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
  reconnect.attempt = attempt;
  emit("reconnecting", reconnect);
  clearTimeout(timer);
  timer = setTimeout(() => connect(reconnect.stats), delay);
}

/** Open the stream (again); `stats` counts messages. */
export function connect(stats) {
  reconnect.stats = stats;
  const sock = new WebSocket(liveUrl());
  ws = sock;
  lastHeard = performance.now();
  sock.onmessage = e => {
    lastHeard = performance.now();
    if (typeof e.data !== "string") return;
    let d;
    try { d = JSON.parse(e.data); } catch { return; }
    if (Array.isArray(d)) for (const m of d) handle(m, stats); else handle(d, stats);
  };
  sock.onclose = () => { if (ws === sock) { ws = null; lost(); } };
  sock.onerror = () => { /* onclose follows */ };
}

/** Keep-alive: a ping when quiet, and a silent socket closed (it may be half-open). */
setInterval(() => {
  if (!ws || ws.readyState !== WebSocket.OPEN) return;
  const quiet = performance.now() - lastHeard;
  if (quiet > SILENCE_MS) { const dead = ws; ws = null; dead.close(); lost(); return; }
  if (quiet > PING_MS / 2) ws.send("ping");
}, PING_MS);

/** Reconnect now (the banner's "retry"). */
export function retryNow() {
  if (state.online || !reconnect.stats) return;
  clearTimeout(timer);
  connect(reconnect.stats);
}
