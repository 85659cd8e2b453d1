// @ts-check
// ONE banner area for what the user must know now: the server lost (reconnecting), the link
// down (with its reason), FAILSAFE (with "resume gait" for whoever may send it), and data
// that stopped. Each line goes as soon as its cause does.
import { on, state } from "./bus.js";
import { $, el } from "./dom.js";
import { num } from "./format.js";
import { allowed } from "./perms.js";
import { reconnect, retryNow } from "./stream.js";

/** @typedef {import('./stream-types.js').Status} Status */

export class Banner {
  /** @param {import('./gait.js').GaitPanel} gait */
  constructor(gait, board) {
    this.gait = gait;
    this.board = board;
    this.key = "";
    this.linkDetail = "";       // the last link event's reason (kept until the link is up)
    on("status", () => this.render());
    on("online", () => this.render());
    on("stale", () => this.render());
    on("event", e => {
      if (e.kind === "link") { this.linkDetail = e.state === "up" ? "" : e.detail || this.linkDetail; this.render(); }
    });
    setInterval(() => { if (!state.online || this.board.stale) this.render(); }, 500);
  }

  /** The lines to show, most urgent first: [kind, text, action?]. */
  lines() {
    const out = [];
    if (!state.online) {
      const s = Math.max(0, (reconnect.at - performance.now()) / 1000);
      out.push(["lost", `server lost: the page is not connected; reconnecting in ${num(s, 0)} s (attempt ${reconnect.attempt})`,
                { label: "retry now", run: retryNow, needs: null }]);
      return out;
    }
    const s = state.status;
    const link = s && s.link;
    if (!link || link.state === "none" || link.state === "stopped") {
      out.push(["down", "no robot link: choose one in “Robot link” (the charts wait)", null]);
    } else if (link.state === "down") {
      out.push(["down", `link down: ${link.last_error || this.linkDetail || "no reason given"} (${link.url})`, null]);
    } else if (link.state === "connecting") {
      out.push(["warn", `link connecting to ${link.url}…`, null]);
    } else if (link.state === "stale") {
      out.push(["warn", `link stale: nothing heard from the robot for ${num(link.silent_s, 1)} s${link.last_error ? ": " + link.last_error : ""}`, null]);
    }
    if (s && s.gait && s.gait.robot_state === "FAILSAFE") {
      const can = allowed().live && this.gait.lastAcked;
      out.push(["bad", "FAILSAFE: the robot heard no host line for 1.5 s and set its fins neutral",
                can ? { label: "resume gait", run: () => this.gait.resume(), needs: "live" } : null]);
    }
    if (s && s.gait && s.gait.faults && s.gait.faults.length) {
      out.push(["warn", `robot faults: ${s.gait.faults.join(", ")}`, null]);
    }
    if (this.board.stale && link && link.state === "up") {
      out.push(["warn", "no samples for over a second: the charts and numbers are greyed", null]);
    }
    if (s && s.recording && s.recording.error) out.push(["bad", `recording: ${s.recording.error}`, null]);
    return out;
  }

  render() {
    const lines = this.lines();
    const key = JSON.stringify(lines.map(([k, t, a]) => [k, t, a && a.label]));
    if (key === this.key) return;
    this.key = key;
    const box = $("banner");
    box.replaceChildren(...lines.map(([kind, text, action]) => {
      const row = el("div", { class: `banner-line ${kind}`, dataset: { kind } }, el("span", { text }));
      if (action) {
        const b = el("button", { type: "button", text: action.label });
        if (action.needs) b.dataset.needs = action.needs;
        b.addEventListener("click", action.run);
        row.appendChild(b);
      }
      return row;
    }));
    box.hidden = lines.length === 0;
  }
}
