"""Exports of a session: CSV (one file a MATLAB user can ``readtable``, units in the header)
and MCAP (the ``mcap`` package; it opens in Foxglove with the fish moving in its 3D panel).

The CSV has one row per IMU sample: measured and predicted channels, the commanded fin angles
(the last ``$FIN`` line), the gait in effect (``gait_*``: the acked gait from the cycle it took
effect at; empty while a STOP or a pose holds), each video track's forward acceleration, and
the session's annotations (``annotation``: "author: text" on the first row at or after the
note's time; text cells are quoted, and a cell that a spreadsheet would run as a formula is
prefixed with ``'``).

The MCAP carries the stream's own messages as JSON with their JSON Schemas (``/sample`` with
the IMU and the prediction, ``/fins``, ``/event``, ``/comparison``) and, in Foxglove's
well-known protobuf schemas (``foxglove-schemas-protobuf``): ``/tf`` (foxglove.FrameTransform,
world -> fish, the predicted planar pose), ``/pose`` (foxglove.PoseInFrame, the same in world),
``/scene`` (foxglove.SceneUpdate: the body and the two fins as the prediction poses them, in
the fish's frame) and ``/annotations`` (foxglove.Log, one per note, ``name`` its author).
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Iterator
from typing import Any

import numpy as np

from app import stream, stream_schema
from app.session import replay
from app.session.compare import segments
from app.session.store import Store, unpack_extra
from model.params import GAIT_FIELDS, FishParams

# CSV column -> the session's sample column it holds (by name: a new channel cannot shift another)
SAMPLE_CSV = {
    "t_s": "t_s",
    "session_s": "sess_s",
    "phase": "phase",
    "meas_ax_m_s2": "ax",
    "meas_ay_m_s2": "ay",
    "meas_az_m_s2": "az",
    "meas_gx_rad_s": "gx",
    "meas_gy_rad_s": "gy",
    "meas_gz_rad_s": "gz",
    "pred_ax_m_s2": "p_ax",
    "pred_ay_m_s2": "p_ay",
    "pred_az_m_s2": "p_az",
    "pred_gx_rad_s": "p_gx",
    "pred_gy_rad_s": "p_gy",
    "pred_gz_rad_s": "p_gz",
    "pred_thrust_N": "p_thrust",
    "pred_speed_m_s": "p_speed",
    "pred_x_m": "p_x",
    "pred_y_m": "p_y",
    "pred_heading_rad": "p_heading",
    "pred_quasi_static_accel_m_s2": "p_qs_accel",
}
SAMPLE_COLS = tuple(SAMPLE_CSV.values())
FIN_CSV = ("fin_l1_deg", "fin_l2_deg", "fin_l3_deg", "fin_r1_deg", "fin_r2_deg", "fin_r3_deg")
GAIT_CSV = tuple(f"gait_{f.user_name}" for f in GAIT_FIELDS)  # the gait in effect (its API names, units)
CSV_HEADER = (*SAMPLE_CSV, *FIN_CSV, *GAIT_CSV)
CHUNK = 20_000


def gait_table(events: list[dict[str, Any]], end_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The gait in effect over the session: segment starts and ends (session time) and, per
    segment, the gait's fields in ``GAIT_CSV`` order (NaN for a field an older recording lacks)."""
    segs = segments(events, end_s)
    bounds = np.array([[s["start_s"], s["end_s"]] for s in segs], dtype=np.float64).reshape(-1, 2)
    values = np.array(
        [[float(s["gait"].get(f.user_name, np.nan)) for f in GAIT_FIELDS] for s in segs], dtype=np.float64
    ).reshape(-1, len(GAIT_FIELDS))
    return bounds, values


def csv_cell(text: str) -> str:
    """A text cell: quoted, quotes doubled; one a spreadsheet would run as a formula defused."""
    if text[:1] in ("=", "+", "-", "@", "\t", "\r"):
        text = "'" + text
    return '"' + text.replace('"', '""') + '"'


