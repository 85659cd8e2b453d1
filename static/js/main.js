// The dashboard: one websocket for the stream, the HTTP API for commands.
import { api, clientId, errorText, liveUrl } from "./api.js";
import { Chart } from "./charts.js";
import { GaitPanel } from "./gait.js";
import { Sessions } from "./sessions.js";

const $ = id => document.getElementById(id);
const C = { meas: "#1f77b4", pred: "#ff7f0e", l: "#1f9e89", r: "#b5367a" };
const stats = window.fintwinStats = { frames: 0, fps: 0, samples: 0, draws: 0, messages: 0, status: null, hello: null, lastSample: null };

const charts = {
  ax: new Chart($("chart-ax"), { title: "forward acceleration", yTitle: "m/s²",
    traces: [{ name: "measured", color: C.meas }, { name: "predicted", color: C.pred }] }),
  ay: new Chart($("chart-ay"), { title: "lateral acceleration", yTitle: "m/s²",
    traces: [{ name: "measured", color: C.meas }, { name: "predicted", color: C.pred }] }),
  gz: new Chart($("chart-gz"), { title: "yaw rate", yTitle: "rad/s",
    traces: [{ name: "measured", color: C.meas }, { name: "predicted", color: C.pred }] }),
  thrust: new Chart($("chart-thrust"), { title: "predicted thrust and speed", yTitle: "N", y2Title: "m/s",
    traces: [{ name: "thrust", color: C.pred }, { name: "speed", color: "#555", y2: true }] }),
  fins: new Chart($("chart-fins"), { title: "fins, reported", yTitle: "deg", rateHz: 10,
    traces: [{ name: "γ L", color: C.l }, { name: "γ R", color: C.r },
             { name: "β L", color: C.l, dash: "dot" }, { name: "β R", color: C.r, dash: "dot" }] }),
};
let source = "live";
let decimate = 0;

function onSample(m) {
  stats.samples++; stats.lastSample = m;
  if (m.source !== source) { source = m.source; Object.values(charts).forEach(c => c.clear()); }
  if ((decimate++ % 4) !== 0) return;            // charts at a quarter of the IMU rate: 25 points/s
  const p = m.pred, a = m.meas.accel_m_s2, g = m.meas.gyro_rad_s;
  charts.ax.push(m.t_s, [a[0], p ? p.accel_m_s2[0] : null]);
  charts.ay.push(m.t_s, [a[1], p ? p.accel_m_s2[1] : null]);
  charts.gz.push(m.t_s, [g[2], p ? p.gyro_rad_s[2] : null]);
  charts.thrust.push(m.t_s, [p ? p.thrust_N : null, p ? p.speed_m_s : null]);
}

function onFins(m) {
  charts.fins.push(m.t_s, [m.left_deg[1], -m.right_deg[1], -m.left_deg[2], -m.right_deg[2]]);
}

// --- header: link, model, control -----------------------------------------------------------
let status = null;
function onStatus(s) {
  status = stats.status = s;
  const link = s.link || {};
  const pill = $("link-pill");
  pill.textContent = `link: ${link.state || "none"}` + (link.robot ? ` · ${link.robot.firmware}` : "");
  pill.className = "pill " + (link.state || "");
  const lps = link.lines_per_s || {};
  $("rate").textContent = `IMU ${(lps.IMU || 0).toFixed(0)}/s · ${((link.baud_share || 0) * 100).toFixed(0)}% of ${link.baud || "?"} baud`;
  const rej = link.rejected || {}, nrej = Object.values(rej).reduce((a, b) => a + b, 0);
  $("errors").textContent = `rejected ${nrej}` + (nrej ? " (" + Object.entries(rej).filter(([, v]) => v).map(([k, v]) => `${k} ${v}`).join(", ") + ")" : "");
  $("errors").title = link.last_error || "rejected lines by reason";
  $("rtt").textContent = link.rtt_ms == null ? "rtt -" : `rtt ${link.rtt_ms.toFixed(1)} ms`;
  $("mode").textContent = s.mode; $("mode").className = "pill mode " + s.mode;
  $("variant").textContent = `model: ${s.model.variant}`;
  $("drops").textContent = s.drops ? `this tab dropped ${s.drops} samples` : "";
  const g = s.gait || {};
  $("gait-state").textContent = [g.robot_state, ...(g.faults || []).map(f => "⚠ " + f), g.phase == null ? "" : `phase ${g.phase.toFixed(2)}`,
    g.prediction === false ? "no prediction: send a gait" : ""].filter(Boolean).join(" · ");
  const holder = s.control && s.control.holder;
  const mine = holder && holder.client_id === clientId;
  $("control").textContent = holder ? (mine ? "you have control" : `control: ${holder.label}`) : "control: free";
  $("take-control").hidden = mine;
  gait.setEnabled(!holder || mine);
  $("link-connect").disabled = holder && !mine;
  if (document.activeElement !== $("link-url") && link.url) $("link-url").value = link.url;
  $("link-detail").textContent = link.last_error ? `last error: ${link.last_error}` : (link.read_only ? "read-only link" : "");
  sessions.onStatus(s);
}

