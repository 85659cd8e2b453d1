// @ts-check
// Long jobs on the server (a gait map, the optimiser, a fit): their progress in words ("337 of
// 1024 gaits, about 3 s left"), and following a gait lab job (POST answered 202; GET
// /api/lab/jobs/{id} until it ends; DELETE cancels it).
import { api } from "./api.js";

const POLL_MS = 333;           // 3 Hz: progress reads smoothly, the server hardly notices

/** "4 s", "2 min": a duration as a person reads it. @param {number} s */
export function duration(s) {
  if (!(s >= 0)) return "?";
  if (s < 59.5) return `${Math.max(1, Math.round(s))} s`;
  if (s < 3570) return `${Math.round(s / 60)} min`;
  return `${(s / 3600).toFixed(1)} h`;
}

/**
 * A job's progress as one line: "337 of 1024 gaits, about 3 s left" where it knows N; "12 model
 * evaluations (at most 247), 6 s so far" where it does not; its stage while nothing is done yet.
 * @param {?Object} p - the job's progress ({done, of, unit, eta_s, elapsed_s, at_most, stage})
 * @param {number} [elapsedS] - the time since it started, when newer than p.elapsed_s
 * @returns {string}
 */
export function progressText(p, elapsedS) {
  if (!p) return "starting…";
  const elapsed = Math.max(elapsedS ?? 0, p.elapsed_s ?? 0);
  const unit = p.unit || "steps";
  const sofar = elapsed >= 1 ? `, ${duration(elapsed)} so far` : "";
  if (!p.done && p.stage && p.stage !== "fitting" && p.stage !== "searching") return `${p.stage}${sofar}`;
  if (p.of) {
    const left = p.eta_s !== null && p.eta_s !== undefined && p.done > 0
      ? (p.done >= p.of ? ", finishing" : `, about ${duration(p.eta_s)} left`) : sofar;
    return `${p.done} of ${p.of} ${unit}${left}`;
  }
  return `${p.done ?? 0} ${unit}${p.at_most ? ` (at most ${p.at_most})` : ""}${sofar}`;
}

const sleep = ms => new Promise(r => setTimeout(r, ms));

/**
 * Follow a gait lab job until it ends: `onProgress(job)` at each poll; the job as it ended
 * (state done, failed or cancelled), or `{error}` (an answer that was not ok: 403, 404, ...).
 * @param {Object} job - the 202's job
 * @param {(job: Object) => void} onProgress
 * @returns {Promise<{job?: Object, error?: import('./api.js').Answer}>}
 */
export async function follow(job, onProgress) {
  let j = job;
  let unreachable = 0;
  onProgress(j);
  while (j.state === "running") {
    await sleep(POLL_MS);
    const res = await api("GET", `/api/lab/jobs/${encodeURIComponent(j.id)}`);
    if (!res.ok) {
      if (res.status === 0 && ++unreachable < 30) continue;       // the server went away for a moment
      return { error: res };
    }
    unreachable = 0;
    j = res.data.job;
    onProgress(j);
  }
  return { job: j };
}

/** Cancel a gait lab job (its worker is ended). @param {Object} job */
export function cancel(job) {
  return api("DELETE", `/api/lab/jobs/${encodeURIComponent(job.id)}`);
}

/** A 429's advice: "(try again in 4 s)". @param {import('./api.js').Answer} res */
export function retryHint(res) {
  const d = res.data && res.data.detail;
  return res.status === 429 && d && d.retry_after_s ? ` (try again in ${duration(d.retry_after_s)})` : "";
}
