"""Model against measurement, per session and per gait segment: the paper's Figs. 9-10 done
for the user.

For the forward and lateral acceleration and the yaw rate: RMSE and correlation of predicted
against measured, the ratio of their peaks (positive and negative), per gait segment and
overall; stroke-phase folding (the samples cut into fin-beat cycles by the phase the robot
reported and averaged per phase bin, with the spread as a band); and, for each video track,
its speed against the predicted speed. What-if: the same, with the prediction re-run over the
recorded session by another variant, parameters or profile.

**Which measurement**: the model is planar, so the forward and lateral acceleration compared
are the accelerometer's specific force *levelled* with the attitude the IMU itself measures
(:func:`measured`: ``model.attitude.level_series``, the complementary filter the live
predictor runs), as the live fidelity, the estimator and the fits compare them; the yaw rate
is the gyro's z. The session keeps the raw readings; levelling is done here, on every
comparison (the recorded prediction's and a what-if's alike). As live, the filter is aided by
the prediction being compared (its forward and lateral acceleration are taken out of the
reading before it is used as "up"): an IMU alone takes a sustained or slow forward
acceleration for a tilt, and an unaided filter would level a share of the real signal away
(15% of a 1 Hz beat's folded cycle). So these figures are the live fidelity's. The fits, which
try many candidate models on one recording, level without aid and pass each candidate through
the filter's response instead (``model.calibrate.level_response``); to first order both leave
the same residual.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from app.link.messages import Imu
from app.predictor import Predictor
from app.session.store import Store, bucketize, clean_floats, took_effect_s
from model import FishParams, Gait
from model.attitude import level_series
from model.params import DEG
from model.stepper import Hold

PHASE_BINS = 50
# channel -> (measured column, predicted column, what it is); ax and ay are compared levelled (``measured``)
CHANNELS = {"accel_x": ("ax", "p_ax", "forward acceleration (levelled), m/s^2"),
            "accel_y": ("ay", "p_ay", "lateral acceleration (levelled), m/s^2"),
            "yaw_rate": ("gz", "p_gz", "yaw rate, rad/s")}
COLUMNS = ("sess_s", "t_s", "phase", "ax", "ay", "az", "gx", "gy", "gz", "p_ax", "p_ay", "p_gz", "p_speed")
IMU_COLUMNS = ("t_s", "ax", "ay", "az", "gx", "gy", "gz")     # what ``measured`` needs, in its order
LEVEL_GAIN_PER_S = 1.0          # the attitude filter's gain, as the live predictor's (AttitudeFilter())


def measured(imu: np.ndarray, linear_m_s2: np.ndarray | None = None) -> np.ndarray:
    """The channels the model is compared with, from a recording's raw IMU rows (``IMU_COLUMNS``:
    robot time, the accelerometer's three axes, the gyro's three, body axes): (n, 3) of the
    forward and lateral specific force levelled with the IMU's own roll and pitch (the live
    predictor's complementary filter, run over the recording from its first sample) and the
    gyro's z. A row with a non-finite reading stays non-finite. ``linear_m_s2`` (n, 3): the
    body's acceleration as a model predicts it, to aid the filter (``level_series``)."""
    if len(imu) == 0:
        return np.zeros((0, 3))
    lev = level_series(imu[:, 0], imu[:, 4:7], imu[:, 1:4], LEVEL_GAIN_PER_S, linear_m_s2)
    return np.ascontiguousarray(np.column_stack([lev[:, 0], lev[:, 1], imu[:, 6]]))


def metrics(meas: np.ndarray, pred: np.ndarray) -> dict[str, float | int | None]:
    ok = np.isfinite(meas) & np.isfinite(pred)
    m, p = meas[ok], pred[ok]
    if len(m) < 2:
        return {"n": int(len(m)), "rmse": None, "correlation": None, "peak_ratio": None, "trough_ratio": None}
    corr = float(np.corrcoef(m, p)[0, 1]) if m.std() > 0 and p.std() > 0 else None
    return {
        "n": int(len(m)),
        "rmse": float(np.sqrt(np.mean((p - m) ** 2))),
        "correlation": corr,
        "peak_ratio": float(p.max() / m.max()) if m.max() > 0 else None,       # predicted / measured
        "trough_ratio": float(p.min() / m.min()) if m.min() < 0 else None,
        "measured_peak": float(m.max()), "predicted_peak": float(p.max()),
        "measured_trough": float(m.min()), "predicted_trough": float(p.min()),
    }


