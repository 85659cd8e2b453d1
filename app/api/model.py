"""The model the prediction uses: variant, parameters or a calibrated profile; and profiles."""

from __future__ import annotations

import asyncio
import time
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Body, HTTPException, Request
from fastapi.responses import Response

from app import stream
from app.api.deps import ClientDep, TwinDep
from app.api.errors import unprocessable
from app.api.schemas import COMMON, ModelIn, PlainObject, ProfileName, responses
from app.profiles import ProfileError, Profiles, parse
from app.statuses import status_of
from app.twin import Twin
from model import FishParams
from model.params import BUILT_IN_VARIANTS

router = APIRouter(prefix="/api", tags=["model"])


def profiles(request: Request) -> Profiles:
    profiles: Profiles = request.app.state.profiles
    return profiles


def tell_profiles(twin: Twin, action: Literal["saved", "deleted"], name: str, client: str | None) -> None:
    """Tell every viewer that a profile was saved or deleted (their lists follow)."""
    twin.emit(stream.ProfilesEvent(source="live", wall_s=time.time(), action=action, name=name, client=client))


def profile_error(exc: ProfileError, loc: list[str]) -> HTTPException:
    status = status_of(exc) or 422
    if status == 422:
        return unprocessable([*loc, *exc.loc] if exc.field not in ("name", "file") else loc, str(exc))
    return HTTPException(status, detail={"msg": str(exc)})


@router.get("/model", responses=responses(*COMMON))
async def get_model(twin: TwinDep) -> dict[str, Any]:
    """The variant, its flags, the profile if one predicts, and every parameter (SI units in the names)."""
    return twin.model_info()


@router.put("/model", responses=responses(*COMMON, 404, 409))
async def put_model(body: ModelIn, request: Request, twin: TwinDep, client: ClientDep) -> dict[str, Any]:
    """Change the prediction (needs control): a variant with parameter overrides, or a profile by
    name. The live stepper keeps its state; a bad value or profile changes nothing."""
    twin.control.check(client)
    if body.profile is not None:
        try:
            prof = await asyncio.to_thread(profiles(request).get, body.profile)
        except ProfileError as exc:
            raise profile_error(exc, ["profile"]) from None
        twin.set_params(prof.params, client, profile=prof.name, biases=prof.biases, noise=prof.noise)
    else:
        twin.set_params(FishParams.variant_with(body.variant, body.params), client)
    return twin.model_info()


@router.get("/profiles", responses=responses(*COMMON))
async def list_profiles(request: Request) -> dict[str, Any]:
    """Every profile: name, when, from which session, the values fitted; and ``variants``, the
    built-in models one may choose instead (``PUT /api/model``'s ``variant``)."""
    return {"profiles": await asyncio.to_thread(profiles(request).list), "variants": list(BUILT_IN_VARIANTS)}


@router.get("/profiles/{name}", responses=responses(*COMMON, 404))
async def get_profile(name: ProfileName, request: Request) -> dict[str, Any]:
    """One profile whole: every parameter, its source and its fit report."""
    try:
        prof = await asyncio.to_thread(profiles(request).get, name)
    except ProfileError as exc:
        raise profile_error(exc, ["name"]) from None
    return prof.to_dict()


@router.post("/profiles", status_code=201, responses=responses(*COMMON, 409))
async def import_profile(
    request: Request,
    twin: TwinDep,
    client: ClientDep,
    body: Annotated[PlainObject, Body(description="a profile file's JSON")],
) -> dict[str, Any]:
    """Add a profile from its JSON (needs control); refused naming the field at fault."""
    twin.control.check(client)
    try:
        prof = parse(body)
        await asyncio.to_thread(profiles(request).save, prof)
    except ProfileError as exc:
        raise profile_error(exc, []) from None
    tell_profiles(twin, "saved", prof.name, client)
    return prof.summary()


@router.delete("/profiles/{name}", status_code=204, responses=responses(*COMMON, 404, 409))
async def delete_profile(name: ProfileName, request: Request, twin: TwinDep, client: ClientDep) -> Response:
    """Delete a profile (needs control). The prediction keeps its parameters if it used it."""
    twin.control.check(client)
    try:
        await asyncio.to_thread(profiles(request).delete, name)
    except ProfileError as exc:
        raise profile_error(exc, ["name"]) from None
    tell_profiles(twin, "deleted", name, client)
    return Response(status_code=204)
