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

import io
import math
from typing import Any

import numpy as np

from app.link.messages import Imu
from app.predictor import Predictor
from app.session.store import Store, took_effect_s
from app.session.thinning import bucketize, clean_floats
from model import FishParams, Gait
from model._typing import FloatArray
from model.attitude import level_series
from model.params import DEG
from model.stepper import Hold

PHASE_BINS = 50
# channel -> (measured column, predicted column, what it is); ax and ay are compared levelled (``measured``)
CHANNELS = {
    "accel_x": ("ax", "p_ax", "forward acceleration (levelled), m/s^2"),
    "accel_y": ("ay", "p_ay", "lateral acceleration (levelled), m/s^2"),
    "yaw_rate": ("gz", "p_gz", "yaw rate, rad/s"),
}
COLUMNS = ("sess_s", "t_s", "phase", "ax", "ay", "az", "gx", "gy", "gz", "p_ax", "p_ay", "p_gz", "p_speed")
IMU_COLUMNS = ("t_s", "ax", "ay", "az", "gx", "gy", "gz")  # what ``measured`` needs, in its order
LEVEL_GAIN_PER_S = 1.0  # the attitude filter's gain, as the live predictor's (AttitudeFilter())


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


def gyro_bias_xy(imu: FloatArray) -> tuple[float, float]:
    """The roll and pitch gyros' biases (rad/s) as a recording's raw IMU rows (``IMU_COLUMNS``)
    show them: their mean rates over the finite rows. A hull that neither capsizes nor
    somersaults turns by a bounded roll and pitch, so their true rates average to zero (0.01 rad
    over a minute is 0.0002 rad/s, against the biases of a few mrad/s of a MEMS gyro); what is
    left is the bias the attitude filter integrates into a tilt (``model.calibrate.Recording``).
    (0, 0) with fewer than 100 rows."""
    ok = np.all(np.isfinite(imu[:, 4:6]), axis=1) if len(imu) else np.zeros(0, dtype=bool)
    if ok.sum() < 100:
        return (0.0, 0.0)
    gx, gy = np.mean(imu[ok, 4:6], axis=0)
    return (float(gx), float(gy))


def levelled(imu: FloatArray) -> dict[str, Any]:
    """What a ``model.calibrate.Recording`` needs of raw IMU rows (``IMU_COLUMNS``): the channels
    (:func:`measured`), the filter's gain and the gyro biases that levelled them."""
    return {"meas": measured(imu), "level_gain_per_s": LEVEL_GAIN_PER_S, "level_gyro_bias_rad_s": gyro_bias_xy(imu)}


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
        "peak_ratio": float(p.max() / m.max()) if m.max() > 0 else None,  # predicted / measured
        "trough_ratio": float(p.min() / m.min()) if m.min() < 0 else None,
        "measured_peak": float(m.max()),
        "predicted_peak": float(p.max()),
        "measured_trough": float(m.min()),
        "predicted_trough": float(p.min()),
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
        if e["kind"] == "session" and e.get("gait"):  # the gait running at the start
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
        out["model"] = {
            "variant": info["model"].get("variant"),
            "flags": info["model"].get("flags"),
            "profile": info["model"].get("profile"),
            "what_if": False,
        }
    else:
        out["model"] = {"variant": params.variant_name, "flags": params.options.flags(), "what_if": True}
    if len(a) == 0:
        empty = metrics(np.zeros(0), np.zeros(0))
        return {
            **out,
            "overall": empty,
            "segments": [],
            "folding": None,
            "tracks": [],
            "channels": {k: {"what": w, "overall": empty, "segments": []} for k, (_, _, w) in CHANNELS.items()},
            "prediction": np.zeros(0),
        }
    sess, phase = a[:, 0], a[:, 2]
    if params is None:
        pred = {k: a[:, col[p]] for k, (_, p, _) in CHANNELS.items()}
        speed = a[:, col["p_speed"]]
    else:
        pred, speed = rerun(a, events, params)
    shown = pred["accel_x"]  # the prediction itself, for the what-if's chart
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
    out["folding"] = (
        None
        if longest is None
        else {**longest["folding"], "start_s": longest["start_s"], "end_s": longest["end_s"], "gait": longest["gait"]}
    )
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
    return {
        "id": track["id"],
        "name": track["name"],
        "what": "speed, m/s (video against predicted)",
        "speed": metrics(v, pred_speed[inside]),
        "video_mean_speed_m_s": None if not inside.any() else float(np.mean(v)),
        "predicted_mean_speed_m_s": None
        if not np.isfinite(pred_speed[inside]).any()
        else float(np.nanmean(pred_speed[inside])),
    }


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
    return {
        "t_s": clean_floats((b[:, 0] + b[:, 1]) / 2),
        "pred_ax": {"min": clean_floats(b[:, 2]), "max": clean_floats(b[:, 3])},
    }


