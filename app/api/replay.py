"""Replay, per viewer: each websocket client plays sessions to itself alone.

Every route names the viewer by the ``client_id`` its websocket's ``hello`` gave it; a replay
needs no control (it changes nothing shared), and everyone else stays live.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query, Request

from app.api.deps import ClientDep, same_client
from app.api.schemas import COMMON, ClientId, ClientIn, ReplayIn, SeekIn, SpeedIn, responses
from app.session import replay as player_rules
from app.stream import Replay
from app.views import Views

router = APIRouter(prefix="/api/replay", tags=["replay"])
ERRORS = responses(*COMMON, 404, 409)


def views(request: Request) -> Views:
    views: Views = request.app.state.views
    return views


@router.get("", responses=ERRORS)
async def replay_status(request: Request, client_id: Annotated[ClientId, Query()], client: ClientDep) -> dict[str, Any]:
    """This viewer's replay (``state`` stopped when it plays none)."""
    view = views(request).get(same_client(client_id, client))
    state = view.player.state() if view.player is not None else Replay(state="stopped", session_id=None)
    return {"replay": state.to_dict()}


@router.get("/speeds", responses=responses(*COMMON))
async def replay_speeds() -> dict[str, Any]:
    """A replay's speeds: the bounds any speed must be within, the default, and the choices
    the dashboard offers (multiples of real time)."""
    return {
        "min": player_rules.MIN_SPEED,
        "max": player_rules.MAX_SPEED,
        "default": player_rules.DEFAULT_SPEED,
        "choices": list(player_rules.SPEED_CHOICES),
    }


@router.post("", responses=ERRORS)
async def start_replay(body: ReplayIn, request: Request, client: ClientDep) -> dict[str, Any]:
    """Play a session to this viewer alone (``source`` "replay"); nothing is sent to the robot.
    Either it starts, or (a bad value, an unknown or empty session) nothing changes."""
    player = views(request).player(same_client(body.client_id, client))
    return {"replay": (await player.start(body.session_id, body.speed, body.start_s)).to_dict()}


@router.post("/pause", responses=ERRORS)
async def pause_replay(body: ClientIn, request: Request, client: ClientDep) -> dict[str, Any]:
    return {"replay": (await views(request).player(same_client(body.client_id, client)).pause()).to_dict()}


@router.post("/resume", responses=ERRORS)
async def resume_replay(body: ClientIn, request: Request, client: ClientDep) -> dict[str, Any]:
    return {"replay": (await views(request).player(same_client(body.client_id, client)).resume()).to_dict()}


@router.post("/seek", responses=ERRORS)
async def seek_replay(body: SeekIn, request: Request, client: ClientDep) -> dict[str, Any]:
    """Jump to ``t_s`` seconds from the session's start."""
    return {"replay": (await views(request).player(same_client(body.client_id, client)).seek(body.t_s)).to_dict()}


@router.post("/speed", responses=ERRORS)
async def speed_replay(body: SpeedIn, request: Request, client: ClientDep) -> dict[str, Any]:
    player = views(request).player(same_client(body.client_id, client))
    return {"replay": (await player.set_speed(body.speed)).to_dict()}


@router.post("/stop", responses=ERRORS)
async def stop_replay(body: ClientIn, request: Request, client: ClientDep) -> dict[str, Any]:
    """Back to live, for this viewer."""
    view = views(request).get(same_client(body.client_id, client))
    if view.player is not None:
        await view.player.stop()
    return {"replay": None}
