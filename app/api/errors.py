"""Errors of the twin as HTTP answers: every bad input a 4xx naming what is wrong."""

from __future__ import annotations

from typing import Any

from fastapi import HTTPException

from app.control import ControlHeld
from app.link.link import CommandInvalid, CommandRejected, CommandTimeout, LinkDown, LinkError, LinkReadOnly
from app.link.url import LinkUrlError
from model import ParameterError

# model field -> API field, for 422s in the API's own names
_GAIT_FIELDS = {"Gait.freq_hz": "freq_hz", "Gait.tr_pwr": "tr_pwr", "Gait.tr_rec": "tr_rec",
                "Gait.gamma0_rad": "gamma0_deg", "Gait.gamma1_rad": "gamma1_deg",
                "Gait.beta_pwr_rad": "beta_pwr_deg", "Gait.beta_rec_rad": "beta_rec_deg",
                "Gait.scale_left": "scale_left", "Gait.scale_right": "scale_right",
                "Gait.stroke_plane_rad": "stroke_plane_deg"}
_POSE_INDEX = {"L1": 0, "L2": 1, "L3": 2, "R1": 3, "R2": 4, "R3": 5}


def unprocessable(loc: list[Any], msg: str, value: Any = None) -> HTTPException:
    """A 422 shaped like FastAPI's own validation errors."""
    return HTTPException(422, detail=[{"type": "value_error", "loc": ["body", *loc], "msg": msg, "input": value}])


def api_field(field: str) -> list[Any]:
    if field in _GAIT_FIELDS:
        return [_GAIT_FIELDS[field]]
    if field.startswith("pose."):
        name = field.split(".", 1)[1]
        return ["angles_deg", _POSE_INDEX[name]] if name in _POSE_INDEX else ["angles_deg"]
    if field.startswith("FishParams."):
        return ["params", *field.split(".")[1:]]
    return [field]


def http_error(exc: Exception) -> HTTPException:
    """Map the twin's errors to status codes (docs/api.md lists them)."""
    if isinstance(exc, ParameterError):
        text = exc.allowed + (f" ({exc.detail})" if exc.detail else "")
        return unprocessable(api_field(exc.field), text, exc.value)
    if isinstance(exc, CommandInvalid):
        return unprocessable(api_field(exc.field), str(exc))
    if isinstance(exc, LinkUrlError):
        return unprocessable(["url"], str(exc))
    if isinstance(exc, ControlHeld):
        return HTTPException(409, detail={"msg": str(exc), "holder": exc.holder.as_dict()})
    if isinstance(exc, LinkReadOnly):
        return HTTPException(409, detail={"msg": str(exc)})
    if isinstance(exc, CommandRejected):
        return HTTPException(502, detail={"msg": str(exc), "reason": exc.reason, "seq": exc.ack.seq})
    if isinstance(exc, CommandTimeout):
        return HTTPException(504, detail={"msg": str(exc)})
    if isinstance(exc, LinkDown | LinkError):
        return HTTPException(503, detail={"msg": str(exc)})
    raise exc
