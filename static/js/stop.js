// @ts-check
// STOP: for everyone, always (never disabled). Its failure stays red until the next STOP
// succeeds or the link comes back up.
import { api, errorText } from "./api.js";
import { on } from "./bus.js";
import { $, setText } from "./dom.js";
import { num } from "./format.js";

let failed = false;

function show(text, kind) {
  const s = $("stop-state");
  setText(s, text);
  s.className = "stop-state" + (kind ? " " + kind : "");
}

export async function sendStop() {
  const b = $("stop");
  b.classList.add("sent");
  show("STOP sent…", "");
  const res = await api("POST", "/api/stop");
  b.classList.remove("sent");
  failed = !res.ok;
  if (res.ok) show(`STOP acked (seq ${res.data.seq}, ${num(res.data.rtt_ms, 0)} ms)`, "ok");
  else show(`STOP failed: ${errorText(res)}`, "bad");
  if (res.ok) setTimeout(() => { if (!failed && $("stop-state").classList.contains("ok")) show("", ""); }, 6000);
}

export function setupStop() {
  $("stop").addEventListener("click", sendStop);
  let wasUp = false;
  on("status", s => {
    const up = !!s.link && s.link.state === "up";
    if (up && !wasUp && failed) { failed = false; show("link back up: STOP works again", "ok"); }
    wasUp = up;
  });
  on("event", e => {
    if (e.kind === "command_failed" && e.command === "STOP") { failed = true; show(`STOP failed: ${e.error}`, "bad"); }
  });
}