def fold(phase: np.ndarray, *signals: np.ndarray, bins: int = PHASE_BINS) -> dict[str, Any]:
    """Mean and standard deviation of each signal per phase bin (phase in [0, 1))."""
    ok = np.isfinite(phase)
    for s in signals:
        ok &= np.isfinite(s)
    idx = np.minimum((phase[ok] * bins).astype(int), bins - 1)
    counts = np.bincount(idx, minlength=bins).astype(float)
    out: dict[str, Any] = {"phase": ((np.arange(bins) + 0.5) / bins).tolist(), "count": counts.astype(int).tolist()}
    for k, s in enumerate(signals):
        v = s[ok]
        total = np.bincount(idx, weights=v, minlength=bins)
        sq = np.bincount(idx, weights=v * v, minlength=bins)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = total / counts
            std = np.sqrt(np.maximum(sq / counts - mean**2, 0.0))
        out[f"mean_{k}"] = [None if not math.isfinite(x) else float(x) for x in mean]
        out[f"std_{k}"] = [None if not math.isfinite(x) else float(x) for x in std]
    return out


def commands(events: list[dict[str, Any]]) -> list[tuple[float, str, Any, float]]:
    """The acked commands of a session, in order: (robot time acked, GAIT/STOP/POSE, the gait in
    degrees or the pose, robot time it took effect); the gait running at the start first."""
    out = []
    for e in events:
        if e["kind"] == "session" and e.get("gait") and e.get("t_effective_s") is not None:
            out.append((e["t_s"], "GAIT", e["gait"], e["t_effective_s"]))
        elif e["kind"] == "ack" and e.get("command") in ("GAIT", "STOP", "POSE") and e.get("t_s") is not None:
            out.append((e["t_s"], e["command"], e.get("gait") or e.get("joint_angles_deg"), e["t_effective_s"]))
    return out


def segments(events: list[dict[str, Any]], end_s: float) -> list[dict[str, Any]]:
    """Gait segments, in session time: from each acked command's effect to the next's."""
    cuts = []
    for e in events:
        if e.get("sess_s") is None:
            continue
        if e["kind"] == "session" and e.get("gait"):                 # the gait running at the start
            cuts.append((e["sess_s"], "GAIT", e["gait"]))
        elif e["kind"] == "ack" and e.get("command") in ("GAIT", "STOP", "POSE"):
            cuts.append((max(took_effect_s(e["sess_s"], e), e["sess_s"]), e["command"], e.get("gait")))
    cuts.sort(key=lambda c: c[0])
    out = []
    for i, (at, cmd, gait) in enumerate(cuts):
        stop = cuts[i + 1][0] if i + 1 < len(cuts) else end_s
        if cmd == "GAIT" and stop > at:
            out.append({"start_s": round(at, 3), "end_s": round(stop, 3), "gait": gait})
    return out


def compare(store: Store, session_id: int, params: FishParams | None = None) -> dict[str, Any]:
    """The comparison of a session (with the recorded prediction, or a what-if one)."""
    info = store.get(session_id)
    a = store.array(session_id, COLUMNS)
    events = store.events(session_id)
    out: dict[str, Any] = {"session_id": session_id, "name": info["name"], "channel": CHANNELS["accel_x"][2]}
    col = {c: i for i, c in enumerate(COLUMNS)}
    if params is None:
        out["model"] = {"variant": info["model"].get("variant"), "flags": info["model"].get("flags"),
                        "profile": info["model"].get("profile"), "what_if": False}
    else:
        out["model"] = {"variant": params.variant_name, "flags": params.options.flags(), "what_if": True}
    if len(a) == 0:
        empty = metrics(np.zeros(0), np.zeros(0))
        return {**out, "overall": empty, "segments": [], "folding": None, "tracks": [],
                "channels": {k: {"what": w, "overall": empty, "segments": []} for k, (_, _, w) in CHANNELS.items()},
                "prediction": np.zeros(0)}
    sess, phase = a[:, 0], a[:, 2]
    if params is None:
        pred = {k: a[:, col[p]] for k, (_, p, _) in CHANNELS.items()}
        speed = a[:, col["p_speed"]]
    else:
        pred, speed = rerun(a, events, params)
    shown = pred["accel_x"]                    # the prediction itself, for the what-if's chart
    linear = np.column_stack([pred["accel_x"], pred["accel_y"], np.zeros(len(a))])
    lev = measured(a[:, [col[c] for c in IMU_COLUMNS]], linear)
    meas = {"accel_x": lev[:, 0], "accel_y": lev[:, 1], "yaw_rate": lev[:, 2]}
    segs = segments(events, float(sess[-1]) + 1e-9)
    channels: dict[str, dict[str, Any]] = {}
    per_channel: dict[str, list[dict[str, Any]]] = {}
    for key, (_, _, what) in CHANNELS.items():
        per = []
        for seg in segs:
            m = (sess >= seg["start_s"]) & (sess < seg["end_s"])
            per.append({**seg, **metrics(meas[key][m], pred[key][m])})
        per_channel[key] = per
        channels[key] = {"what": what, "overall": metrics(meas[key], pred[key]), "segments": per}
    out["channels"] = channels
    # the forward acceleration, as version 1 reported it (with the phase folding per segment)
    out["overall"] = channels["accel_x"]["overall"]
    out["segments"] = []
    for s in per_channel["accel_x"]:
        m = (sess >= s["start_s"]) & (sess < s["end_s"])
        out["segments"].append({**s, "folding": fold(phase[m], meas["accel_x"][m], pred["accel_x"][m])})
    longest = max(out["segments"], key=lambda s: s["end_s"] - s["start_s"]) if out["segments"] else None
    out["folding"] = None if longest is None else {**longest["folding"], "start_s": longest["start_s"],
                                                   "end_s": longest["end_s"], "gait": longest["gait"]}
    out["tracks"] = [track_speed(t, sess, speed) for t in store.tracks(session_id)]
    out["prediction"] = shown
    return out


