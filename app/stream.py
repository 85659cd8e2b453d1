"""Every message of the live stream (``/ws/live``), defined once: fields, units, builder.

Each message is a frozen dataclass; ``to_dict()`` (generated from the fields, so a new field
is one line here) builds its JSON object, and the hub encodes that once for every client.
The same classes are the channels of the MCAP export; ``app.stream_schema`` makes their JSON
Schemas (``docs/stream.schema.json``) and JSDoc typedefs for the dashboard
(``static/js/stream-types.js``) from them, and a test fails when those files are stale.

Times: ``t_s`` is always the robot's own clock (unwrapped); ``session_s`` is session time
(seconds from a recorded session's first sample) on replayed messages and ``null`` live.
Stream version 2 (this one): in version 1 a replayed ``t_s`` was session time and
``robot_t_s`` the robot's clock; ``status.replay`` is now the per-viewer ``replay`` message.
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from dataclasses import MISSING, dataclass, field
from typing import Any, ClassVar, Literal, TypeVar, dataclass_transform

from app.link.messages import LinkState, RobotState

STREAM_VERSION = 2
Source = Literal["live", "replay"]
Vec3 = tuple[float, float, float]


def doc(text: str, unit: str = "", *, default: Any = MISSING) -> Any:
    """A field with its meaning and unit (for the schema, the typedefs and docs/api.md)."""
    meta = {"doc": text, "unit": unit}
    if default is MISSING:
        return field(metadata=meta)
    if isinstance(default, list | dict):
        return field(default_factory=lambda: type(default)(default), metadata=meta)
    return field(default=default, metadata=meta)


class Wire:
    """Base of every message and part: ``to_dict`` is generated for each subclass."""

    TYPE: ClassVar[str | None] = None  # the ``type`` of a top-level message
    KIND: ClassVar[str] = "telemetry"  # how the hub queues it: telemetry, event or state
    EVENT_KIND: ClassVar[str | None] = None  # an event's ``kind``
    DOC: ClassVar[str] = ""  # the class's own docstring, on one line (``wire``)

    def to_dict(self) -> dict[str, Any]:  # replaced by _builder
        raise NotImplementedError

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), separators=(",", ":"), allow_nan=False)


def _builder(cls: type[Wire]) -> None:
    """Generate ``cls.to_dict``: a literal dict of the fields (parts built recursively)."""
    hints = typing.get_type_hints(cls)
    parts = []
    if cls.TYPE:
        parts.append(f"'type': {cls.TYPE!r}")
    if getattr(cls, "EVENT_KIND", None):
        parts.append(f"'kind': {cls.EVENT_KIND!r}")
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        expr = f"self.{f.name}"
        if _is_wire(hints[f.name]):
            expr = f"(None if self.{f.name} is None else self.{f.name}.to_dict())"
        parts.append(f"{f.name!r}: {expr}")
    src = "def to_dict(self):\n    return {" + ", ".join(parts) + "}\n"
    scope: dict[str, Any] = {}
    exec(src, scope)  # noqa: S102 - generated from this module's own field names
    cls.to_dict = scope["to_dict"]  # type: ignore[method-assign]


def _is_wire(hint: Any) -> bool:
    args = typing.get_args(hint) if typing.get_origin(hint) in (typing.Union, types.UnionType) else (hint,)
    return any(isinstance(a, type) and issubclass(a, Wire) for a in args)


W = TypeVar("W", bound="type[Wire]")


@dataclass_transform(frozen_default=True, kw_only_default=True, field_specifiers=(field, doc))
def wire(cls: W) -> W:
    """Make a frozen, slotted dataclass with a generated builder; register it. Every message
    and part says what it is in its own docstring (its description in the schema and the
    typedefs, ``app.stream_schema``): a class without one is refused here, at import."""
    own = cls.__dict__.get("__doc__")
    if not isinstance(own, str) or not own.strip():
        raise TypeError(f"stream message {cls.__name__} has no docstring: say what it is (the schema's description)")
    made: W = dataclass(frozen=True, slots=True, kw_only=True)(cls)  # type: ignore[assignment]
    made.DOC = " ".join(own.split())
    _builder(made)
    REGISTRY.append(made)
    return made


REGISTRY: list[type[Wire]] = []


# --- parts ---------------------------------------------------------------------------------
@wire
class Meas(Wire):
    """What the robot's IMU measured (body axes: x forward, y left, z up)."""

    accel_m_s2: Vec3 = doc("accelerometer: specific force, +9.81 on z when level", "m/s^2")
    gyro_rad_s: Vec3 = doc("gyroscope: body rates", "rad/s")


