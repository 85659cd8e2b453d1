"""Request and response bodies (pydantic, at the HTTP boundary only).

Every request body is strict: numbers are JSON numbers (not booleans, not strings), floats are
finite, strings hold no lone surrogates, and unknown fields are refused. The gait's ranges are
the model's (``model.params.GAIT_FIELDS``): they are shown in the OpenAPI schema from there and
checked by the model, whose error becomes a 422 in the API's own names and units.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, create_model
from pydantic_core import InitErrorDetails, PydanticCustomError

from app.jsoncheck import problem
from app.session.replay import DEFAULT_SPEED, MAX_SPEED, MIN_SPEED
from model.params import BUILT_IN_VARIANTS, DEFAULT_VARIANT, GAIT_FIELDS, GaitField
from model.servos import SERVO_NAMES


def _no_surrogates(text: str) -> str:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise ValueError("must be valid Unicode (it holds a lone surrogate)") from None
    return text


Text = Annotated[str, AfterValidator(_no_surrogates)]


def _plain(value: Any) -> Any:
    """Free-form JSON (model parameters, a profile) checked at every depth: finite numbers,
    integers below 2**53, no lone surrogates; the error's loc names the value at fault."""
    found = problem(value)
    if found is not None:
        loc, msg, bad = found
        raise ValidationError.from_exception_data(
            "plain JSON", [InitErrorDetails(type=PydanticCustomError("plain_json", msg), loc=loc, input=bad)]
        )
    return value


Params = Annotated[dict[str, dict[str, Any]], AfterValidator(_plain)]
PlainObject = Annotated[dict[str, Any], AfterValidator(_plain)]
ClientId = Annotated[
    str,
    Field(
        min_length=1,
        max_length=64,
        pattern=r"^[A-Za-z0-9_.:-]+$",
        description="the client_id of your websocket's hello message",
    ),
]
SessionId = Annotated[int, Field(ge=1, le=(1 << 63) - 1, description="a session's id")]
ProfileName = Annotated[
    str,
    Field(
        min_length=1,
        max_length=64,
        pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$",
        description="letters, digits, _ . - (a file name in the data folder)",
    ),
]


class Strict(BaseModel):
    model_config = ConfigDict(strict=True, allow_inf_nan=False, extra="forbid")


# --- errors ---------------------------------------------------------------------------------
class Problem(BaseModel):
    """``detail`` of every error answer but 422: ``msg`` says what is wrong; some add more
    (``holder`` for 409 control, ``reason`` for 502)."""

    model_config = ConfigDict(extra="allow")
    msg: str


class ProblemOut(BaseModel):
    detail: Problem


class FieldError(BaseModel):
    model_config = ConfigDict(extra="allow")
    loc: list[str | int]
    msg: str
    type: str
    input: Any = Field(None, description="an excerpt of the value at fault")


class FieldErrorsOut(BaseModel):
    detail: list[FieldError]


ERRORS = {
    400: "the Host header is not this server's name, or a malformed request",
    401: "no token, or the wrong one",
    403: "a request from another web page's origin, or from another machine to a server without a token",
    404: "no such session, track, profile, job or viewer",
    409: "control is held by another client, the link is read-only, or the resource is busy or damaged",
    413: "the request body is too large",
    415: "the uploaded file is not text",
    422: "a bad field: detail lists each, loc names it",
    429: "no worker for this job now: your own job is running, or every worker is busy (detail.reason: yours, "
    "full); try again after Retry-After seconds",
    502: "the robot refused the command (detail.reason)",
    503: "the robot link is down, or the server is busy",
    504: "no ACK from the robot in time",
    507: "the disk is full",
}