def track_speed(track: dict[str, Any], sess: np.ndarray, pred_speed: np.ndarray) -> dict[str, Any]:
    """A video track's speed against the predicted speed, where they overlap."""
    p = track["points"]
    ts = p[:, 0] + track["offset_s"]
    video = np.hypot(p[:, 3], p[:, 4])
    inside = (sess >= ts[0]) & (sess <= ts[-1])
    v = np.interp(sess[inside], ts, video)
    return {"id": track["id"], "name": track["name"], "what": "speed, m/s (video against predicted)",
            "speed": metrics(v, pred_speed[inside]),
            "video_mean_speed_m_s": None if not inside.any() else float(np.mean(v)),
            "predicted_mean_speed_m_s": None if not np.isfinite(pred_speed[inside]).any()
            else float(np.nanmean(pred_speed[inside]))}


def rerun(a: np.ndarray, events: list[dict[str, Any]], params: FishParams) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The prediction re-made over a recorded session (``COLUMNS`` rows) with ``params``: the
    same predictor as live, fed the recorded IMU times and phases and the acked commands
    (each ack event carries its command's gait or pose). Per channel, and the speed."""
    pred = Predictor(params, estimate=False)
    cmds = commands(events)
    out = np.full((len(a), 4), np.nan)
    k = 0
    for i, row in enumerate(a):
        t_s = row[1]
        while k < len(cmds) and cmds[k][0] <= t_s:
            _, command, payload, t_eff = cmds[k]
            if command == "GAIT" and payload:
                pred.gait_acked(Gait.from_degrees(**payload), t_eff)
            elif command == "STOP":
                pred.hold_acked(Hold.neutral().joint_angles_rad, t_eff)
            elif command == "POSE" and payload:
                pred.hold_acked(tuple(x * DEG for x in payload), t_eff)
            k += 1
        ph = None if not math.isfinite(row[2]) else float(row[2])
        p = pred.on_imu(Imu(0, float(t_s), ph, *map(float, row[3:9])))
        if p is not None:
            out[i] = (p.accel_m_s2[0], p.accel_m_s2[1], p.gyro_rad_s[2], p.speed_m_s)
    return {"accel_x": out[:, 0], "accel_y": out[:, 1], "yaw_rate": out[:, 2]}, out[:, 3]


def plain(result: dict[str, Any]) -> dict[str, Any]:
    """A comparison as JSON (without the prediction array)."""
    return {k: v for k, v in result.items() if k != "prediction"}


def decimated(store: Store, session_id: int, pred: np.ndarray, max_points: int = 2000) -> dict[str, Any]:
    """A re-run prediction as /data shows a channel: min and max per bucket over the session."""
    t = store.array(session_id, ("sess_s",))[:, 0]
    if len(t) == 0:
        return {"t_s": [], "pred_ax": {"min": [], "max": []}}
    rows = np.column_stack([t, pred])
    if len(rows) > max_points:
        n = max(1, max_points // 2)
        b = bucketize(rows, t[0], max((t[-1] - t[0]) / n, 1e-9), n)
    else:
        b = np.column_stack([t, t, pred, pred])
    return {"t_s": clean_floats((b[:, 0] + b[:, 1]) / 2),
            "pred_ax": {"min": clean_floats(b[:, 2]), "max": clean_floats(b[:, 3])}}