@wire
class Pred(Wire):
    """The model at the same robot time and phase, in the same axes and units."""

    accel_m_s2: Vec3 = doc("predicted accelerometer reading", "m/s^2")
    gyro_rad_s: Vec3 = doc("predicted gyroscope reading", "rad/s")
    thrust_N: float = doc("both fins' force along body x (X)", "N")
    speed_m_s: float = doc("speed through the water", "m/s")
    u_m_s: float = doc("surge velocity", "m/s")
    v_m_s: float = doc("sway velocity", "m/s")
    r_rad_s: float = doc("yaw rate", "rad/s")
    x_m: float = doc("position in the tank, X", "m")
    y_m: float = doc("position in the tank, Y", "m")
    heading_rad: float = doc("heading, counter-clockwise seen from above", "rad")
    phase: float = doc("the model's gait phase (cycle fraction)")
    quasi_static_accel_m_s2: float = doc("the paper's eq 28: X / m_b", "m/s^2")
    fins_deg: list[float] = doc("the model's six joint angles L1 L2 L3 R1 R2 R3", "deg")
    fin_force_N: list[list[float]] = doc("each fin's horizontal force [[Fx, Fy] left, [Fx, Fy] right], body axes", "N")
    power_W: float = doc("hydrodynamic power the fins put into the water", "W", default=0.0)


@wire
class Est(Wire):
    """The twin's state as an estimate at this sample (``model.estimator``: the model predicts,
    the IMU corrects), each value with one standard deviation; and this sample's innovations
    (measured minus predicted, biases included) with their predicted spread."""

    speed_m_s: float = doc("estimated speed through the water", "m/s")
    speed_std_m_s: float = doc("its standard deviation", "m/s")
    u_m_s: float = doc("surge", "m/s")
    u_std_m_s: float = doc("its standard deviation", "m/s")
    v_m_s: float = doc("sway", "m/s")
    v_std_m_s: float = doc("its standard deviation", "m/s")
    r_rad_s: float = doc("yaw rate", "rad/s")
    r_std_rad_s: float = doc("its standard deviation", "rad/s")
    heading_rad: float = doc("heading, counter-clockwise seen from above", "rad")
    heading_std_rad: float = doc("its standard deviation (grows without a position fix)", "rad")
    x_m: float = doc("position in the tank, X", "m")
    x_std_m: float = doc("its standard deviation (grows without a position fix)", "m")
    y_m: float = doc("position in the tank, Y", "m")
    y_std_m: float = doc("its standard deviation", "m")
    accel_bias_m_s2: list[float] = doc("the accelerometer's estimated bias [x, y]", "m/s^2")
    accel_bias_std_m_s2: list[float] = doc("their standard deviations", "m/s^2")
    gyro_bias_z_rad_s: float = doc("the gyro's estimated bias on z", "rad/s")
    gyro_bias_z_std_rad_s: float = doc("its standard deviation", "rad/s")
    innovation: list[float] = doc("measured minus predicted [accel x m/s^2, accel y m/s^2, gyro z rad/s]")
    innovation_std: list[float] = doc("each innovation's predicted standard deviation, same units")
    nis: float = doc("normalised innovation squared of the three channels (chi-square, 3 dof, if consistent)")