def csv_chunks(store: Store, session_id: int) -> Iterator[bytes]:
    """The samples as CSV, a chunk at a time (streamed: memory stays flat for long sessions)."""
    info = store.get(session_id)  # NotFound for an unknown session, before any byte
    fins = np.array(store.fins(session_id), dtype=np.float64).reshape(-1, 9)
    tracks = store.tracks(session_id)
    gait_at, gait_val = gait_table(store.events(session_id), (info["last_s"] or 0.0) + 1e-9)
    notes = [(a["sess_s"], f"{a['author']}: {a['text']}") for a in info["annotations"]]
    header = list(CSV_HEADER) + [f"video_{_slug(t['name'])}_a_forward_m_s2" for t in tracks] + ["annotation"]
    yield (",".join(header) + "\n").encode()
    ncol = len(header) - 1
    fmt = ",".join(["%.9g"] * ncol)
    sess_col = SAMPLE_COLS.index("sess_s")
    g0 = len(SAMPLE_COLS) + len(FIN_CSV)
    chunks = store.samples(session_id, SAMPLE_COLS, chunk=CHUNK)
    rows = next(chunks, None)
    while rows is not None:
        following = next(chunks, None)
        a = np.array(rows, dtype=np.float64)
        sess = a[:, sess_col]
        out = np.empty((len(a), ncol))
        out[:, : len(SAMPLE_COLS)] = a
        out[:, g0 : g0 + len(GAIT_CSV)] = np.nan
        if len(gait_at):
            k = np.searchsorted(gait_at[:, 0], sess, side="right") - 1
            inside = (k >= 0) & (sess < gait_at[np.maximum(k, 0), 1])
            out[inside, g0 : g0 + len(GAIT_CSV)] = gait_val[k[inside]]
        if len(fins):
            k = np.searchsorted(fins[:, 0], a[:, SAMPLE_COLS.index("sess_s")], side="right") - 1
            have = k >= 0
            out[:, len(SAMPLE_COLS) : len(SAMPLE_COLS) + 6] = np.where(
                have[:, None], fins[np.maximum(k, 0), 3:9], np.nan
            )
        else:
            out[:, len(SAMPLE_COLS) : len(SAMPLE_COLS) + 6] = np.nan
        for j, t in enumerate(tracks):
            p = t["points"]
            ts = p[:, 0] + t["offset_s"]
            col = np.interp(sess, ts, p[:, 7], left=np.nan, right=np.nan)
            out[:, len(CSV_HEADER) + j] = col
        cells = [""] * len(a)  # this chunk's notes: each on the first row at or after it
        while notes and (following is None or notes[0][0] <= sess[-1]):
            at, text = notes.pop(0)
            i = min(int(np.searchsorted(sess, at - 1e-9, side="left")), len(a) - 1)
            cells[i] = f"{cells[i]} | {text}" if cells[i] else text
        lines = [
            (fmt % tuple(r)).replace("nan", "NaN") + "," + (csv_cell(c) if c else "") + "\n"
            for r, c in zip(out.tolist(), cells, strict=True)
        ]
        yield "".join(lines).encode()
        rows = following


def comparison_csv(result: dict[str, Any]) -> bytes:
    """The phase folding and the metrics, per gait segment, as CSV."""
    buf = io.StringIO()
    buf.write(
        "segment,start_s,end_s,gait,n,rmse_m_s2,correlation,peak_ratio,trough_ratio,"
        "phase,count,meas_mean_m_s2,meas_std_m_s2,pred_mean_m_s2,pred_std_m_s2\n"
    )
    for i, seg in enumerate(result["segments"]):
        g = seg.get("gait") or {}
        gait = f"{g.get('freq_hz', '')} Hz {g.get('gamma0_deg', '')}-{g.get('gamma1_deg', '')} deg"
        f = seg["folding"]
        for b in range(len(f["phase"])):
            vals = [
                i,
                seg["start_s"],
                seg["end_s"],
                gait,
                seg["n"],
                seg["rmse"],
                seg["correlation"],
                seg["peak_ratio"],
                seg["trough_ratio"],
                f["phase"][b],
                f["count"][b],
                f["mean_0"][b],
                f["std_0"][b],
                f["mean_1"][b],
                f["std_1"][b],
            ]
            cells = ("NaN" if v is None else (f"{v:.9g}" if isinstance(v, float) else str(v)) for v in vals)
            buf.write(",".join(cells) + "\n")
    return buf.getvalue().encode()


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name.lower()).strip("_") or "track"


# --- MCAP ------------------------------------------------------------------------------------------
# One channel per stream message type, each message exactly as the live stream (and a replay)
# carries it, with its JSON Schema from app.stream: log once, many sinks.
CHANNELS = {"/sample": stream.Sample, "/fins": stream.Fins}
COMPARISON_SCHEMA = {
    "title": "Comparison",
    "type": "object",
    "description": "GET /api/sessions/{id}/compare: model against measurement, per channel and gait segment",
    "properties": {"channels": {"type": "object"}, "segments": {"type": "array"}},
}


TF_PERIOD_S = 0.04  # /tf, /pose and /scene at most 25 Hz of session time (the samples come at 100)
BODY_RGBA = (0.27, 0.55, 0.86, 0.85)
FIN_RGBA = {"left": (0.9, 0.75, 0.24, 1.0), "right": (0.9, 0.47, 0.24, 1.0)}


