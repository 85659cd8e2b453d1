"""Exports of a session: CSV (one file a MATLAB user can ``readtable``, units in the header)
and MCAP (the ``mcap`` package, JSON schemas, one channel per kind; it opens in Foxglove)."""

from __future__ import annotations

import io
import json
from collections.abc import Iterator
from typing import Any

import numpy as np

from app.session.schema import SUMMARY_CHANNELS
from app.session.store import Store, unpack_extra

SAMPLE_COLS = ("t_s", "sess_s", *SUMMARY_CHANNELS)     # the chart channels: phase, IMU, prediction
CSV_HEADER = ("t_s", "session_s", "phase",
              "meas_ax_m_s2", "meas_ay_m_s2", "meas_az_m_s2", "meas_gx_rad_s", "meas_gy_rad_s", "meas_gz_rad_s",
              "pred_ax_m_s2", "pred_ay_m_s2", "pred_az_m_s2", "pred_gx_rad_s", "pred_gy_rad_s", "pred_gz_rad_s",
              "pred_thrust_N", "pred_speed_m_s", "pred_x_m", "pred_y_m", "pred_heading_rad",
              "pred_quasi_static_accel_m_s2",
              "fin_l1_deg", "fin_l2_deg", "fin_l3_deg", "fin_r1_deg", "fin_r2_deg", "fin_r3_deg")
assert len(CSV_HEADER) == len(SAMPLE_COLS) + 6, "CSV_HEADER names every exported column"
CHUNK = 20_000


def csv_chunks(store: Store, session_id: int) -> Iterator[bytes]:
    """The samples as CSV, a chunk at a time (streamed: memory stays flat for long sessions)."""
    store.get(session_id)                      # NotFound for an unknown session, before any byte
    fins = np.array(store.fins(session_id), dtype=np.float64).reshape(-1, 9)
    tracks = store.tracks(session_id)
    header = list(CSV_HEADER) + [f"video_{_slug(t['name'])}_a_forward_m_s2" for t in tracks]
    yield (",".join(header) + "\n").encode()
    ncol = len(header)
    fmt = ",".join(["%.9g"] * ncol) + "\n"
    for rows in store.samples(session_id, SAMPLE_COLS, chunk=CHUNK):
        a = np.array(rows, dtype=np.float64)
        out = np.empty((len(a), ncol))
        out[:, :len(SAMPLE_COLS)] = a
        if len(fins):
            k = np.searchsorted(fins[:, 0], a[:, 1], side="right") - 1
            have = k >= 0
            out[:, len(SAMPLE_COLS):len(SAMPLE_COLS) + 6] = np.where(have[:, None], fins[np.maximum(k, 0), 3:9], np.nan)
        else:
            out[:, len(SAMPLE_COLS):len(SAMPLE_COLS) + 6] = np.nan
        for j, t in enumerate(tracks):
            p = t["points"]
            ts = p[:, 0] + t["offset_s"]
            col = np.interp(a[:, 1], ts, p[:, 7], left=np.nan, right=np.nan)
            out[:, len(CSV_HEADER) + j] = col
        text = "".join(fmt % tuple(r) for r in out.tolist())
        yield text.replace("nan", "NaN").encode()


def comparison_csv(result: dict[str, Any]) -> bytes:
    """The phase folding and the metrics, per gait segment, as CSV."""
    buf = io.StringIO()
    buf.write("segment,start_s,end_s,gait,n,rmse_m_s2,correlation,peak_ratio,trough_ratio,"
              "phase,count,meas_mean_m_s2,meas_std_m_s2,pred_mean_m_s2,pred_std_m_s2\n")
    for i, seg in enumerate(result["segments"]):
        g = seg.get("gait") or {}
        gait = f"{g.get('freq_hz', '')} Hz {g.get('gamma0_deg', '')}-{g.get('gamma1_deg', '')} deg"
        f = seg["folding"]
        for b in range(len(f["phase"])):
            vals = [i, seg["start_s"], seg["end_s"], gait, seg["n"], seg["rmse"], seg["correlation"],
                    seg["peak_ratio"], seg["trough_ratio"], f["phase"][b], f["count"][b],
                    f["mean_0"][b], f["std_0"][b], f["mean_1"][b], f["std_1"][b]]
            buf.write(",".join("NaN" if v is None else (f"{v:.9g}" if isinstance(v, float) else str(v)) for v in vals) + "\n")
    return buf.getvalue().encode()


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name.lower()).strip("_") or "track"


