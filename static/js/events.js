// @ts-check
// The events log: what happened, in words (every detail as text: robot and user strings
// are never markup). Also breaks the charts where the data jumped (a link drop).
import { emit, on } from "./bus.js";
import { $, el } from "./dom.js";
import { CHANNEL_NAMES, num, wall } from "./format.js";

/** @typedef {import('./stream-types.js').Event} Event */

const MAX = 200;

/** One line for an event. */
export function describe(e) {
  switch (e.kind) {
    case "command": return `${e.command} sent${e.client ? ` by ${e.client}` : ""}${e.gait ? `: ${gaitText(e.gait)}` : ""}`;
    case "ack": return `${e.command} acked (seq ${e.seq}${e.rtt_ms !== null ? `, ${Math.round(e.rtt_ms)} ms` : ""})`;
    case "command_failed": return `${e.command} failed: ${e.error}`;
    case "link": return `link ${e.state}${e.detail ? `: ${e.detail}` : ""}${e.url ? ` (${e.url})` : ""}`;
    case "robot":
      if (e.hello) return `robot HELLO: ${Object.entries(e.hello).map(([k, v]) => `${k} ${v}`).join(", ")}`;
      if (e.faults) return `robot faults: ${e.faults.length ? e.faults.join(", ") : "none"}`;
      return `robot ${e.state || ""}${e.detail ? `: ${e.detail}` : ""}`;
    case "control":
      return e.holder ? `control ${e.detail || "taken"} by ${e.holder.label}${e.previous ? ` from ${e.previous.label}` : ""}`
        : `control ${e.detail || "released"}${e.previous ? ` by ${e.previous.label}` : ""}`;
    case "model": return `model: ${e.profile ? `profile ${e.profile} (${e.variant})` : e.variant}`;
    case "profiles": return `profile “${e.name}” ${e.action}${e.client ? ` by ${e.client}` : ""}`;
    case "fault": return faultText(e);
    case "annotation": return `note ${e.action} on session #${e.session_id} by ${e.author}: ${e.text}`;
    case "session": return `session #${e.session_id} ${e.state}${e.name ? ` “${e.name}”` : ""}${e.detail ? `: ${e.detail}` : ""}`;
    default: return `${e.kind}`;
  }
}

/** A fault raised or cleared: "fault: forward acceleration (accel_x) at 5.2σ RMS, beyond 4σ for 2 s
 * (robot t 12.34 s). Likely: ...", or "fault cleared: ... back to 1.3σ" (the level: the channel's
 * normalised innovation, RMS over the last second).
 * @param {import('./stream-types.js').FaultEvent} e */
export function faultText(e) {
  const name = `${CHANNEL_NAMES[e.channel] || e.channel} (${e.channel})`;
  if (e.test === "change") {       // the unmodelled force this channel sees, against its usual on this gait
    if (e.state === "clear") return `fault cleared: ${name}, its unmodelled force back to ${num(e.level, 1)}x its usual (robot t ${num(e.t_s, 2)} s)`;
    return `fault: ${name}, its unmodelled force at ${num(e.level, 1)}x its usual on this gait for 2 s ` +
      `(robot t ${num(e.t_s, 2)} s)` + (e.causes ? `. Likely: ${e.causes}` : "");
  }
  if (e.state === "clear") return `fault cleared: ${name} back to ${num(e.level, 1)}σ (robot t ${num(e.t_s, 2)} s)`;
  return `fault: ${name} at ${num(e.level, 1)}σ RMS, beyond 4σ for 2 s (robot t ${num(e.t_s, 2)} s)` +
    (e.causes ? `. Likely: ${e.causes}` : "");
}

function gaitText(g) {
  return Object.entries(g).map(([k, v]) => `${k} ${v}`).join(" ");
}

export function setupEvents() {
  const log = $("event-log");
  on("event", e => {
    if (e.kind === "link" && e.state !== "up") emit("chart-gap");
    if (e.kind === "mode") return;
    const cls = e.kind === "command_failed" || (e.kind === "link" && e.state === "down") || e.state === "FAILSAFE" ||
      (e.kind === "fault" && e.state === "fault") ? "bad" : "";
    log.prepend(el("li", { class: cls, dataset: { kind: e.kind } }, el("time", { text: wall(e.wall_s) }), " ",
                   el("span", { text: describe(e) })));
    while (log.children.length > MAX) log.lastElementChild?.remove();
  });
}
