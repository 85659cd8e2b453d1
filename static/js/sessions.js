// Sessions: record, list, replay (a timeline with scrubber, speed and marks), export,
// video tracks, and the comparison of model and measurement (phase folding, what-if).
import { api, errorText, token } from "./api.js";

const $ = id => document.getElementById(id);
const MARK_COLORS = { gait: "#1f77b4", stop: "#555", link_down: "#d62728", link_up: "#2ca02c", failsafe: "#e6a100" };

function fmtTime(s) {
  if (s == null) return "-";
  const m = Math.floor(s / 60), r = s - 60 * m;
  return m ? `${m}:${r.toFixed(1).padStart(4, "0")}` : `${r.toFixed(1)} s`;
}

function download(path) {
  const url = path + (token ? (path.includes("?") ? "&" : "?") + "token=" + encodeURIComponent(token) : "");
  const a = document.createElement("a"); a.href = url; a.download = ""; document.body.appendChild(a); a.click(); a.remove();
}

export class Sessions {
  constructor() {
    this.recording = null; this.replay = null; this.replayInfo = null; this.scrubbing = false;
    $("record").onclick = () => this.toggleRecord();
    $("replay-play").onclick = () => api("POST", this.replay && this.replay.playing ? "/api/replay/pause" : "/api/replay/resume");
    $("replay-stop").onclick = () => api("POST", "/api/replay/stop");
    $("replay-speed").onchange = e => api("POST", "/api/replay/speed", { speed: +e.target.value });
    const scrub = $("replay-scrub");
    scrub.oninput = () => { this.scrubbing = true; if (this.replay) $("replay-time").textContent = fmtTime(this.fromScrub()); };
    scrub.onchange = async () => { this.scrubbing = false; if (this.replay) await api("POST", "/api/replay/seek", { t_s: this.fromScrub() }); };
  }

  fromScrub() { const r = this.replay; return (+$("replay-scrub").value / 1000) * (r.last_s - r.first_s); }

  async load() {
    const gen = this.loadGen = (this.loadGen || 0) + 1;   // only the latest answer is drawn
    const res = await api("GET", "/api/sessions");
    if (gen !== this.loadGen) return;
    if (!res.ok) { $("session-list").innerHTML = `<li class="note">${errorText(res)}</li>`; return; }
    const ul = $("session-list"); ul.innerHTML = "";
    for (const s of res.data.sessions) {
      const li = document.createElement("li");
      li.dataset.id = s.id;
      li.innerHTML = `<span class="name" title="${s.notes || ""}">${s.id}. ${s.name}</span>
        <span class="note">${fmtTime(s.duration_s)}${s.state === "recording" ? " ●" : s.state === "interrupted" ? " (interrupted)" : ""}</span>`;
      const add = (label, title, fn) => { const b = document.createElement("button"); b.className = "small"; b.textContent = label; b.title = title; b.onclick = fn; li.appendChild(b); };
      if (s.state !== "recording") add("▶", "replay", () => this.play(s.id));
      add("csv", "export CSV (MATLAB readtable)", () => download(`/api/sessions/${s.id}/export?format=csv`));
      add("mcap", "export MCAP (Foxglove)", () => download(`/api/sessions/${s.id}/export?format=mcap`));
      if (s.state !== "recording") add("≈", "compare model and measurement", () => this.compare(s.id));
      add("…", "rename, notes, video track, delete", () => this.more(s));
      ul.appendChild(li);
    }
  }

  async toggleRecord() {
    if (this.recording) {
      const res = await api("POST", `/api/sessions/${this.recording.session_id}/stop`);
      if (!res.ok) $("recording").textContent = errorText(res);
    } else {
      const res = await api("POST", "/api/sessions", { name: $("session-name").value || "", notes: "" });
      if (!res.ok) $("recording").textContent = errorText(res);
    }
    setTimeout(() => this.load(), 300);
  }

  async play(id) {
    const res = await api("POST", "/api/replay", { session_id: id, speed: +$("replay-speed").value, start_s: 0 });
    if (!res.ok) { $("recording").textContent = errorText(res); return; }
    const info = await api("GET", `/api/sessions/${id}`);
    this.replayInfo = info.ok ? info.data : null;
    this.drawMarks();
  }

