// Gait sliders that act live: changes go out at most 5 times a second, one request at a time;
// the robot's ACK (or the refusal, with its reason, beside the field at fault) is shown.
import { api, errorText } from "./api.js";

export const SLIDERS = [
  ["freq_hz", "frequency", 0.1, 2.0, 0.01, "Hz"],
  ["tr_pwr", "power frac.", 0.05, 0.9, 0.01, ""],
  ["tr_rec", "recovery frac.", 0.05, 0.9, 0.01, ""],
  ["gamma0_deg", "sweep start", -45, 45, 1, "°"],
  ["gamma1_deg", "sweep end", 0, 90, 1, "°"],
  ["beta_pwr_deg", "feather power", 0, 90, 1, "°"],
  ["beta_rec_deg", "feather recov.", 0, 90, 1, "°"],
  ["scale_left", "left scale", 0, 1.5, 0.01, ""],
  ["scale_right", "right scale", 0, 1.5, 0.01, ""],
  ["stroke_plane_deg", "stroke plane", 0, 90, 1, "°"],
];
const MIN_INTERVAL_MS = 200;

export class GaitPanel {
  constructor(form, ackEl) {
    this.form = form; this.ackEl = ackEl; this.inputs = {};
    this.dirty = false; this.inFlight = false; this.lastSent = 0; this.sent = 0; this.onAck = null;
    const fs = document.createElement("fieldset");
    for (const [name, label, min, max, step, unit] of SLIDERS) {
      const row = document.createElement("div"); row.className = "slider"; row.dataset.field = name;
      row.innerHTML = `<label for="g-${name}">${label}</label><input id="g-${name}" name="${name}" type="range" min="${min}" max="${max}" step="${step}"><output></output>`;
      const input = row.querySelector("input"), out = row.querySelector("output");
      input.addEventListener("input", () => { out.textContent = input.value + unit; this.changed(); });
      this.inputs[name] = { input, out, unit, row };
      fs.appendChild(row);
    }
    form.appendChild(fs); this.fieldset = fs;
  }
  set(values) {
    for (const [name, v] of Object.entries(values || {})) {
      const s = this.inputs[name]; if (!s || v === null || v === undefined) continue;
      s.input.value = v; s.out.textContent = (+s.input.value).toString() + s.unit;
    }
  }
  values() { const v = {}; for (const [n, s] of Object.entries(this.inputs)) v[n] = +s.input.value; return v; }
  setEnabled(on) { this.fieldset.disabled = !on; }
  changed() { this.dirty = true; this.pump(); }
  pump() {
    if (!this.dirty || this.inFlight) return;
    const wait = this.lastSent + MIN_INTERVAL_MS - performance.now();
    if (wait > 0) { clearTimeout(this.timer); this.timer = setTimeout(() => this.pump(), wait); return; }
    this.send();
  }
  async send() {
    this.dirty = false; this.inFlight = true; this.lastSent = performance.now(); this.sent++;
    for (const s of Object.values(this.inputs)) s.row.classList.remove("bad");
    this.show("sending…", "");
    const res = await api("PUT", "/api/gait", this.values());
    this.inFlight = false;
    if (res.ok) {
      const d = res.data;
      this.show(`acked (seq ${d.seq}, ${d.rtt_ms.toFixed(0)} ms): takes effect at robot t = ${d.t_effective_s.toFixed(3)} s`, "ok");
      if (this.onAck) this.onAck(d);
    } else {
      const detail = res.data && res.data.detail;
      if (Array.isArray(detail)) for (const e of detail) { const f = (e.loc || [])[1]; if (this.inputs[f]) this.inputs[f].row.classList.add("bad"); }
      const what = { 422: "refused", 502: "the robot refused", 503: "link down", 504: "no ACK", 409: "not sent" }[res.status] || "failed";
      this.show(`${what}: ${errorText(res)}`, "bad");
    }
    this.pump();
  }
  show(text, cls) { this.ackEl.textContent = text; this.ackEl.className = "ack " + cls; }
}
