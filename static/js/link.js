// @ts-check
// The robot link box: the server checks the URL (its 422 reason is shown as it says it);
// switching away from, or disconnecting, a swimming robot asks first.
import { api, errorText } from "./api.js";
import { on, state } from "./bus.js";
import { confirmDialog } from "./dialog.js";
import { $, $input, el, fill, say, setClass, setText } from "./dom.js";
import { num, pct } from "./format.js";

function swimming() {
  const g = state.status && state.status.gait;
  return !!g && g.robot_state === "RUN";
}

async function askIfSwimming(doing, ok) {
  if (!swimming()) return true;
  return confirmDialog({
    title: "The robot is swimming",
    text: `The robot runs a gait (RUN). ${doing} stops this server hearing it: it goes FAILSAFE (fins neutral) ` +
          "1.5 s later, and the model loses track of it. Go on?",
    ok, danger: true });
}

function message(text, kind = "") {
  say($("link-msg"), text, kind);
  setClass($input("link-url"), "bad", kind === "bad");
}

async function put(url) {
  const res = await api("PUT", "/api/link", { url });
  if (res.ok) message(url === null ? "disconnected" : `switching to ${url}…`, "ok");
  else message(`refused: ${errorText(res)}`, "bad");
}

async function connect() {
  const url = $input("link-url").value.trim();
  if (!url) { message("type a link URL first (sim://, serial:///dev/..., socket://host:port)", "bad"); return; }
  const current = state.status && state.status.link;
  if (current && current.url === url && current.state === "up") { message("already connected to that URL", ""); return; }
  if (!(await askIfSwimming("Switching the link", "switch the link"))) return;
  await put(url);
}

async function disconnect() {
  if (!(await askIfSwimming("Disconnecting", "disconnect"))) return;
  await put(null);
}

function details(s) {
  const link = s.link;
  const box = $("link-detail");
  if (!link || link.state === "none") { setText(box, "no link"); return; }
  const robot = link.robot ? `${link.robot.firmware} (protocol ${link.robot.protocol}, IMU ${link.robot.imu_rate_hz} Hz)` : "no HELLO yet";
  const rates = Object.entries(link.lines_per_s || {}).filter(([, v]) => v > 0).map(([k, v]) => `${k} ${num(v, 0)}/s`).join(" ");
  const rejected = Object.entries(link.rejected || {}).filter(([, v]) => v > 0).map(([k, v]) => `${k} ${v}`).join(", ");
  fill(box,
    el("div", { text: `${link.state} · ${link.url}${link.read_only ? " (read-only)" : ""}` }),
    el("div", { text: `robot: ${robot}` }),
    el("div", { text: `lines: ${rates || "-"} · baud used ${pct(link.baud_share)} · round trip ${num(link.rtt_ms, 0)} ms` }),
    rejected ? el("div", { class: "warn", text: `rejected: ${rejected}` }) : null,
    link.last_error && link.state !== "up" ? el("div", { class: "bad", text: link.last_error }) : null);
}

export function setupLink() {
  $("link-connect").addEventListener("click", connect);
  $("link-disconnect").addEventListener("click", disconnect);
  $("link-url").addEventListener("keydown", e => { if (e.key === "Enter") { e.preventDefault(); connect(); } });
  $("link-url").addEventListener("input", () => message(""));
  let lastUrl = null, lastState = null;
  on("status", s => {
    const link = s.link;
    const url = link ? link.url : null;
    // the box shows the link's URL, unless the user is typing another
    if (url !== lastUrl && document.activeElement !== $input("link-url")) $input("link-url").value = url || "";
    // once the link is up, the switch's message has served (an old error never lingers)
    if (link && link.state === "up" && lastState !== "up" && $("link-msg").classList.contains("ok")) message("");
    lastUrl = url;
    lastState = link ? link.state : null;
    details(s);
    const pill = $("link-pill");
    const st = !state.online ? "server lost" : link ? link.state : "none";
    setText(pill, `link: ${st}`);
    pill.className = "pill " + ({ up: "up", stale: "stale", connecting: "stale", down: "down" }[st] || "down");
    pill.title = link ? `${link.url}${link.last_error ? " — " + link.last_error : ""}` : "no robot link";
  });
  on("online", up => { if (!up) { setText($("link-pill"), "link: server lost"); $("link-pill").className = "pill down"; } });
}

/** The datalist of ports (descriptions as text, never markup). */
export async function loadPorts() {
  const res = await api("GET", "/api/ports");
  if (!res.ok) return;
  const list = $("ports");
  const sim = res.data.simulated || "sim://";
  fill(list, el("option", { value: sim, label: "the simulated robot" }),
    ...res.data.ports.map(p => el("option", { value: p.url, label: `${p.device}: ${p.description}` })));
}