  drawMarks() {
    const box = $("replay-marks"); box.innerHTML = "";
    const info = this.replayInfo; if (!info || !info.duration_s) return;
    for (const m of info.marks) {
      const span = document.createElement("span");
      span.style.left = `${100 * (m.sess_s - (info.first_s || 0)) / info.duration_s}%`;
      span.style.background = MARK_COLORS[m.kind] || "#888"; span.title = `${fmtTime(m.sess_s)}: ${m.label}`;
      box.appendChild(span);
    }
  }

  async more(s) {
    const what = prompt(`Session ${s.id} "${s.name}": type\n  name NEW NAME\n  notes TEXT\n  track (to import a Tracker CSV)\n  delete`, "");
    if (!what) return;
    const [cmd, ...rest] = what.trim().split(" ");
    const arg = rest.join(" ");
    let res;
    if (cmd === "name") res = await api("PATCH", `/api/sessions/${s.id}`, { name: arg });
    else if (cmd === "notes") res = await api("PATCH", `/api/sessions/${s.id}`, { notes: arg });
    else if (cmd === "delete") res = await api("DELETE", `/api/sessions/${s.id}`);
    else if (cmd === "track") { this.importTrack(s.id); return; }
    if (res && !res.ok) alert(errorText(res));
    this.load();
  }

  importTrack(id) {
    const input = document.createElement("input"); input.type = "file"; input.accept = ".csv,.txt,text/csv";
    input.onchange = async () => {
      const form = new FormData(); form.append("file", input.files[0]);
      const headers = {}; if (token) headers["Authorization"] = "Bearer " + token;
      const r = await fetch(`/api/sessions/${id}/tracks`, { method: "POST", body: form, headers });
      const d = await r.json().catch(() => ({}));
      alert(r.ok ? `track "${d.name}": ${d.frames} frames, offset ${d.offset_s.toFixed(3)} s (${d.aligned_by})`
                 : `not imported: ${(d.detail && d.detail.msg) || r.status}`);
      if (r.ok) this.compare(id);
    };
    input.click();
  }