def _params(info: dict[str, Any]) -> FishParams:
    """The session's model parameters (its body and fins' sizes), or the default ones."""
    from model import FishParams
    from model.errors import ParameterError

    try:
        return FishParams.from_dict(info["model"]["params"])
    except (KeyError, TypeError, ValueError, ParameterError):
        return FishParams()


class Foxglove:
    """The fish in Foxglove's well-known schemas (protobuf): its pose and its scene."""

    def __init__(self, params: FishParams) -> None:
        from foxglove_schemas_protobuf import (
            Color_pb2,
            CubePrimitive_pb2,
            FrameTransform_pb2,
            Log_pb2,
            Pose_pb2,
            PoseInFrame_pb2,
            SceneEntity_pb2,
            SceneUpdate_pb2,
            SpherePrimitive_pb2,
        )

        self.pb = {
            "Color": Color_pb2.Color,
            "Cube": CubePrimitive_pb2.CubePrimitive,
            "Pose": Pose_pb2.Pose,
            "FrameTransform": FrameTransform_pb2.FrameTransform,
            "Log": Log_pb2.Log,
            "PoseInFrame": PoseInFrame_pb2.PoseInFrame,
            "SceneEntity": SceneEntity_pb2.SceneEntity,
            "SceneUpdate": SceneUpdate_pb2.SceneUpdate,
            "Sphere": SpherePrimitive_pb2.SpherePrimitive,
        }
        self.p = params

    @staticmethod
    def _stamp(msg: Any, ns: int) -> None:
        msg.timestamp.seconds, msg.timestamp.nanos = divmod(ns, 1_000_000_000)

    def transform(self, ns: int, x: float, y: float, heading: float) -> Any:
        m = self.pb["FrameTransform"](parent_frame_id="world", child_frame_id="fish")
        self._stamp(m, ns)
        m.translation.x, m.translation.y = x, y
        m.rotation.z, m.rotation.w = math.sin(heading / 2), math.cos(heading / 2)
        return m

    def pose(self, ns: int, x: float, y: float, heading: float) -> Any:
        m = self.pb["PoseInFrame"](frame_id="world")
        self._stamp(m, ns)
        m.pose.position.x, m.pose.position.y = x, y
        m.pose.orientation.z, m.pose.orientation.w = math.sin(heading / 2), math.cos(heading / 2)
        return m

    def fin_poses(self, fins_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each fin plate's centre (n, 2, 3) and orientation (n, 2, 4: x y z w) in the fish's
        frame for rows of the six joint angles (deg, L1 L2 L3 R1 R2 R3): the plate turns about
        the fin's pivot by R = Ry Rz Ry (``model.servos.orientation``), all rows at once."""
        from scipy.spatial.transform import Rotation

        from model.params import DEG

        fin = self.p.fin
        n = len(fins_deg)
        centres, quats = np.empty((n, 2, 3)), np.empty((n, 2, 4))
        for j, (sigma, k) in enumerate(((1.0, 0), (-1.0, 3))):
            R = Rotation.from_euler("YZY", fins_deg[:, k : k + 3] * DEG)
            centres[:, j] = np.array([fin.pivot_x_m, sigma * fin.pivot_lateral_m, 0.0]) + R.apply(
                [0.0, sigma * (fin.pivot_to_tip_m - fin.span_m / 2), 0.0]
            )
            quats[:, j] = R.as_quat()
        return centres, quats

    def scene(self, ns: int, centres: np.ndarray, quats: np.ndarray) -> Any:
        """The body (an ellipsoid), its nose, and each fin's plate (``fin_poses``' one row)."""
        body, fin = self.p.body, self.p.fin
        e = self.pb["SceneEntity"](frame_id="fish", id="fish", frame_locked=True)
        self._stamp(e, ns)
        s = e.spheres.add()
        s.size.x, s.size.y, s.size.z = body.length_m, body.diameter_m, body.diameter_m
        s.pose.orientation.w = 1.0
        s.color.r, s.color.g, s.color.b, s.color.a = BODY_RGBA
        nose = e.spheres.add()
        nose.pose.position.x, nose.pose.orientation.w = body.length_m / 2, 1.0
        nose.size.x = nose.size.y = nose.size.z = 0.016
        nose.color.r = nose.color.g = nose.color.b = nose.color.a = 1.0
        for j, side in enumerate(("left", "right")):
            c = e.cubes.add()
            c.pose.position.x, c.pose.position.y, c.pose.position.z = map(float, centres[j])
            c.pose.orientation.x, c.pose.orientation.y, c.pose.orientation.z, c.pose.orientation.w = map(
                float, quats[j]
            )
            c.size.x, c.size.y, c.size.z = fin.chord_m, fin.span_m, 0.003
            c.color.r, c.color.g, c.color.b, c.color.a = FIN_RGBA[side]
        return self.pb["SceneUpdate"](entities=[e])

    def log(self, ns: int, author: str, text: str) -> Any:
        log_cls: Any = self.pb["Log"]
        m = log_cls(level=log_cls.Level.INFO, message=text, name=author, file="annotation")
        self._stamp(m, ns)
        return m


def mcap_bytes(store: Store, session_id: int, comparison: dict[str, Any] | None = None) -> bytes:
    from mcap.writer import CompressionType, Writer
    from mcap_protobuf.schema import register_schema

    info = store.get(session_id)
    t0_ns = int(info["started_wall"] * 1e9)
    first = info["first_s"] or 0.0
    out = io.BytesIO()
    w = Writer(out, compression=CompressionType.ZSTD)
    w.start(profile="", library="fintwin")
    schemas = {topic: (cls.__name__, stream_schema.message_schema(cls)) for topic, cls in CHANNELS.items()}
    schemas["/event"] = ("Event", stream_schema.events_schema())
    schemas["/comparison"] = ("Comparison", COMPARISON_SCHEMA)
    ch = {}
    for topic, (title, schema) in schemas.items():
        sid = w.register_schema(name=f"fintwin.{title}", encoding="jsonschema", data=json.dumps(schema).encode())
        ch[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
    fox = Foxglove(_params(info))
    for topic, name in (
        ("/tf", "FrameTransform"),
        ("/pose", "PoseInFrame"),
        ("/scene", "SceneUpdate"),
        ("/annotations", "Log"),
    ):
        ch[topic] = w.register_channel(
            topic=topic, message_encoding="protobuf", schema_id=register_schema(w, fox.pb[name])
        )

    def at(sess_s: float) -> int:
        return t0_ns + int(max(0.0, sess_s - first) * 1e9)

    def put(topic: str, sess_s: float, text: str) -> None:
        ns = at(sess_s)
        w.add_message(channel_id=ch[topic], log_time=ns, publish_time=ns, data=text.encode())

    def put_pb(topic: str, ns: int, msg: Any) -> None:
        w.add_message(channel_id=ch[topic], log_time=ns, publish_time=ns, data=msg.SerializeToString())

    col = {c: i for i, c in enumerate(replay.COLUMNS)}
    next_tf = -math.inf
    for rows in store.samples(session_id, replay.COLUMNS):
        picked = []  # the rows of /tf, /pose and /scene: at most 25 Hz
        for r in rows:
            put("/sample", r[0], replay.sample_message(r).to_json())
            if (
                r[0] >= next_tf - 1e-6
                and r[col["p_x"]] is not None
                and r[col["p_y"]] is not None
                and r[col["p_heading"]] is not None
            ):
                next_tf = r[0] + TF_PERIOD_S
                picked.append(r)
        if not picked:
            continue
        angles = np.array(
            [(extra[0] if (extra := unpack_extra(r[col["p_extra"]])) else [0.0] * 6) for r in picked], dtype=np.float64
        )
        centres, quats = fox.fin_poses(angles)
        for i, r in enumerate(picked):
            ns = at(r[0])
            x, y, psi = r[col["p_x"]], r[col["p_y"]], r[col["p_heading"]]
            put_pb("/tf", ns, fox.transform(ns, x, y, psi))
            put_pb("/pose", ns, fox.pose(ns, x, y, psi))
            put_pb("/scene", ns, fox.scene(ns, centres[i], quats[i]))
    for f in store.fins(session_id):
        put("/fins", f[0], replay.fins_message(f).to_json())
    for e in store.events(session_id):
        fields = {k: v for k, v in e.items() if k not in ("wall_s", "sess_s", "kind")}
        ev = stream.event_from_record(e["kind"], e["wall_s"], e["sess_s"], fields)
        if ev is not None:
            put("/event", e["sess_s"] or first, ev.to_json())
    for a in info["annotations"]:
        ns = at(a["sess_s"])
        put_pb("/annotations", ns, fox.log(ns, a["author"], a["text"]))
    if comparison is not None:
        put("/comparison", first, json.dumps(comparison, allow_nan=False))
    w.add_metadata(
        "session",
        {
            k: json.dumps(v) if not isinstance(v, str) else v
            for k, v in info.items()
            if k not in ("marks", "annotations")
        },
    )
    w.add_metadata("fintwin", {"stream_version": str(stream.STREAM_VERSION)})
    w.finish()
    return out.getvalue()
