"""A recorded session smoothed: the estimator (``model.estimator``) run forward over its IMU
samples, with a video track's positions as fixes, then backwards (the unscented
Rauch-Tung-Striebel smoother), so that the estimated path, speed and heading at every instant
use the whole record: the IMU before and after it, and the camera (docs/sessions.md,
"Smoothed"). Offline work: the server runs :func:`smooth_job` in a worker process with a time
limit; ``fintwin sessions smooth ID`` runs it here.

What goes in is what the live estimator sees: the forward and lateral specific force levelled
with the IMU's own attitude and the gyro's z (``app.calibrate.recording``), each gait and hold
at the robot time it began, the phase the robot reported. A track's positions are in the
camera's frame: the estimate starts at the track's first position (interpolated at the first
sample) with the heading of its first centimetres of motion (spread ``HEADING_STD_RAD``), and
its own X, Y are the track's from there. Without a track the path is the IMU's and the model's
alone (its spread says how little that is).

The smoother keeps every propagation (about 5 kB each at 14 states): at most ``MAX_SPAN_S`` of
robot time is smoothed at once (the track's span, or the session's first ``MAX_SPAN_S``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import numpy as np

from app.calibrate import recording, start_params
from app.profiles import Profiles
from app.session.store import Store
from model.estimator import Estimator, EstimatorNoise
from model.simulate import State

MAX_SPAN_S = 300.0  # robot time smoothed at once
MAX_POINTS = 4000  # the answer's rows at most (thinned evenly)
HEADING_STD_RAD = 0.5  # the camera's frame against the fish's, before the track says
DEFAULT_SIGMA_M = 0.005  # a track's position error, one standard deviation


class SmoothError(ValueError):
    """A session that cannot be smoothed (no samples, no gait, a window that holds nothing)."""


def _heading_of(points: np.ndarray, moved_m: float = 0.01) -> float | None:
    """The direction of a track's first ``moved_m`` of motion (None if it never moves that far)."""
    d = np.hypot(points[:, 1] - points[0, 1], points[:, 2] - points[0, 2])
    far = np.flatnonzero(d >= moved_m)
    if not far.size:
        return None
    k = int(far[0])
    return math.atan2(points[k, 2] - points[0, 2], points[k, 1] - points[0, 1])