# --- MCAP ------------------------------------------------------------------------------------------
def _schema(title: str, props: dict[str, Any]) -> bytes:
    return json.dumps({"title": title, "type": "object", "properties": props}).encode()


NUM = {"type": "number"}
VEC3 = {"type": "array", "items": NUM, "minItems": 3, "maxItems": 3}
SCHEMAS = {
    "/imu/measured": ("fintwin.ImuMeasured", {"t_s": NUM, "robot_t_s": NUM, "phase": NUM, "accel_m_s2": VEC3,
                                              "gyro_rad_s": VEC3}),
    "/imu/predicted": ("fintwin.Prediction", {"t_s": NUM, "accel_m_s2": VEC3, "gyro_rad_s": VEC3, "thrust_N": NUM,
                                              "speed_m_s": NUM, "x_m": NUM, "y_m": NUM, "heading_rad": NUM,
                                              "quasi_static_accel_m_s2": NUM, "fins_deg": {"type": "array"}}),
    "/fins": ("fintwin.Fins", {"t_s": NUM, "cycle": {"type": "integer"}, "left_deg": VEC3, "right_deg": VEC3}),
    "/events": ("fintwin.Event", {"kind": {"type": "string"}, "sess_s": NUM}),
    "/comparison": ("fintwin.Comparison", {"overall": {"type": "object"}, "segments": {"type": "array"}}),
}


def mcap_bytes(store: Store, session_id: int, comparison: dict[str, Any] | None = None) -> bytes:
    from mcap.writer import CompressionType, Writer

    info = store.get(session_id)
    t0_ns = int(info["started_wall"] * 1e9)
    first = info["first_s"] or 0.0
    out = io.BytesIO()
    w = Writer(out, compression=CompressionType.ZSTD)
    w.start(profile="", library="fintwin")
    ch = {}
    for topic, (title, props) in SCHEMAS.items():
        sid = w.register_schema(name=title, encoding="jsonschema", data=_schema(title, props))
        ch[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)

    def put(topic: str, sess_s: float, msg: dict[str, Any]) -> None:
        ns = t0_ns + int(max(0.0, sess_s - first) * 1e9)
        w.add_message(channel_id=ch[topic], log_time=ns, publish_time=ns, data=json.dumps(msg).encode())

    cols = ("sess_s", "t_s", *SUMMARY_CHANNELS, "p_extra")
    for rows in store.samples(session_id, cols):
        for r in rows:
            put("/imu/measured", r[0], {"t_s": r[0], "robot_t_s": r[1], "phase": r[2], "accel_m_s2": list(r[3:6]),
                                        "gyro_rad_s": list(r[6:9])})
            if r[9] is not None:
                extra = unpack_extra(r[-1])
                put("/imu/predicted", r[0], {"t_s": r[0], "accel_m_s2": list(r[9:12]), "gyro_rad_s": list(r[12:15]),
                                             "thrust_N": r[15], "speed_m_s": r[16], "x_m": r[17], "y_m": r[18],
                                             "heading_rad": r[19], "quasi_static_accel_m_s2": r[20],
                                             "fins_deg": extra[0] if extra else None})
    for f in store.fins(session_id):
        put("/fins", f[0], {"t_s": f[0], "cycle": int(f[2]), "left_deg": list(f[3:6]), "right_deg": list(f[6:9])})
    for e in store.events(session_id):
        put("/events", e["sess_s"] or first, e)
    if comparison is not None:
        put("/comparison", first, {k: v for k, v in comparison.items() if k != "prediction"})
    w.add_metadata("session", {k: json.dumps(v) if not isinstance(v, str) else v
                               for k, v in info.items() if k not in ("marks",)})
    w.finish()
    return out.getvalue()