@wire
class Consistency(Wire):
    """Whether the innovations are as large as the estimator predicts, over the fidelity window:
    the mean normalised innovation squared against its chi-square 95% band."""

    samples: int = doc("updates in the window")
    mean_nis: float = doc("their mean NIS (3 when consistent)")
    lo: float = doc("the band's lower end")
    hi: float = doc("the band's upper end")
    verdict: Literal["consistent", "model mismatch", "overconfident noise"] = doc(
        "consistent; model mismatch (innovations too large for their predicted spread); overconfident "
        "noise (too small: the noise model is too pessimistic)"
    )
    faults: list[str] = doc("the channels in fault now (accel_x, accel_y, gyro_z)")


@wire
class Holder(Wire):
    """Who holds control: the one viewer whose changes to shared state are taken."""

    client_id: str = doc("the holder's client id")
    label: str = doc("the name the holder chose")
    since_wall_s: float = doc("when control was taken (Unix time)", "s")


@wire
class ControlState(Wire):
    """The control part of ``status``: its holder, or nobody."""

    holder: Holder | None = doc("who may change shared state (null: nobody holds it; anyone may)")


@wire
class ModelState(Wire):
    """The model that predicts: its variant, its extensions, and the profile if one is used."""

    variant: str = doc("paper, extended or custom")
    flags: dict[str, bool] = doc("every extension of the paper's model, on or off")
    profile: str | None = doc("the calibrated profile predicting, if any", default=None)


@wire
class GaitState(Wire):
    """The robot's side of ``status``: its state, battery, faults, and the last command it acked."""

    robot_state: RobotState | None = doc("as the robot reports", default=None)
    battery_v: float | None = doc("battery voltage (null: unknown)", "V", default=None)
    faults: list[str] = doc("sensor faults the robot reports", default=[])
    acked: dict[str, float] | None = doc(
        "the last gait the robot acked (degrees where the name says _deg)", default=None
    )
    t_effective_s: float | None = doc("robot time the last acked command took effect", "s", default=None)
    seq: int | None = doc("sequence number of the last acked command", default=None)
    phase: float | None = doc("the gait phase the robot last reported (null: no gait runs)", default=None)
    prediction: bool = doc("the model knows what the fins do (false: send a gait)", default=True)


@wire
class ChannelFidelity(Wire):
    """One IMU channel's agreement of measurement and prediction over the fidelity window."""

    n: int = doc("samples with both a measurement and a prediction")
    rmse: float | None = doc("root mean square of measured minus predicted (SI units of the channel)")
    correlation: float | None = doc("Pearson correlation of measured and predicted")


@wire
class Fidelity(Wire):
    """How well the twin tracks the robot over the last seconds."""

    window_s: float = doc("the window the figures cover", "s")
    accel_x: ChannelFidelity = doc("forward acceleration, m/s^2")
    accel_y: ChannelFidelity = doc("lateral acceleration, m/s^2")
    yaw_rate: ChannelFidelity = doc("yaw rate, rad/s")
    consistency: Consistency | None = doc(
        "the estimator's innovations against their band (null: none yet)", default=None
    )


@wire
class RecordingState(Wire):
    """The session being recorded, while one is."""

    session_id: int = doc("the session being recorded")
    name: str = doc("its name")
    since_wall_s: float = doc("when it started (Unix time)", "s")
    duration_s: float = doc("session time recorded so far", "s")
    samples: int = doc("IMU samples written")
    fins: int = doc("FIN lines written")
    events: int = doc("events written")
    error: str = doc("what went wrong writing, if anything")
    drops: int = doc("messages the recorder's queue dropped")


# --- messages -----------------------------------------------------------------------------
@wire
class Sample(Wire):
    """One per ``$IMU`` line (100 Hz by default), live or replayed."""

    TYPE = "sample"
    t_s: float = doc("robot time: the robot's clock, unwrapped", "s")
    source: Source = doc("live or replay")
    phase: float | None = doc("gait phase the robot reported (cycle fraction; null: no gait runs)")
    meas: Meas = doc("the measurement")
    pred: Pred | None = doc("the prediction (null: the model cannot know what the fins do)")
    session_s: float | None = doc("session time on replayed samples; null live", "s", default=None)
    est: Est | None = doc(
        "the estimate, the model corrected by the IMU (null: the model cannot know what the fins do, or a replay)",
        default=None,
    )