def smooth(
    store: Store,
    session_id: int,
    *,
    start: str | None = None,
    profiles: Profiles | None = None,
    track_id: int | None = None,
    sigma_m: float = DEFAULT_SIGMA_M,
    from_s: float | None = None,
    to_s: float | None = None,
) -> dict[str, Any]:
    """The session's smoothed state (session time, robot time, X, Y, heading, u, v, speed, each
    with one standard deviation) and, with a track (``track_id``, default the last imported),
    the RMS distance of the smoothed path from the track's positions."""
    if not (isinstance(sigma_m, int | float) and math.isfinite(sigma_m) and 1e-4 <= sigma_m <= 1.0):
        raise SmoothError("sigma_m must be between 0.0001 and 1 m")
    rec = recording(store, session_id)
    params, model_name = start_params(store, session_id, start, profiles or Profiles(store.data_dir))
    clock = store.array(session_id, ("t_s", "sess_s", "phase"))
    t_all = rec.t_s
    # session time = robot time + shift over the recording's run of the robot's clock
    sel = (clock[:, 0] >= t_all[0]) & (clock[:, 0] <= t_all[-1])
    shift = float(np.median(clock[sel, 1] - clock[sel, 0]))
    phase_of = dict(zip(clock[sel, 0].tolist(), clock[sel, 2].tolist(), strict=True))
    tracks = store.tracks(session_id)
    track = None
    if track_id is not None:
        track = next((t for t in tracks if t["id"] == track_id), None)
        if track is None:
            raise SmoothError(f"session {session_id} has no track {track_id}")
    elif tracks:
        track = tracks[-1]
    fixes = np.zeros((0, 3))
    if track is not None:
        p = track["points"]
        fixes = np.column_stack([p[:, 0] + track["offset_s"] - shift, p[:, 1], p[:, 2]])  # robot time, x, y
        fixes = fixes[np.all(np.isfinite(fixes), axis=1)]
    lo = t_all[0] if from_s is None else float(from_s) - shift
    hi = t_all[-1] if to_s is None else float(to_s) - shift
    if track is not None and len(fixes) and from_s is None and to_s is None:
        lo, hi = max(lo, fixes[0, 0]), min(hi, fixes[-1, 0])
    hi = min(hi, lo + MAX_SPAN_S)
    keep = (t_all >= lo) & (t_all <= hi) & np.all(np.isfinite(rec.meas), axis=1)
    if keep.sum() < 10:
        raise SmoothError("the window holds fewer than 10 IMU samples: nothing to smooth")
    t = t_all[keep]
    meas = rec.meas[keep]
    fixes = fixes[(fixes[:, 0] >= t[0]) & (fixes[:, 0] <= t[-1])] if len(fixes) else fixes

    # where it starts: the recording's initial state if the window begins with it (else at rest),
    # at the track's first position and heading when there is a track
    initial = rec.initial if t[0] <= t_all[0] + 1e-9 else State()
    noise = EstimatorNoise()
    if len(fixes):
        x0 = float(np.interp(t[0], fixes[:, 0], fixes[:, 1]))
        y0 = float(np.interp(t[0], fixes[:, 0], fixes[:, 2]))
        psi = _heading_of(fixes)
        initial = State(initial.u_m_s, initial.v_m_s, initial.r_rad_s, x0, y0, psi if psi is not None else 0.0)
        noise = EstimatorNoise(initial_position_m=max(sigma_m, 0.005), initial_heading_rad=HEADING_STD_RAD)
    est = Estimator(params, noise, t_s=float(t[0]), initial=initial, record=True)
    for ts, motion in zip(rec.schedule.times_s, rec.schedule.motions, strict=True):
        est.schedule(motion, ts)
    k_fix = 0
    n_fix = len(fixes)
    for k in range(len(t)):
        tk = float(t[k])
        while k_fix < n_fix and fixes[k_fix, 0] <= tk:
            est.update_position(float(fixes[k_fix, 1]), float(fixes[k_fix, 2]), sigma_m, t_s=float(fixes[k_fix, 0]))
            k_fix += 1
        if k == 0:
            continue
        ph = phase_of.get(tk)  # the phase the robot reported (NaN while no gait ran)
        est.update_imu(
            tk,
            float(meas[k, 0]),
            float(meas[k, 1]),
            float(meas[k, 2]),
            phase=float(ph) if ph is not None and math.isfinite(ph) else None,
        )
    sm = est.smooth()
    i_x, i_y, i_psi = sm.names.index("x_m"), sm.names.index("y_m"), sm.names.index("psi_rad")
    i_u, i_v = sm.names.index("u_m_s"), sm.names.index("v_m_s")
    out: dict[str, Any] = {
        "session_id": session_id,
        "model": model_name,
        "samples": int(len(t)),
        "fixes": int(n_fix),
        "sigma_m": sigma_m,
        "robot_to_session_s": shift,
    }
    if track is not None:
        ok = (fixes[:, 0] >= sm.t_s[0]) & (fixes[:, 0] <= sm.t_s[-1])
        dx = np.interp(fixes[ok, 0], sm.t_s, sm.mean[:, i_x]) - fixes[ok, 1]
        dy = np.interp(fixes[ok, 0], sm.t_s, sm.mean[:, i_y]) - fixes[ok, 2]
        out["track"] = {
            "id": track["id"],
            "name": track["name"],
            "rms_m": round(float(np.sqrt(np.mean(dx**2 + dy**2))), 5) if ok.any() else None,
        }
    else:
        out["track"] = None
    step = max(1, -(-len(sm.t_s) // MAX_POINTS))
    rows = slice(None, None, step)

    def col(a: np.ndarray, digits: int = 6) -> list[float]:
        return cast(list[float], np.round(a[rows], digits).tolist())

    out["points"] = {
        "t_s": col(sm.t_s + shift),
        "robot_t_s": col(sm.t_s),
        "x_m": col(sm.mean[:, i_x]),
        "x_std_m": col(sm.std[:, i_x]),
        "y_m": col(sm.mean[:, i_y]),
        "y_std_m": col(sm.std[:, i_y]),
        "heading_rad": col(sm.mean[:, i_psi]),
        "heading_std_rad": col(sm.std[:, i_psi]),
        "u_m_s": col(sm.mean[:, i_u]),
        "u_std_m_s": col(sm.std[:, i_u]),
        "v_m_s": col(sm.mean[:, i_v]),
        "v_std_m_s": col(sm.std[:, i_v]),
        "speed_m_s": col(sm.speed_m_s),
        "speed_std_m_s": col(sm.speed_std_m_s),
    }
    return out


def smooth_job(
    data_dir: str,
    session_id: int,
    start: str | None,
    track_id: int | None,
    sigma_m: float,
    from_s: float | None,
    to_s: float | None,
    progress: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """The server's smoothing, in a worker process."""
    store = Store.open(Path(data_dir))
    return smooth(
        store,
        session_id,
        start=start,
        profiles=Profiles(Path(data_dir)),
        track_id=track_id,
        sigma_m=sigma_m,
        from_s=from_s,
        to_s=to_s,
    )