# --- runs side by side -----------------------------------------------------------------------------
# Several sessions (or a session and a what-if of it) overlaid on one time axis: aligned by
# session time (each from its own start), by the robot's clock, or by an event of each run (a
# gait change, an annotation, any timeline mark), plus a manual offset per run; each run's
# phase-folded cycle (mean and spread per phase bin); statistics over a range of that axis.
RUN_CHANNELS = {
    "ax": "forward acceleration (IMU), m/s^2",
    "ay": "lateral acceleration (IMU), m/s^2",
    "az": "vertical acceleration (IMU), m/s^2",
    "gx": "roll rate (IMU), rad/s",
    "gy": "pitch rate (IMU), rad/s",
    "gz": "yaw rate (IMU), rad/s",
    "p_ax": "forward acceleration (model), m/s^2",
    "p_ay": "lateral acceleration (model), m/s^2",
    "p_gz": "yaw rate (model), rad/s",
    "p_thrust": "thrust (model), N",
    "p_speed": "speed (model), m/s",
    "p_x": "x (model), m",
    "p_y": "y (model), m",
    "p_heading": "heading (model), rad",
    "phase": "gait phase (robot), cycles",
}
RERUN_OF = {"p_ax": "accel_x", "p_ay": "accel_y", "p_gz": "yaw_rate"}  # what a what-if replaces (and p_speed)
MAX_RUNS = 6


class RunError(ValueError):
    """A run that cannot be aligned or read as asked: ``loc`` names the field at fault."""

    def __init__(self, loc: list[str | int], msg: str) -> None:
        super().__init__(msg)
        self.loc = loc


def event_time(info: dict[str, Any], event: str) -> tuple[float, str]:
    """The session time of a run's event ``gait:N`` (its N-th gait change, from 0), ``annotation:ID``
    or ``mark:N`` (its N-th timeline mark of any kind), and the mark's label."""
    kind, _, arg = event.partition(":")
    n = int(arg)
    marks = info["marks"]
    if kind == "annotation":
        found = [a for a in info["annotations"] if a["id"] == n]
        if not found:
            raise RunError(["event"], f"session {info['id']} has no annotation {n}")
        return found[0]["sess_s"], f"{found[0]['author']}: {found[0]['text']}"
    pool = [m for m in marks if m["kind"] == "gait"] if kind == "gait" else marks
    if n >= len(pool):
        raise RunError(
            ["event"],
            f"session {info['id']} has {len(pool)} {'gait change' if kind == 'gait' else 'mark'}"
            f"{'' if len(pool) == 1 else 's'}: {event} is not one of them",
        )
    return pool[n]["sess_s"], pool[n]["label"]


def _bucket_means(x: np.ndarray, v: np.ndarray, max_points: int) -> tuple[np.ndarray, np.ndarray]:
    """Means per time bucket (at most ``max_points``), a gap kept as a NaN."""
    if len(x) <= max_points:
        return x, v
    edges = np.linspace(x[0], x[-1], max_points + 1)
    idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, max_points - 1)
    counts = np.bincount(idx, minlength=max_points).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        xs = np.bincount(idx, weights=x, minlength=max_points) / counts
        out = np.column_stack(
            [
                np.bincount(idx, weights=np.nan_to_num(v[:, k]), minlength=max_points)
                / np.bincount(idx, weights=np.isfinite(v[:, k]).astype(float), minlength=max_points)
                for k in range(v.shape[1])
            ]
        )
    keep = counts > 0
    return xs[keep], out[keep]


def range_stats(v: np.ndarray) -> dict[str, float | int | None]:
    """Mean, RMS, peak (largest magnitude), min and max of the finite values."""
    f = v[np.isfinite(v)]
    if len(f) == 0:
        return {"n": 0, "mean": None, "rms": None, "peak": None, "min": None, "max": None}
    return {
        "n": int(len(f)),
        "mean": float(f.mean()),
        "rms": float(np.sqrt(np.mean(f * f))),
        "peak": float(f[np.argmax(np.abs(f))]),
        "min": float(f.min()),
        "max": float(f.max()),
    }


