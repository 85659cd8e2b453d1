// @ts-check
// The fish's path seen from above, on a 2D canvas beside the 3D view (it costs no WebGL, so it
// stays useful where software WebGL is slow, and when the 3D view is switched off): the estimate
// (the model corrected by the IMU, `est`) as a green line, the open-loop prediction (`pred`) as an
// orange dotted one, the fish as a triangle at its pose (the estimate's, else the prediction's),
// the last KEEP_S seconds of robot time, to scale (equal axes, a scale bar). A path breaks where the
// data does (a jump in robot time, a reconnect, a replay's seek). It follows the same source as the
// charts (live, or this tab's replay). `data-points` (points drawn) and `data-fish` ("x,y" in m)
// are for scripts and tests.
import { on, state } from "./bus.js";
import { palette } from "./theme.js";

/** @typedef {import('./stream-types.js').Sample} Sample */

const KEEP_S = 60;           // robot seconds of path shown
const STEP_M = 0.003;        // a point is kept when the fish moved this far (or a path starts)
const GAP_S = 0.5;           // a jump of robot time this large breaks the paths
const PERIOD_MS = 200;       // drawn at most 5 times a second, and only when something changed
const MIN_SPAN_M = 0.4;      // the smallest square of tank shown

class Path {
  constructor() { this.t = []; this.x = []; this.y = []; }     // NaN x: a break
  clear() { this.t.length = this.x.length = this.y.length = 0; }
  add(t, x, y) {
    const n = this.x.length;
    if (n && !Number.isNaN(this.x[n - 1]) && Math.hypot(x - this.x[n - 1], y - this.y[n - 1]) < STEP_M) return false;
    this.t.push(t); this.x.push(x); this.y.push(y);
    return true;
  }
  break() { const n = this.x.length; if (n && !Number.isNaN(this.x[n - 1])) { this.t.push(NaN); this.x.push(NaN); this.y.push(NaN); } }
  trim(t0) {
    let k = 0;
    while (k < this.t.length && !(this.t[k] >= t0)) k++;
    if (k) { this.t.splice(0, k); this.x.splice(0, k); this.y.splice(0, k); }
  }
}

export class Track2D {
  /** @param {HTMLCanvasElement} canvas */
  constructor(canvas) {
    this.canvas = canvas;
    this.est = new Path();
    this.pred = new Path();
    this.fish = null;            // [x, y, heading] of the fish drawn
    this.lastT = -Infinity;
    this.dirty = true;
    this.lastDraw = 0;
    on("sample", m => { if ((m.source === "replay") === (state.replay !== null)) this.onSample(m); });
    on("replay-state", () => this.reset());
    on("online", up => { if (!up) this.breakAll(); });
    const frame = now => { this.frame(now); requestAnimationFrame(frame); };
    requestAnimationFrame(frame);
  }

  reset() { this.est.clear(); this.pred.clear(); this.fish = null; this.lastT = -Infinity; this.dirty = true; }
  breakAll() { this.est.break(); this.pred.break(); }

  /** @param {Sample} m */
  onSample(m) {
    if (m.t_s < this.lastT - 1e-9) this.reset();                  // another history (a seek back, a new robot)
    else if (m.t_s - this.lastT > GAP_S) this.breakAll();
    this.lastT = m.t_s;
    const e = m.est || null, p = m.pred;
    if (e) this.dirty = this.est.add(m.t_s, e.x_m, e.y_m) || this.dirty; else this.est.break();
    if (p) this.dirty = this.pred.add(m.t_s, p.x_m, p.y_m) || this.dirty; else this.pred.break();
    const at = e || p;
    if (at) this.fish = [at.x_m, at.y_m, at.heading_rad];
  }

  frame(now) {
    if (!this.dirty || now - this.lastDraw < PERIOD_MS || document.hidden) return;
    const w = this.canvas.clientWidth, h = this.canvas.clientHeight;
    if (w < 20 || h < 20) return;
    this.lastDraw = now;
    this.dirty = false;
    this.est.trim(this.lastT - KEEP_S);
    this.pred.trim(this.lastT - KEEP_S);
    this.draw(w, h);
  }