def responses(*codes: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` for the error statuses a route really answers."""
    return {
        code: {"description": ERRORS[code], "model": FieldErrorsOut if code == 422 else ProblemOut} for code in codes
    }


COMMON = (400, 401, 403, 413, 422)


# --- the robot ---------------------------------------------------------------------------------
def _gait_field(f: GaitField) -> tuple[Any, Any]:
    bound: dict[str, Any] = {}
    bound["exclusiveMinimum" if f.lo_open else "minimum"] = f.lo
    bound["exclusiveMaximum" if f.hi_open else "maximum"] = f.hi
    unit = f" ({f.unit})" if f.unit else ""
    return (float | None, Field(None, description=f"{f.doc}{unit}", json_schema_extra=bound))


GaitIn = create_model(  # type: ignore[call-overload]
    "GaitIn",
    __base__=Strict,
    __doc__="A gait in the API's names (degrees where a name says _deg). Fields left out keep their "
    "current values (the last acked gait, or the defaults).",
    **{f.user_name: _gait_field(f) for f in GAIT_FIELDS},
)


class GaitAck(BaseModel):
    seq: int
    t_effective_s: float = Field(description="robot time at which the gait takes effect (a cycle boundary)")
    rtt_ms: float
    gait: dict[str, float] = Field(description="the gait the robot runs: as the wire carries it")


class PoseIn(Strict):
    model_config = ConfigDict(json_schema_extra={"example": {"angles_deg": [0, 30, -45, 0, -30, -45]}})
    angles_deg: list[float] = Field(
        min_length=len(SERVO_NAMES),
        max_length=len(SERVO_NAMES),
        description=f"servo angles {' '.join(SERVO_NAMES)} ([Ry Rz Ry] joint angles), "
        "degrees (GET /api/gait/fields: joints, their limits)",
    )


class CommandAck(BaseModel):
    seq: int
    t_effective_s: float
    rtt_ms: float


class LinkIn(Strict):
    model_config = ConfigDict(json_schema_extra={"example": {"url": "serial:///dev/rfcomm0?baud=57600"}})
    url: Text | None = Field(..., max_length=2000, description="the link URL, or null to disconnect")


class ControlIn(Strict):
    client_id: ClientId
    label: Text = Field("", max_length=64, description="the name others see")
    force: bool = Field(False, description="take control from the client holding it")


class ClientIn(Strict):
    client_id: ClientId


class ClientLabelIn(Strict):
    label: str = Field("", max_length=24, pattern=r"^[A-Za-z0-9_-]*$", description="a prefix of the id, to read it")


# --- the model ---------------------------------------------------------------------------------
VARIANT_PATTERN = f"^({'|'.join(BUILT_IN_VARIANTS)})$"  # a str and a pattern: the answers stay as before


class ModelIn(Strict):
    model_config = ConfigDict(
        json_schema_extra={"example": {"variant": BUILT_IN_VARIANTS[-1], "params": {"fin": {"force_scale": 0.8}}}}
    )
    variant: str = Field(DEFAULT_VARIANT, pattern=VARIANT_PATTERN)
    params: Params = Field(default_factory=dict, description="overrides of FishParams, nested as GET /api/model shows")
    profile: ProfileName | None = Field(None, description="switch to this profile (variant and params ignored)")


# --- sessions ------------------------------------------------------------------------------
class SessionIn(Strict):
    model_config = ConfigDict(json_schema_extra={"example": {"name": "0.99 Hz rowing", "notes": "tank 2"}})
    name: Text = Field("", max_length=200)
    notes: Text = Field("", max_length=10_000)


class SessionPatch(Strict):
    name: Text | None = Field(None, min_length=1, max_length=200)
    notes: Text | None = Field(None, max_length=10_000)


def _note_text(text: str) -> str:
    text = text.strip()
    if not text:
        raise ValueError("must hold some text (not only spaces)")
    bad = next(
        (
            c
            for c in text
            if (ord(c) < 32 and c not in "\n\t")
            or 0x7F <= ord(c) < 0xA0
            or c in "\u2028\u2029\u202e\u2066\u2067\u2068\u2069\u202a\u202b\u202c\u202d"
        ),
        None,
    )
    if bad is not None:
        raise ValueError(f"must not hold control characters (it holds U+{ord(bad):04X})")
    return text


NoteText = Annotated[Text, Field(min_length=1, max_length=500), AfterValidator(_note_text)]


class AnnotationIn(Strict):
    model_config = ConfigDict(json_schema_extra={"example": {"text": "fin L2 touched the wall", "session_s": 12.5}})
    text: NoteText = Field(description="the note: 1-500 characters, no control characters but newline and tab")
    session_s: float | None = Field(
        None,
        ge=0,
        le=1e9,
        description="session time it points at (a replay's sample.session_s); leave out for the recording's time now",
    )
    t_s: float | None = Field(
        None,
        ge=-1e9,
        le=1e12,
        description="or the robot time it points at (a live sample.t_s; within the last minute of the recording)",
    )


class ReplayIn(Strict):
    model_config = ConfigDict(
        json_schema_extra={"example": {"client_id": "viewer-1a2b3c", "session_id": 1, "speed": 2.0, "start_s": 0}}
    )
    client_id: ClientId
    session_id: SessionId
    speed: float = Field(DEFAULT_SPEED, ge=MIN_SPEED, le=MAX_SPEED)
    start_s: float = Field(0.0, ge=0, le=1e7, description="session time to start at, s")


class SeekIn(Strict):
    client_id: ClientId
    t_s: float = Field(ge=0, le=1e7, description="session time: seconds from the session's first sample")


class SpeedIn(Strict):
    client_id: ClientId
    speed: float = Field(ge=MIN_SPEED, le=MAX_SPEED)


class WhatIfIn(Strict):
    model_config = ConfigDict(json_schema_extra={"example": {"variant": BUILT_IN_VARIANTS[-1], "params": {}}})
    variant: str = Field(DEFAULT_VARIANT, pattern=VARIANT_PATTERN)
    params: Params = Field(default_factory=dict, description="overrides of FishParams, nested as GET /api/model shows")
    profile: ProfileName | None = Field(None, description="re-run with this profile instead")


RunChannel = Literal[
    "ax",
    "ay",
    "az",
    "gx",
    "gy",
    "gz",
    "p_ax",
    "p_ay",
    "p_gz",
    "p_thrust",
    "p_speed",
    "p_x",
    "p_y",
    "p_heading",
    "phase",
]


class RunIn(Strict):
    session_id: SessionId
    what_if: WhatIfIn | None = Field(
        None,
        description="re-run the prediction with another model: the run's p_ax, "
        "p_ay, p_gz and p_speed are then the what-if's",
    )
    event: str | None = Field(
        None,
        pattern=r"^(gait|mark|annotation):[0-9]{1,9}$",
        description="align='event': gait:N (its N-th gait change, from 0), mark:N (its N-th "
        "timeline mark) or annotation:ID",
    )
    offset_s: float = Field(0.0, ge=-1e6, le=1e6, description="added to the run's time on the shared axis, s")
    label: Text | None = Field(None, max_length=100)


class RunsIn(Strict):
    model_config = ConfigDict(
        json_schema_extra={
            "example": {
                "runs": [{"session_id": 1}, {"session_id": 2, "offset_s": 0.5}],
                "align": "event",
                "channels": ["ax", "p_ax"],
            }
        }
    )
    runs: list[RunIn] = Field(min_length=1, max_length=6)
    align: Literal["session", "robot", "event"] = Field(
        "session",
        description="session: each from its own start; robot: the robot's clock; event: each run's event at 0",
    )
    channels: list[RunChannel] = Field(["ax", "p_ax"], min_length=1, max_length=8)
    t0: float | None = Field(
        None,
        ge=-1e7,
        le=1e7,
        description="the statistics' and the cycle's range on the shared axis, s (the whole run without)",
    )
    t1: float | None = Field(None, ge=-1e7, le=1e7)
    max_points: int = Field(1500, ge=10, le=20_000, description="points per run and channel at most")