@wire
class Fins(Wire):
    """One per ``$FIN`` line (10 Hz while a gait runs): the servo angles the robot commanded."""

    TYPE = "fins"
    t_s: float = doc("robot time", "s")
    source: Source = doc("live or replay")
    cycle: int = doc("fin-beat cycles since the gait began")
    left_deg: list[float] = doc("left fin's joint angles theta1 theta2 theta3", "deg")
    right_deg: list[float] = doc("right fin's joint angles theta1 theta2 theta3", "deg")
    session_s: float | None = doc("session time on replayed messages; null live", "s", default=None)


@wire
class Status(Wire):
    """Twice a second and at once on any change; the latest replaces any not yet sent.

    Each connection's copy ends with its own ``drops``, ``event_drops`` and ``client_id``
    (see :func:`status_for_client`)."""

    TYPE = "status"
    KIND = "state"
    source: Source = doc("always live: the server's state")
    mode: str = doc("live (kept for version 1 clients; replay is per viewer now)")
    link: dict[str, Any] | None = doc("the robot link: URL, state, robot, statistics (GET /api/link)")
    gait: GaitState = doc("the gait, as acked and as the robot reports it")
    control: ControlState = doc("who holds control")
    model: ModelState = doc("the prediction's model")
    recording: RecordingState | None = doc("the session being recorded, if any")
    fidelity: Fidelity | None = doc("how well the prediction tracks the robot over the last seconds")
    clients: int = doc("websocket clients connected")
    uptime_s: float = doc("seconds since the server started", "s")


@wire
class Hello(Wire):
    """The first message on every connection."""

    TYPE = "hello"
    KIND = "state"
    client_id: str = doc(
        "this connection's public id (others may see it): X-Fintwin-Client, and the "
        "client_id of POST /api/replay and the control routes"
    )
    client_secret: str = doc(
        "proves client_id: send it as X-Fintwin-Secret with every state-changing request; never share it"
    )
    version: str = doc("fintwin's version")
    stream_version: int = doc("this message schema's version")
    viser_port: int | None = doc(
        "the loopback port viser listens on (null: no 3D view); browsers reach the 3D "
        "view through this server's own port, at /viser/"
    )
    model: dict[str, Any] = doc("the prediction's variant, flags and every parameter (GET /api/model)")
    status: Status = doc("the current status")


@wire
class Replay(Wire):
    """This viewer's replay: sent to that connection alone, at every change."""

    TYPE = "replay"
    KIND = "event"
    state: Literal["playing", "paused", "ended", "stopped"] = doc("what the replay does now")
    session_id: int | None = doc("the session replayed (null once stopped)")
    name: str = doc("its name", default="")
    position_s: float = doc("session time shown now", "s", default=0.0)
    first_s: float = doc("session time of the first sample", "s", default=0.0)
    last_s: float = doc("session time of the last sample", "s", default=0.0)
    speed: float = doc("playback speed, 0.1-20", default=1.0)
    gap: bool = doc("the view jumped (a seek or a new replay): charts and trail break here", default=False)


@wire
class Fit(Wire):
    """A calibration job: sent to everyone as it starts, progresses and ends."""

    TYPE = "fit"
    KIND = "event"
    job_id: str = doc("the job")
    session_id: int | None = doc("the session fitted (null: the live refit of the last minute)")
    state: Literal["running", "done", "failed", "cancelled"] = doc("where the job is")
    started_wall: float = doc("when it started (Unix time)", "s")
    progress: dict[str, Any] | None = doc("model evaluations so far and the cost", default=None)
    report: dict[str, Any] | None = doc("the fit's report (POST /api/sessions/{id}/fit), once done", default=None)
    error: str | None = doc("why it failed", default=None)