async function takeControl(force) {
  const res = await api("POST", "/api/control", { client_id: clientId, label: "dashboard " + clientId.slice(4), force });
  if (!res.ok && !force) $("control").title = errorText(res);
}

$("take-control").onclick = () => takeControl(true);
$("stop").onclick = async () => {
  const b = $("stop"); b.classList.add("sent");
  const res = await api("POST", "/api/stop");
  b.classList.remove("sent");
  gait.show(res.ok ? `STOP acked (seq ${res.data.seq})` : `STOP failed: ${errorText(res)}`, res.ok ? "ok" : "bad");
};
$("link-connect").onclick = async () => {
  const res = await api("PUT", "/api/link", { url: $("link-url").value });
  $("link-detail").textContent = res.ok ? "connecting…" : errorText(res);
};
$("model-variant").onchange = async e => {
  const res = await api("PUT", "/api/model", { variant: e.target.value });
  showModel(res.ok ? res.data : null, res.ok ? "" : errorText(res));
};
function showModel(m, err) {
  if (m) {
    $("model-variant").value = m.variant === "extended" ? "extended" : "paper";
    const on = Object.entries(m.flags).filter(([, v]) => v).map(([k]) => k.replace(/_/g, " "));
    $("model-flags").textContent = on.length ? `${m.variant}: ${on.join(", ")}` : "the paper's model: eqs 5-7 added mass, no body drag, constant-rate strokes, no force in the idles";
  }
  if (err) $("model-flags").textContent = err;
}

// --- toolbar ---------------------------------------------------------------------------------
let paused = false;
$("pause").onclick = () => { paused = !paused; $("pause").textContent = paused ? "resume" : "pause"; Object.values(charts).forEach(c => c.setPaused(paused)); };
$("window").onchange = e => Object.values(charts).forEach(c => c.setWindow(+e.target.value));

// --- the stream ------------------------------------------------------------------------------
const gait = new GaitPanel($("gait"), $("ack"));
const sessions = new Sessions();

function handle(m) {
  stats.messages++;
  switch (m.type) {
    case "sample": onSample(m); break;
    case "fins": onFins(m); break;
    case "status": onStatus(m); break;
    case "event": sessions.onEvent(m); break;
    case "hello":
      stats.hello = m;
      if (m.viser_port) $("viser").src = `${location.protocol}//${location.hostname}:${m.viser_port}/`;
      showModel(m.model);
      if (m.status && m.status.gait && m.status.gait.acked) gait.set(m.status.gait.acked);
      if (m.status && !(m.status.control && m.status.control.holder)) takeControl(false);
      break;
  }
}

function connect() {
  const ws = new WebSocket(liveUrl());
  ws.onmessage = e => { const d = JSON.parse(e.data); if (Array.isArray(d)) d.forEach(handle); else handle(d); };
  ws.onclose = () => { $("link-pill").textContent = "server: disconnected"; $("link-pill").className = "pill down"; setTimeout(connect, 1000); };
}

// --- drawing: each chart about 8 times a second, one chart per animation frame, so that no
// frame carries all of them (the 3D view shares this page's main thread) ---------------------
const chartList = Object.values(charts);
const CHART_PERIOD_MS = 125;
let turn = 0, frameCount = 0, fpsT0 = performance.now();
const lastDrawn = chartList.map(() => 0);
function frame(now) {
  frameCount++; stats.frames++;
  if (now - fpsT0 >= 1000) { stats.fps = frameCount * 1000 / (now - fpsT0); frameCount = 0; fpsT0 = now; $("fps").textContent = `${stats.fps.toFixed(0)} fps`; }
  for (let k = 0; k < chartList.length; k++) {
    const i = (turn + k) % chartList.length;
    if (now - lastDrawn[i] >= CHART_PERIOD_MS) {
      lastDrawn[i] = now; turn = i + 1;
      if (chartList[i].draw()) stats.draws++;
      break;
    }
  }
  requestAnimationFrame(frame);
}

(async () => {
  const g = await api("GET", "/api/gait");
  gait.set(g.ok && g.data.gait ? g.data.gait : { freq_hz: 1, tr_pwr: 0.3, tr_rec: 0.5, gamma0_deg: 0, gamma1_deg: 90,
    beta_pwr_deg: 90, beta_rec_deg: 0, scale_left: 1, scale_right: 1, stroke_plane_deg: 0 });
  const ports = await api("GET", "/api/ports");
  if (ports.ok) $("ports").innerHTML = ["sim://", ...ports.data.ports.map(p => p.url)].map(u => `<option value="${u}">`).join("");
  sessions.load();
  connect();
  requestAnimationFrame(frame);
})();
