// @ts-check
// The dashboard: wires the modules to the stream and runs the drawing loop.
import { api, errorText } from "./api.js";
import { Banner } from "./banner.js";
import { Board, readouts, stats } from "./board.js";
import { emit, on, state } from "./bus.js";
import { Calibrate } from "./calibrate.js";
import { Compare } from "./compare.js";
import { setupControl } from "./control.js";
import { $, setClass, setText } from "./dom.js";
import { openTab, setupDrawer } from "./drawer.js";
import { setupEvents } from "./events.js";
import { setupExact } from "./exact.js";
import { GaitPanel, gaitState } from "./gait.js";
import { setupKeys, setupKeysHelp } from "./keys.js";
import { Lab } from "./lab.js";
import { Layouts } from "./layouts.js";
import { loadPorts, setupLink } from "./link.js";
import { loadProfiles, setupModel } from "./model.js";
import { Notes } from "./notes.js";
import { applyPerms, watchPerms } from "./perms.js";
import { setupPose } from "./pose.js";
import { ReplayView } from "./replay.js";
import { Runs } from "./runs.js";
import { Sessions } from "./sessions.js";
import { sendStop, setupStop } from "./stop.js";
import { connect } from "./stream.js";
import { setupView3d } from "./view3d.js";

const board = new Board();
new Layouts(board);
const gait = new GaitPanel();
const replay = new ReplayView(board);
const compare = new Compare();
const notes = new Notes({ seek: s => replay.seekTo(s) });
new Runs();
const calibrate = new Calibrate();
const lab = new Lab(gait);
new Sessions({
  play: id => replay.play(id),
  compare: id => { openTab("compare"); compare.show(id); },
  fit: id => { openTab("calibrate"); calibrate.show(id); },
});
new Banner(gait, board);
setupControl();
setupLink();
setupModel();
setupStop();
setupEvents();
setupDrawer();
setupView3d();
setupPose();
setupKeys({ stop: sendStop, togglePause: () => board.setPaused(!board.paused), seekBy: ds => replay.seekBy(ds),
            note: () => notes.begin() });
setupKeysHelp();
setupExact();
watchPerms();

// --- the stream into the charts ------------------------------------------------------------
on("sample", m => {
  // what arrives from the other source around a switch (live <-> replay) is not this view's
  if ((m.source === "replay") !== (state.replay !== null)) return;
  board.onSample(m);
});
on("fins", m => {
  if ((m.source === "replay") !== (state.replay !== null)) return;
  board.onFins(m);
});
on("online", up => { if (!up) board.gap(); });
on("hello", m => { stats.hello = m; board.gap(); });
on("status", s => gaitState(s, board.stale));
on("stale", stale => gaitState(state.status, stale));
on("tab", name => { if (name === "lab") lab.load(); });

// --- the side panel --------------------------------------------------------------------------
const PANEL_KEY = "fintwin-panel";
function setPanel(open) {
  setClass(document.body, "panel-collapsed", !open);
  const b = $("panel-toggle");
  b.setAttribute("aria-expanded", String(open));
  b.setAttribute("aria-label", open ? "hide the side panel" : "show the side panel");
  localStorage.setItem(PANEL_KEY, open ? "open" : "closed");
}
$("panel-toggle").addEventListener("click", () => setPanel(document.body.classList.contains("panel-collapsed")));
setPanel(localStorage.getItem(PANEL_KEY) !== "closed");

// --- one drawing loop: fps, the charts (one per frame), the readouts ---------------------------
const showReadouts = readouts(board);
let frames = 0, t0 = performance.now();
function frame(now) {
  frames++;
  stats.frames++;
  if (now - t0 >= 1000) {
    stats.fps = (frames * 1000) / (now - t0);
    frames = 0;
    t0 = now;
    setText($("fps"), `${stats.fps.toFixed(0)} fps`);
  }
  board.frame(now);
  showReadouts(now);
  requestAnimationFrame(frame);
}

// --- start -------------------------------------------------------------------------------------
async function loadFields() {
  const fields = await api("GET", "/api/gait/fields");
  if (!fields.ok) { setText($("gait-msg"), `the gait's fields did not load: ${errorText(fields)}`); return; }
  state.fields = fields.data.fields;
  state.joints = fields.data.joints || [];
  gait.build(state.fields);
  emit("gait-fields", state.fields);
  applyPerms();
}
on("hello", () => {
  if (!state.fields.length) loadFields();
  loadProfiles();
  loadPorts();
});

loadFields();
connect(stats);
applyPerms();
requestAnimationFrame(frame);
