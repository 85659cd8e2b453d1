"""Calibration over HTTP: fit a session (a background job, its progress on the stream), and
the live refit's suggestions."""

from __future__ import annotations

import asyncio
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Path, Request
from pydantic import Field

from app.api.deps import ClientDep, OwnerDep, TwinDep, too_busy
from app.api.errors import unprocessable
from app.api.model import profile_error, tell_profiles
from app.api.schemas import COMMON, ProfileName, Strict, Text, responses
from app.calibrate import Busy, parse_names, recording
from app.jobs import JobsBusy
from app.profiles import ProfileError
from app.session.faults import Conflict, NotFound
from model import FishParams, ParameterError
from model.calibrate import DEFAULT_PARAMS, FitError, check_names
from model.params import BUILT_IN_VARIANTS

router = APIRouter(prefix="/api", tags=["calibration"])


class FitIn(Strict):
    params: list[Annotated[Text, Field(max_length=80)]] = Field(
        default_factory=lambda: list(DEFAULT_PARAMS),
        max_length=12,
        description="dotted model parameters to fit (the IMU's biases are always estimated)",
    )
    start: ProfileName | None = Field(
        None,
        alias="from",
        description="the variant or profile to start from (default: the better variant "
        f"for the session, {' or '.join(BUILT_IN_VARIANTS)})",
    )
    holdout: float = Field(0.3, ge=0.0, le=0.9, description="the share at the end of every gait segment never fitted")
    save: ProfileName | None = Field(None, description="keep the result as a profile of this name (needs control)")


class AdoptIn(Strict):
    name: ProfileName


@router.post("/sessions/{session_id}/fit", status_code=202, responses=responses(*COMMON, 404, 409, 429))
async def start_fit(
    session_id: int, body: FitIn, request: Request, twin: TwinDep, client: ClientDep, owner: OwnerDep
) -> dict[str, Any]:
    """Fit the model to a session: a background job (its progress, model evaluations so far of
    at most a bound, and its report as ``fit`` messages on the stream, and here with GET), one
    at a time per session (409 while one runs) and per client (429 with Retry-After while your
    own job runs, or when every worker is busy). A session without IMU samples or a gait, or a
    parameter that does not exist, is refused at once."""
    if body.save is not None:
        twin.control.check(client)
    try:
        check_names(FishParams(), body.params)
    except ParameterError as exc:
        index = next((i for i, n in enumerate(body.params) if exc.field.endswith(n.strip())), 0)
        raise unprocessable(["params", index], f"{exc.field.removeprefix('FishParams.')}: {exc.allowed}") from None
    store = request.app.state.store
    try:
        await asyncio.to_thread(recording, store, session_id)
    except FitError as exc:
        raise Conflict(str(exc)) from None
    if body.start is not None and body.start not in BUILT_IN_VARIANTS:
        try:
            await asyncio.to_thread(request.app.state.profiles.get, body.start)
        except ProfileError as exc:
            raise profile_error(exc, ["from"]) from None
    try:
        job = await request.app.state.fits.start(
            session_id, parse_names(",".join(body.params)), body.start, body.holdout, body.save, owner
        )
    except Busy as exc:
        raise HTTPException(409, detail={"msg": str(exc)}) from None
    except JobsBusy as exc:
        raise too_busy(exc) from None
    return {"job": job.to_dict()}


@router.get("/sessions/{session_id}/fit", responses=responses(*COMMON, 404))
async def get_fit(session_id: int, request: Request) -> dict[str, Any]:
    """The session's latest fit: running (with its progress), done (with its report), failed or cancelled."""
    job = request.app.state.fits.latest.get(session_id)
    if job is None:
        raise NotFound(f"no fit of session {session_id} since the server started: POST one")
    return {"job": job.to_dict()}


@router.delete("/sessions/{session_id}/fit", responses=responses(*COMMON, 404))
async def cancel_fit(session_id: int, request: Request, owner: OwnerDep) -> dict[str, Any]:
    """Cancel the session's running fit (its worker process is ended): only the client that
    started it may (403 for another)."""
    fits = request.app.state.fits
    if not fits.running(session_id):
        raise NotFound(f"no fit of session {session_id} is running")
    if fits.owners.get(session_id) != owner:
        raise HTTPException(
            403,
            detail={
                "msg": f"the fit of session {session_id} is another client's: only the "
                "client that started it may cancel it"
            },
        )
    fits.cancel(session_id)
    return {"cancelled": True}


@router.get("/suggestions", responses=responses(*COMMON))
async def suggestions(request: Request) -> dict[str, Any]:
    """What the live refit offers now (the newest suggestion, if any)."""
    live = request.app.state.live_fit
    return {"suggestions": [m.to_dict() for m, _ in live.suggestions.values()], "refits": live.fits}


@router.post("/suggestions/{suggestion_id}/adopt", responses=responses(*COMMON, 404, 409))
async def adopt(
    suggestion_id: Annotated[str, Path(max_length=64)],
    body: AdoptIn,
    request: Request,
    twin: TwinDep,
    client: ClientDep,
) -> dict[str, Any]:
    """Keep a suggestion as a profile and predict with it from now on (needs control)."""
    twin.control.check(client)
    try:
        prof = await asyncio.to_thread(
            request.app.state.live_fit.adopt, suggestion_id, body.name, request.app.state.profiles
        )
    except ProfileError as exc:
        if exc.field == "suggestion_id":
            raise NotFound(str(exc)) from None
        raise profile_error(exc, ["name"]) from None
    tell_profiles(twin, "saved", prof.name, client)
    twin.set_params(prof.params, client, profile=prof.name, biases=prof.biases, noise=prof.noise)
    return twin.model_info()
