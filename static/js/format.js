// @ts-check
// Numbers and times as people read them.

/** A number with `digits` decimals, or "-" when there is none. */
export function num(x, digits = 2) {
  return x === null || x === undefined || !Number.isFinite(x) ? "-" : x.toFixed(digits);
}

/** A number with 3 significant digits (0.0123, 1.23, 123), or "-". */
export function sig(x, n = 3) {
  if (x === null || x === undefined || !Number.isFinite(x)) return "-";
  if (x === 0) return "0";
  const p = Math.abs(x) >= 1e5 || Math.abs(x) < 1e-4 ? x.toExponential(n - 1) : x.toPrecision(n);
  return String(Number(p)) === "NaN" ? p : String(Number(p));
}

/** Session or replay time: "12.3 s" or "2:05.1". */
export function clock(s) {
  if (s === null || s === undefined || !Number.isFinite(s)) return "-";
  const sign = s < 0 ? "-" : "";
  s = Math.abs(s);
  const m = Math.floor(s / 60), r = s - 60 * m;
  return m ? `${sign}${m}:${r.toFixed(1).padStart(4, "0")}` : `${sign}${r.toFixed(1)} s`;
}

/** A wall-clock time (Unix seconds) as HH:MM:SS. */
export function wall(unixS) {
  if (!unixS) return "-";
  return new Date(unixS * 1000).toLocaleTimeString([], { hour: "2-digit", minute: "2-digit", second: "2-digit" });
}

/** A share as a percentage. */
export function pct(x, digits = 0) {
  return x === null || x === undefined || !Number.isFinite(x) ? "-" : `${(100 * x).toFixed(digits)}%`;
}

/** A value with its unit (degrees as °). */
export function withUnit(x, unit, digits) {
  const u = unit === "deg" ? "°" : unit ? ` ${unit}` : "";
  return `${digits === undefined ? sig(x) : num(x, digits)}${u}`;
}

/** Decimals that a step of this size needs (0.01 -> 2, 1 -> 0). */
export function stepDigits(step) {
  if (!step || step >= 1) return 0;
  return Math.min(6, Math.max(0, Math.ceil(-Math.log10(step) - 1e-9)));
}

/** The estimator's channels (consistency faults, fault events) as people read them. */
export const CHANNEL_NAMES = { accel_x: "forward acceleration", accel_y: "lateral acceleration", gyro_z: "yaw rate" };
