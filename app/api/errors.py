"""Errors as HTTP answers: every bad input a 4xx naming what is wrong, in the API's own names
and units, quoting at most a short excerpt of the input; every body of the documented shape
(``{"detail": {"msg": ...}}``, or for 422 ``{"detail": [{"loc", "msg", "type", "input"}]}``).

Not the session store's errors themselves: those, and SQLite's faults named as them, are
``app/session/faults.py``'s; this module only answers them (with ``app/statuses.py``'s status)."""

from __future__ import annotations

import math
from typing import Any

from fastapi import FastAPI, HTTPException, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.control import ControlHeld, LimitsWidened
from app.link.link import CommandInvalid, CommandRejected, CommandTimeout, LinkDown, LinkError, LinkReadOnly
from app.link.url import LinkUrlError
from app.session.faults import StoreError
from app.statuses import status_of
from model import ParameterError
from model.params import GAIT_FIELD, gait_error_in_user_terms
from model.servos import SERVO_NAMES

_POSE_INDEX = {name: i for i, name in enumerate(SERVO_NAMES)}  # pose.L2 -> angles_deg[1]
EXCERPT = 60


def excerpt(value: Any) -> Any:
    """A short, JSON-safe piece of an input, for an error message (never the whole input)."""
    if value is None or isinstance(value, bool):
        return value
    if isinstance(value, int):
        return value if abs(value) < 1 << 53 else str(value)[:EXCERPT]
    if isinstance(value, float):
        return value if math.isfinite(value) else str(value)
    if isinstance(value, str):
        text = value.encode("utf-8", "backslashreplace").decode("utf-8")
        return text if len(text) <= EXCERPT else text[:EXCERPT] + "..."
    if isinstance(value, list | tuple):
        return f"a list of {len(value)}"
    if isinstance(value, dict):
        return f"an object with {len(value)} field(s)"
    return type(value).__name__


def field_error(loc: list[Any], msg: str, value: Any = None, kind: str = "value_error") -> dict[str, Any]:
    msg = msg.encode("utf-8", "backslashreplace").decode("utf-8")  # a name quoted from the input
    return {
        "loc": [excerpt(str(x)) if not isinstance(x, int) else x for x in loc],
        "msg": msg,
        "type": kind,
        "input": excerpt(value),
    }


def unprocessable(loc: list[Any], msg: str, value: Any = None) -> HTTPException:
    """A 422 shaped like FastAPI's own validation errors."""
    return HTTPException(422, detail=[field_error(["body", *loc], msg, value)])


def api_field(exc: ParameterError) -> tuple[list[Any], Any]:
    """Where a model error points in the API's body, and the value in the API's units."""
    field = exc.field
    if field.startswith("Gait.") and field.removeprefix("Gait.") in GAIT_FIELD:
        name, value = gait_error_in_user_terms(exc)
        return [name], value
    if field.startswith("pose."):
        name = field.split(".", 1)[1]
        return (["angles_deg", _POSE_INDEX[name]] if name in _POSE_INDEX else ["angles_deg"]), exc.value
    if field.startswith("FishParams."):
        return ["params", *field.split(".")[1:]], exc.value
    return [field], exc.value


def http_error(exc: Exception) -> HTTPException:
    """Map the twin's errors to status codes (docs/api.md lists them)."""
    if isinstance(exc, ParameterError):
        detail = []
        for e in (exc, *exc.also):
            loc, value = api_field(e)
            detail.append(field_error(["body", *loc], e.allowed + (f" ({e.detail})" if e.detail else ""), value))
        return HTTPException(422, detail=detail)
    if isinstance(exc, CommandInvalid):
        loc, value = api_field(ParameterError(exc.field, exc.value, str(exc)))
        return unprocessable(loc, str(exc), value)
    if isinstance(exc, LinkUrlError):
        return unprocessable(["url"], str(exc))
    if isinstance(exc, LimitsWidened):
        return HTTPException(403, detail={"msg": str(exc), "widened": exc.widened})
    if isinstance(exc, ControlHeld):
        return HTTPException(409, detail={"msg": str(exc), "holder": exc.holder.to_dict()})
    if isinstance(exc, LinkReadOnly):
        return HTTPException(409, detail={"msg": str(exc)})
    if isinstance(exc, CommandRejected):
        return HTTPException(502, detail={"msg": str(exc), "reason": exc.reason, "seq": exc.ack.seq})
    if isinstance(exc, CommandTimeout):
        return HTTPException(504, detail={"msg": str(exc)})
    if isinstance(exc, LinkDown | LinkError):
        return HTTPException(503, detail={"msg": str(exc)})
    if isinstance(exc, StoreError):
        return HTTPException(status_of(exc) or 400, detail={"msg": str(exc)})
    raise exc


def install(app: FastAPI) -> None:
    """The handlers that keep every error body of the documented shape."""

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = []
        for e in exc.errors()[:20]:
            msg = str(e.get("msg", "invalid"))
            errors.append(field_error(list(e.get("loc", ())), msg, e.get("input"), str(e.get("type", "value_error"))))
        return JSONResponse({"detail": errors}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        return JSONResponse(
            {"detail": shaped(exc.status_code, exc.detail)}, status_code=exc.status_code, headers=exc.headers
        )

    for cls in (ParameterError, LinkError, LinkUrlError, ControlHeld, LimitsWidened, StoreError):
        app.add_exception_handler(cls, _mapped)


async def _mapped(request: Request, exc: Exception) -> JSONResponse:
    mapped = http_error(exc)
    return JSONResponse({"detail": shaped(mapped.status_code, mapped.detail)}, status_code=mapped.status_code)


def shaped(status: int, detail: Any) -> Any:
    """The documented shape: a 422 lists field errors; every other error is ``{"msg": ...}``."""
    if status == 422:
        if isinstance(detail, list):
            return detail
        msg = detail.get("msg", str(detail)) if isinstance(detail, dict) else str(detail)
        return [field_error(["body"], msg)]
    if isinstance(detail, dict) and "msg" in detail:
        return detail
    return {"msg": str(detail)}