@wire
class Suggestion(Wire):
    """The live refit's offer: a model that would track the robot better (adopt it with
    POST /api/suggestions/{id}/adopt)."""

    TYPE = "suggestion"
    KIND = "event"
    suggestion_id: str = doc("the suggestion")
    text: str = doc("what it offers, in words: 'force scale 0.62 +- 0.03 would cut the RMSE by 41%'")
    values: dict[str, float] = doc("the fitted values (dotted parameter names)")
    ci95: dict[str, list[float | None]] = doc("their 95% intervals")
    improvement: float = doc("the share by which the forward-acceleration RMSE would fall")
    window_s: float = doc("the span of the live stream it was fitted to", "s")
    based_on: str = doc("the model it starts from (variant or profile)")


@wire
class Pong(Wire):
    """The answer to a text frame ``ping``."""

    TYPE = "pong"
    KIND = "event"


@wire
class Event(Wire):
    """Something happened. ``kind`` says what; each kind's own fields follow."""

    TYPE = "event"
    KIND = "event"
    source: Source = doc("live or replay")
    wall_s: float = doc("when (Unix time)", "s")
    session_s: float | None = doc("session time, in a recorded session's export; null live", "s", default=None)


@dataclass_transform(frozen_default=True, kw_only_default=True, field_specifiers=(field, doc))
def event(cls: W) -> W:
    """An event kind: a subclass of Event with its own fields (after ``source`` and ``wall_s``)."""
    made = wire(cls)
    EVENT_KINDS[str(made.EVENT_KIND)] = made  # type: ignore[assignment]
    return made


EVENT_KINDS: dict[str, type[Event]] = {}


@event
class CommandEvent(Event):
    """A command sent to the robot (before its ACK)."""

    EVENT_KIND = "command"
    command: str = doc("GAIT, POSE or STOP")
    client: str | None = doc("who sent it (null: a script without a client id)")
    gait: dict[str, float] | None = doc("the gait sent (degrees where the name says _deg)", default=None)
    joint_angles_deg: list[float] | None = doc("the pose sent", "deg", default=None)


@event
class AckEvent(Event):
    """The robot acked a command: when it takes effect, and the round trip."""

    EVENT_KIND = "ack"
    command: str = doc("GAIT, POSE or STOP")
    seq: int = doc("its sequence number")
    t_effective_s: float = doc("robot time it takes effect (a gait: the next cycle boundary)", "s")
    rtt_ms: float | None = doc("round trip of the command", "ms", default=None)
    gait: dict[str, float] | None = doc("the gait acked", default=None)
    joint_angles_deg: list[float] | None = doc("the pose acked", "deg", default=None)
    client: str | None = doc("who sent it", default=None)


@event
class CommandFailedEvent(Event):
    """A command that did not reach an OK ACK (refused, timed out, or the link went down)."""

    EVENT_KIND = "command_failed"
    command: str = doc("GAIT, POSE or STOP")
    error: str = doc("why it did not reach an OK ACK")
    client: str | None = doc("who sent it", default=None)


@event
class LinkEvent(Event):
    """The link to the robot changed state (up, down, stale) or was switched to another URL."""

    EVENT_KIND = "link"
    state: LinkState = doc("the link's state")
    detail: str = doc("the reason, for down and stale", default="")
    url: str | None = doc("the link's URL, when it was switched", default=None)


@event
class RobotEvent(Event):
    """The robot said something about itself: FAILSAFE, its sensor faults, or its HELLO."""

    EVENT_KIND = "robot"
    state: RobotState | None = doc("FAILSAFE when the robot entered it", default=None)
    detail: str = doc("why", default="")
    faults: list[str] | None = doc("the robot's sensor faults, when they changed", default=None)
    hello: dict[str, Any] | None = doc("the robot's HELLO: firmware, protocol, imu_rate_hz", default=None)


@event
class ControlEvent(Event):
    """Control changed hands: taken, taken over, released, or its holder disconnected."""

    EVENT_KIND = "control"
    holder: Holder | None = doc("the new holder (null: released)")
    previous: Holder | None = doc("who held it before", default=None)
    detail: str = doc("how it changed: taken, taken over, released, disconnected", default="")