  draw(w, h) {
    const dpr = window.devicePixelRatio || 1;
    const c = this.canvas;
    if (c.width !== Math.round(w * dpr) || c.height !== Math.round(h * dpr)) {
      c.width = Math.round(w * dpr);
      c.height = Math.round(h * dpr);
    }
    const g = /** @type {CanvasRenderingContext2D} */ (c.getContext("2d"));   // (never null for "2d")
    const p = palette();
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.fillStyle = p.bg;
    g.fillRect(0, 0, w, h);
    // bounds of both paths and the fish, square, at least MIN_SPAN_M
    let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
    for (const path of [this.est, this.pred]) {
      for (let i = 0; i < path.x.length; i++) {
        const x = path.x[i], y = path.y[i];
        if (Number.isNaN(x)) continue;
        if (x < x0) x0 = x; if (x > x1) x1 = x; if (y < y0) y0 = y; if (y > y1) y1 = y;
      }
    }
    if (this.fish) {
      x0 = Math.min(x0, this.fish[0]); x1 = Math.max(x1, this.fish[0]);
      y0 = Math.min(y0, this.fish[1]); y1 = Math.max(y1, this.fish[1]);
    }
    g.font = "11px system-ui, sans-serif";
    if (!Number.isFinite(x0)) {
      g.fillStyle = p.muted;
      g.fillText("the path from above: no pose yet (send a gait)", 8, 16);
      c.dataset.points = "0";
      return;
    }
    const pad = 14, top = 18;
    const span = Math.max(MIN_SPAN_M, x1 - x0, y1 - y0) * 1.1;
    const scale = Math.min(w - 2 * pad, h - top - pad) / span;       // px per m, equal on both axes
    const cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
    // x to the right, y up (the tank seen from above, as the 3D view's +z up)
    const X = x => w / 2 + (x - cx) * scale, Y = y => top + (h - top - pad) / 2 - (y - cy) * scale;
    // a grid of round steps, and the scale bar
    const step = niceStep(span / 4);
    g.strokeStyle = p.grid;
    g.lineWidth = 1;
    g.beginPath();
    for (let gx = Math.ceil((cx - span) / step) * step; gx <= cx + span; gx += step) { g.moveTo(X(gx), 0); g.lineTo(X(gx), h); }
    for (let gy = Math.ceil((cy - span) / step) * step; gy <= cy + span; gy += step) { g.moveTo(0, Y(gy)); g.lineTo(w, Y(gy)); }
    g.stroke();
    let points = 0;
    const line = (path, color, dash) => {
      g.strokeStyle = color;
      g.lineWidth = 1.6;
      g.setLineDash(dash);
      g.beginPath();
      let pen = false;
      for (let i = 0; i < path.x.length; i++) {
        if (Number.isNaN(path.x[i])) { pen = false; continue; }
        if (pen) g.lineTo(X(path.x[i]), Y(path.y[i])); else g.moveTo(X(path.x[i]), Y(path.y[i]));
        pen = true;
        points++;
      }
      g.stroke();
      g.setLineDash([]);
    };
    line(this.pred, p.pred, [3, 3]);
    line(this.est, "#2ca02c", []);
    if (this.fish) {
      const [fx, fy, psi] = this.fish, s = 7;
      /** @type {[number, number]} */
      const tip = [X(fx) + s * Math.cos(psi), Y(fy) - s * Math.sin(psi)];
      /** @type {[number, number]} */
      const l = [X(fx) + s * Math.cos(psi + 2.5), Y(fy) - s * Math.sin(psi + 2.5)];
      /** @type {[number, number]} */
      const r = [X(fx) + s * Math.cos(psi - 2.5), Y(fy) - s * Math.sin(psi - 2.5)];
      g.fillStyle = "#4690dc";
      g.beginPath(); g.moveTo(...tip); g.lineTo(...l); g.lineTo(...r); g.closePath(); g.fill();
      c.dataset.fish = `${fx.toFixed(3)},${fy.toFixed(3)}`;
    }
    g.fillStyle = p.ink;
    g.fillText("from above:", 6, 12);
    g.fillStyle = "#2ca02c"; g.fillText("estimate", 72, 12);
    g.fillStyle = p.pred; g.fillText("open loop", 126, 12);
    const bar = step * scale;
    g.strokeStyle = p.ink;
    g.beginPath(); g.moveTo(w - pad - bar, h - 6); g.lineTo(w - pad, h - 6); g.stroke();
    g.fillStyle = p.ink;
    g.fillText(`${+step.toPrecision(2)} m`, w - pad - bar, h - 9);
    c.dataset.points = String(points);
  }
}

/** 1, 2 or 5 times a power of ten, near `x`. */
function niceStep(x) {
  const e = Math.pow(10, Math.floor(Math.log10(x)));
  const f = x / e;
  return (f < 1.5 ? 1 : f < 3.5 ? 2 : f < 7.5 ? 5 : 10) * e;
}