def run_series(
    store: Store,
    run: dict[str, Any],
    align: str,
    channels: list[str],
    t0: float | None,
    t1: float | None,
    max_points: int,
    params: FishParams | None = None,
    label: str | None = None,
) -> dict[str, Any]:
    """One run on the shared axis: its decimated channels, folded cycle and statistics over
    [t0, t1] (the shared axis' seconds; the whole run without them)."""
    sid = run["session_id"]
    info = store.get(sid)
    cols = ("sess_s", "t_s", "phase", *[c for c in channels if c != "phase"])
    a = store.array(sid, tuple(dict.fromkeys(cols)))
    names = list(dict.fromkeys(cols))
    if len(a) == 0:
        raise RunError(["session_id"], f"session {sid} has no samples")
    sess, robot, phase = a[:, 0], a[:, 1], a[:, 2]
    values = {c: a[:, names.index(c)] for c in channels}
    if params is not None:
        rerun_pred, speed = rerun(store.array(sid, COLUMNS), store.events(sid), params)
        for c in channels:
            if c in RERUN_OF:
                values[c] = rerun_pred[RERUN_OF[c]]
            elif c == "p_speed":
                values[c] = speed
    offset = float(run.get("offset_s") or 0.0)
    event = None
    if align == "robot":
        zero = 0.0
        x = robot + offset
        shift = robot[0] - sess[0]  # robot time = session time + shift (until a reboot)
    elif align == "event":
        zero, what = event_time(info, run.get("event") or "gait:0")
        event = {"name": run.get("event") or "gait:0", "sess_s": zero, "label": what}
        x = sess - zero + offset
        shift = -zero
    else:
        zero = sess[0]
        x = sess - zero + offset
        shift = -zero
    marks = [
        {"x": round(m["sess_s"] + shift + offset, 6), "kind": m["kind"], "label": m["label"]} for m in info["marks"]
    ]
    lo = -math.inf if t0 is None else t0
    hi = math.inf if t1 is None else t1
    inside = (x >= lo) & (x <= hi)
    v = np.column_stack([values[c] for c in channels])
    xs, vs = _bucket_means(x, v, max_points)
    folded = fold(phase[inside], *[values[c][inside] for c in channels])
    return {
        "session_id": sid,
        "name": info["name"],
        "label": label or f"#{sid} {info['name']}",
        "model": (
            {"variant": params.variant_name, "what_if": True}
            if params is not None
            else {"variant": info["model"].get("variant"), "what_if": False}
        ),
        "offset_s": offset,
        "event": event,
        "marks": marks,
        "range": {
            "from": None if not inside.any() else round(float(x[inside][0]), 6),
            "to": None if not inside.any() else round(float(x[inside][-1]), 6),
        },
        "series": {"x": clean_floats(xs), "channels": {c: clean_floats(vs[:, k]) for k, c in enumerate(channels)}},
        "fold": {
            "phase": folded["phase"],
            "count": folded["count"],
            "channels": {c: {"mean": folded[f"mean_{k}"], "std": folded[f"std_{k}"]} for k, c in enumerate(channels)},
        },
        "stats": {c: range_stats(values[c][inside]) for c in channels},
    }


def runs_csv(result: dict[str, Any]) -> bytes:
    """The statistics of every run and channel over the range, as CSV."""
    buf = io.StringIO()
    buf.write(
        "run,session_id,name,model,what_if,aligned_by,offset_s,channel,what,from_s,to_s,n,mean,rms,peak,min,max\n"
    )
    for i, r in enumerate(result["runs"]):
        for c, s in r["stats"].items():
            vals = [
                i,
                r["session_id"],
                r["label"],
                r["model"]["variant"],
                int(r["model"]["what_if"]),
                result["align"] if r["event"] is None else f"event {r['event']['name']}",
                r["offset_s"],
                c,
                RUN_CHANNELS[c],
                r["range"]["from"],
                r["range"]["to"],
                s["n"],
                s["mean"],
                s["rms"],
                s["peak"],
                s["min"],
                s["max"],
            ]
            buf.write(",".join(_cell(v) for v in vals) + "\n")
    return buf.getvalue().encode()


def _cell(v: Any) -> str:
    if v is None:
        return "NaN"
    if isinstance(v, float):
        return f"{v:.9g}"
    text = str(v)
    if any(ch in text for ch in ',"\n') or text[:1] in ("=", "+", "-", "@"):
        if text[:1] in ("=", "+", "-", "@") and not _number(text):
            text = "'" + text
        return '"' + text.replace('"', '""') + '"'
    return text


def _number(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False