@event
class ModelEvent(Event):
    """The predicting model changed (a variant, a profile, or parameters)."""

    EVENT_KIND = "model"
    variant: str = doc("paper, extended or custom")
    flags: dict[str, bool] = doc("the extensions on")
    profile: str | None = doc("the profile, if one predicts", default=None)
    params: dict[str, Any] | None = doc("every parameter of the new model", default=None)
    client: str | None = doc("who changed it", default=None)


@event
class SessionEvent(Event):
    """A recorded session changed: started, done, cut, renamed, given a track, or deleted."""

    EVENT_KIND = "session"
    state: str = doc("recording, done, cut (a storage fault stopped it), renamed, track (one was added) or deleted")
    session_id: int = doc("the session")
    name: str | None = doc("its name", default=None)
    gait: dict[str, float] | None = doc("the gait running when it started", default=None)
    t_effective_s: float | None = doc("robot time that gait took effect", "s", default=None)
    detail: str = doc("why (a cut recording: the storage error)", default="")


@event
class AnnotationEvent(Event):
    """A note was added to a session, or deleted (``GET /api/sessions/{id}/annotations``)."""

    EVENT_KIND = "annotation"
    action: Literal["added", "deleted"] = doc("what happened to it")
    session_id: int = doc("the session it belongs to")
    annotation_id: int = doc("its id")
    sess_s: float = doc("the session time it points at", "s")
    t_s: float | None = doc("the robot time it points at (the charts' x axis)", "s")
    author: str = doc("who wrote it (their name, or client id)")
    text: str = doc("the note")


@event
class ProfilesEvent(Event):
    """A calibrated profile was saved or deleted."""

    EVENT_KIND = "profiles"
    action: Literal["saved", "deleted"] = doc("what happened to it")
    name: str = doc("the profile")
    client: str | None = doc("who did it", default=None)


@event
class FaultEvent(Event):
    """The robot is not doing what the model says (``state`` fault), or is again (clear): a
    channel's innovation stayed beyond 4 sigma for 2 s of robot time (``test`` innovation), or
    the unmodelled force the channel sees stayed at 3x or more of its usual on this motion for
    2 s (change; docs/model.md, "Faults as a change")."""

    EVENT_KIND = "fault"
    channel: Literal["accel_x", "accel_y", "gyro_z"] = doc("the channel that sees it")
    state: Literal["fault", "clear"] = doc("raised or cleared")
    t_s: float = doc("robot time", "s")
    level: float = doc(
        "innovation: the channel's RMS normalised innovation over the last second (sigmas); "
        "change: the force's RMS over the last second over its usual (a ratio)"
    )
    causes: str = doc("what usually makes it", default="")
    test: Literal["innovation", "change"] = doc("which detector raised it", default="innovation")


@event
class ModeEvent(Event):
    """The stream's mode for this viewer (live)."""

    EVENT_KIND = "mode"
    mode: str = doc("live")


def event_from_record(kind: str, wall_s: float, session_s: float | None, fields: dict[str, Any]) -> Event | None:
    """A recorded event (the session's event table) as the stream's event; None for a kind this
    version does not know."""
    cls = EVENT_KINDS.get(kind)
    if cls is None:
        return None
    names = {f.name for f in dataclasses.fields(cls)} - {"source", "wall_s", "session_s"}
    try:
        return cls(source="live", wall_s=wall_s, session_s=session_s, **{k: v for k, v in fields.items() if k in names})
    except TypeError:  # a field this kind needs is missing (an older recording)
        return None


def status_for_client(text: str, drops: int, event_drops: int, client_id: str) -> str:
    """One connection's status: the shared encoding with its own counters appended (no
    second JSON encoding per client)."""
    return f'{text[:-1]},"drops":{drops},"event_drops":{event_drops},"client_id":{json.dumps(client_id)}}}'