  async compare(id, whatIf = false) {
    const panel = $("compare"); panel.hidden = false;
    const [rec, wi, info, data] = await Promise.all([
      api("GET", `/api/sessions/${id}/compare`),
      whatIf ? api("POST", `/api/sessions/${id}/whatif`, { variant: "extended" }) : Promise.resolve(null),
      api("GET", `/api/sessions/${id}`),
      api("GET", `/api/sessions/${id}/data?max_points=1500`)]);
    if (!rec.ok) { panel.textContent = errorText(rec); return; }
    if (wi && !wi.ok) { panel.textContent = errorText(wi); return; }
    const c = rec.data, o = c.overall, f = c.folding;
    const num = (x, d = 3) => x == null ? "-" : x.toFixed(d);
    const line = (label, r) => `${label}: RMSE ${num(r.rmse, 4)} m/s², r ${num(r.correlation)}, peak ratio ${num(r.peak_ratio, 2)}, trough ratio ${num(r.trough_ratio, 2)}`;
    panel.innerHTML = `<div class="row"><b>${c.name}</b> · forward acceleration · ${c.segments.length} gait segment(s) ·
      ${line("model " + c.model.variant, o)}${wi ? " · " + line("what-if " + wi.data.model.variant, wi.data.overall) : ""}
      <button class="small" id="whatif">${whatIf ? "recorded only" : "what if: extended"}</button>
      <button class="small" id="compare-csv">csv</button><button class="small" id="compare-close">close</button></div>
      <div class="row" style="height:210px"><div id="fold" style="flex:1;height:100%"></div><div id="overview" style="flex:1.4;height:100%"></div></div>`;
    $("compare-close").onclick = () => { panel.hidden = true; };
    $("whatif").onclick = () => this.compare(id, !whatIf);
    $("compare-csv").onclick = () => download(`/api/sessions/${id}/export?format=csv&table=comparison`);
    const cfg = { displaylogo: false, responsive: true };
    const margin = { l: 46, r: 10, t: 24, b: 30 };
    if (f) {
      const band = (mean, std, name, color) => [
        { x: f.phase, y: mean.map((m, i) => m == null ? null : m + std[i]), mode: "lines", line: { width: 0 }, showlegend: false, hoverinfo: "skip" },
        { x: f.phase, y: mean.map((m, i) => m == null ? null : m - std[i]), mode: "lines", line: { width: 0 }, fill: "tonexty",
          fillcolor: color + "33", showlegend: false, hoverinfo: "skip" },
        { x: f.phase, y: mean, mode: "lines", name, line: { color, width: 2 } }];
      const traces = [...band(f.mean_0, f.std_0, "measured", "#1f77b4"), ...band(f.mean_1, f.std_1, "predicted", "#ff7f0e")];
      const wf = wi && wi.data.folding;
      if (wf) traces.push({ x: wf.phase, y: wf.mean_1, mode: "lines", name: `what-if (${wi.data.model.variant})`, line: { color: "#2ca02c", width: 2, dash: "dot" } });
      Plotly.newPlot("fold", traces, { margin, title: { text: `phase folding, ${fmtTime(f.start_s)}–${fmtTime(f.end_s)}: mean ± sd`, font: { size: 12 } },
        xaxis: { title: { text: "phase of the fin beat" } }, yaxis: { title: { text: "m/s²" } }, legend: { font: { size: 10 } } }, cfg);
    }
    // the session in time: the IMU, the model (recorded, and what-if), and each video track
    const traces = [];
    if (data.ok && data.data.t_s.length) {
      const d = data.data, mid = ch => d.channels[ch].min.map((v, i) => v == null ? null : (v + d.channels[ch].max[i]) / 2);
      traces.push({ x: d.t_s, y: mid("ax"), name: "IMU", mode: "lines", line: { color: "#1f77b4", width: 1 } });
      traces.push({ x: d.t_s, y: mid("p_ax"), name: "model", mode: "lines", line: { color: "#ff7f0e", width: 1 } });
    }
    if (wi && wi.data.what_if) {
      const w = wi.data.what_if;
      traces.push({ x: w.t_s, y: w.pred_ax.min.map((v, i) => v == null ? null : (v + w.pred_ax.max[i]) / 2), name: "what-if",
                    mode: "lines", line: { color: "#2ca02c", width: 1, dash: "dot" } });
    }
    for (const t of (info.ok ? info.data.tracks : [])) {
      const tr = await api("GET", `/api/sessions/${id}/tracks/${t.id}`);
      if (tr.ok) traces.push({ x: tr.data.points.t_s, y: tr.data.points.a_forward_m_s2, name: `video: ${t.name}`, mode: "lines",
                               line: { color: "#9467bd", width: 1.5 } });
    }
    Plotly.newPlot("overview", traces, { margin, title: { text: "forward acceleration over the session", font: { size: 12 } },
      xaxis: { title: { text: "session time (s)" } }, yaxis: { title: { text: "m/s²" } }, legend: { font: { size: 10 } } }, cfg);
  }

  onStatus(s) {
    this.recording = s.recording;
    const r = s.recording;
    $("record").textContent = r ? "stop" : "record";
    $("recording").textContent = r ? `recording "${r.name}" (#${r.session_id}): ${fmtTime(r.duration_s)}, ${r.samples} samples`
      + (r.error ? ` — ${r.error}` : "") : "";
    this.replay = s.replay;
    const tl = $("timeline");
    tl.hidden = !s.replay;
    if (s.replay) {
      const rp = s.replay, span = (rp.last_s - rp.first_s) || 1;
      $("replay-play").textContent = rp.playing ? "pause" : "play";
      if (!this.scrubbing) {
        $("replay-scrub").value = Math.round(1000 * (rp.position_s - rp.first_s) / span);
        $("replay-time").textContent = `${fmtTime(rp.position_s - rp.first_s)} / ${fmtTime(span)} · ${rp.name}`;
      }
    }
  }

  onEvent(e) {
    if (e.kind === "session" || (e.kind === "replay" && e.state === "stopped")) this.load();
  }
}
