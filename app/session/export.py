"""Exports of a session: CSV (one file a MATLAB user can ``readtable``, units in the header)
and MCAP (the ``mcap`` package, JSON schemas, one channel per kind; it opens in Foxglove)."""

from __future__ import annotations

import io
import json
from collections.abc import Iterator
from typing import Any

import numpy as np

from app import stream
from app.session import replay
from app.session.store import Store

# CSV column -> the session's sample column it holds (by name: a new channel cannot shift another)
SAMPLE_CSV = {"t_s": "t_s", "session_s": "sess_s", "phase": "phase",
              "meas_ax_m_s2": "ax", "meas_ay_m_s2": "ay", "meas_az_m_s2": "az",
              "meas_gx_rad_s": "gx", "meas_gy_rad_s": "gy", "meas_gz_rad_s": "gz",
              "pred_ax_m_s2": "p_ax", "pred_ay_m_s2": "p_ay", "pred_az_m_s2": "p_az",
              "pred_gx_rad_s": "p_gx", "pred_gy_rad_s": "p_gy", "pred_gz_rad_s": "p_gz",
              "pred_thrust_N": "p_thrust", "pred_speed_m_s": "p_speed", "pred_x_m": "p_x", "pred_y_m": "p_y",
              "pred_heading_rad": "p_heading", "pred_quasi_static_accel_m_s2": "p_qs_accel"}
SAMPLE_COLS = tuple(SAMPLE_CSV.values())
FIN_CSV = ("fin_l1_deg", "fin_l2_deg", "fin_l3_deg", "fin_r1_deg", "fin_r2_deg", "fin_r3_deg")
CSV_HEADER = (*SAMPLE_CSV, *FIN_CSV)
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
            k = np.searchsorted(fins[:, 0], a[:, SAMPLE_COLS.index("sess_s")], side="right") - 1
            have = k >= 0
            out[:, len(SAMPLE_COLS):len(SAMPLE_COLS) + 6] = np.where(have[:, None], fins[np.maximum(k, 0), 3:9], np.nan)
        else:
            out[:, len(SAMPLE_COLS):len(SAMPLE_COLS) + 6] = np.nan
        for j, t in enumerate(tracks):
            p = t["points"]
            ts = p[:, 0] + t["offset_s"]
            col = np.interp(a[:, SAMPLE_COLS.index("sess_s")], ts, p[:, 7], left=np.nan, right=np.nan)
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
            cells = ("NaN" if v is None else (f"{v:.9g}" if isinstance(v, float) else str(v)) for v in vals)
            buf.write(",".join(cells) + "\n")
    return buf.getvalue().encode()


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name.lower()).strip("_") or "track"


# --- MCAP ------------------------------------------------------------------------------------------
# One channel per stream message type, each message exactly as the live stream (and a replay)
# carries it, with its JSON Schema from app.stream: log once, many sinks.
CHANNELS = {"/sample": stream.Sample, "/fins": stream.Fins}
COMPARISON_SCHEMA = {"title": "Comparison", "type": "object",
                     "description": "GET /api/sessions/{id}/compare: model against measurement, per channel and "
                                    "gait segment", "properties": {"channels": {"type": "object"},
                                                                   "segments": {"type": "array"}}}


def mcap_bytes(store: Store, session_id: int, comparison: dict[str, Any] | None = None) -> bytes:
    from mcap.writer import CompressionType, Writer

    info = store.get(session_id)
    t0_ns = int(info["started_wall"] * 1e9)
    first = info["first_s"] or 0.0
    out = io.BytesIO()
    w = Writer(out, compression=CompressionType.ZSTD)
    w.start(profile="", library="fintwin")
    schemas = {topic: (cls.__name__, stream.message_schema(cls)) for topic, cls in CHANNELS.items()}
    schemas["/event"] = ("Event", stream.events_schema())
    schemas["/comparison"] = ("Comparison", COMPARISON_SCHEMA)
    ch = {}
    for topic, (title, schema) in schemas.items():
        sid = w.register_schema(name=f"fintwin.{title}", encoding="jsonschema", data=json.dumps(schema).encode())
        ch[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)

    def put(topic: str, sess_s: float, text: str) -> None:
        ns = t0_ns + int(max(0.0, sess_s - first) * 1e9)
        w.add_message(channel_id=ch[topic], log_time=ns, publish_time=ns, data=text.encode())

    for rows in store.samples(session_id, replay.COLUMNS):
        for r in rows:
            put("/sample", r[0], replay.sample_message(r).to_json())
    for f in store.fins(session_id):
        put("/fins", f[0], replay.fins_message(f).to_json())
    for e in store.events(session_id):
        fields = {k: v for k, v in e.items() if k not in ("wall_s", "sess_s", "kind")}
        ev = stream.event_from_record(e["kind"], e["wall_s"], e["sess_s"], fields)
        if ev is not None:
            put("/event", e["sess_s"] or first, ev.to_json())
    if comparison is not None:
        put("/comparison", first, json.dumps(comparison, allow_nan=False))
    w.add_metadata("session", {k: json.dumps(v) if not isinstance(v, str) else v
                               for k, v in info.items() if k not in ("marks",)})
    w.add_metadata("fintwin", {"stream_version": str(stream.STREAM_VERSION)})
    w.finish()
    return out.getvalue()
