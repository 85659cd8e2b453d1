"""Routes that talk to the robot: link, ports, gait, pose, STOP, control, health."""

from __future__ import annotations

import dataclasses

from fastapi import APIRouter, Depends, Request

from app import __version__
from app.api.deps import Authorized, client_id, get_twin
from app.api.errors import http_error
from app.api.schemas import CommandAck, ControlIn, GaitAck, GaitIn, LinkIn, PoseIn
from app.control import ControlHeld
from app.link.link import LinkError
from app.link.transport import list_serial_ports
from app.link.url import LinkUrlError
from app.twin import Twin
from model import DEG, Gait, ParameterError
from model.servos import check_gait

router = APIRouter(prefix="/api")


@router.get("/health", tags=["server"])
def health(twin: Twin = Depends(get_twin)) -> dict:
    """Is the server up, and the robot link."""
    return {"status": "ok", "version": __version__, "link": None if twin.link is None else twin.link.state,
            "mode": twin.mode, "uptime_s": twin.uptime_s}


@router.get("/link", tags=["link"], dependencies=[Authorized])
def get_link(twin: Twin = Depends(get_twin)) -> dict:
    """The robot link: URL, state, robot, statistics (lines/s by type, bytes/s, share of the baud,
    rejected lines by reason, round trip, last error)."""
    return twin.link.status() if twin.link is not None else {"state": "none"}


@router.put("/link", tags=["link"], dependencies=[Authorized])
async def put_link(body: LinkIn, twin: Twin = Depends(get_twin), client: str | None = Depends(client_id)) -> dict:
    """Switch the robot link, e.g. to ``serial:///dev/rfcomm0?baud=57600`` or back to ``sim://``."""
    try:
        twin.control.check(client)
        return await twin.set_link(body.url)
    except (LinkUrlError, ControlHeld) as exc:
        raise http_error(exc) from None


@router.get("/ports", tags=["link"], dependencies=[Authorized])
def ports() -> dict:
    """Serial ports on this machine (pyserial's list_ports), and the simulated robot."""
    return {"ports": list_serial_ports(), "simulated": "sim://"}


def _gait_from(body: GaitIn, current: Gait) -> Gait:
    values = current.to_degrees()
    values.update({k: v for k, v in body.model_dump().items() if v is not None})
    return Gait.from_degrees(**values)


@router.get("/gait", tags=["gait"], dependencies=[Authorized])
def get_gait(twin: Twin = Depends(get_twin)) -> dict:
    """The last gait the robot acked (degrees), when it took effect, and what the robot reports."""
    return {"gait": None if twin.gait is None else twin.gait.to_degrees(), **twin.status()["gait"]}


@router.put("/gait", tags=["gait"], dependencies=[Authorized], response_model=GaitAck,
            responses={409: {"description": "another client holds control"}, 422: {"description": "a bad field"},
                       502: {"description": "the robot refused"}, 503: {"description": "the link is down"},
                       504: {"description": "no ACK in time"}})
async def put_gait(body: GaitIn, twin: Twin = Depends(get_twin), client: str | None = Depends(client_id)) -> GaitAck:
    """Send a gait. Answers after the robot's ACK, with the robot time at which the gait takes
    effect (its next cycle boundary). Invalid values: 422 naming the field; nothing is sent."""
    try:
        gait = _gait_from(body, twin.gait or Gait())
        check_gait(gait, twin.params.servos)
        result = await twin.set_gait(gait, client)
    except (ParameterError, LinkError, ControlHeld) as exc:
        raise http_error(exc) from None
    return GaitAck(seq=result.ack.seq, t_effective_s=result.ack.t_s, rtt_ms=round(result.rtt_s * 1000, 2),
                   gait=gait.to_degrees())


@router.post("/stop", tags=["gait"], dependencies=[Authorized], response_model=CommandAck)
async def stop(twin: Twin = Depends(get_twin), client: str | None = Depends(client_id)) -> CommandAck:
    """STOP: fins to the neutral pose. Works for every client, with or without control."""
    try:
        result = await twin.stop_fins(client)
    except LinkError as exc:
        raise http_error(exc) from None
    return CommandAck(seq=result.ack.seq, t_effective_s=result.ack.t_s, rtt_ms=round(result.rtt_s * 1000, 2))


@router.post("/pose", tags=["gait"], dependencies=[Authorized], response_model=CommandAck)
async def pose(body: PoseIn, twin: Twin = Depends(get_twin), client: str | None = Depends(client_id)) -> CommandAck:
    """Hold the six servos at these angles (degrees) until the next command."""
    try:
        result = await twin.set_pose(tuple(a * DEG for a in body.angles_deg), client)
    except (LinkError, ControlHeld) as exc:
        raise http_error(exc) from None
    return CommandAck(seq=result.ack.seq, t_effective_s=result.ack.t_s, rtt_ms=round(result.rtt_s * 1000, 2))


@router.get("/control", tags=["control"], dependencies=[Authorized])
def get_control(twin: Twin = Depends(get_twin)) -> dict:
    """Who holds control (may send gaits, poses, links, models). STOP is for everyone."""
    return twin.control.as_dict()


@router.post("/control", tags=["control"], dependencies=[Authorized])
def take_control(body: ControlIn, twin: Twin = Depends(get_twin)) -> dict:
    """Take control. Refused (409, naming the holder) while another client holds it, unless ``force``."""
    try:
        holder = twin.control.take(body.client_id, body.label, body.force)
    except ControlHeld as exc:
        raise http_error(exc) from None
    twin.event("control", holder=dataclasses.asdict(holder))
    twin.publish_status()
    return {"holder": holder.as_dict()}


@router.delete("/control", tags=["control"], dependencies=[Authorized])
def release_control(twin: Twin = Depends(get_twin), client: str | None = Depends(client_id)) -> dict:
    if client and twin.control.release(client):
        twin.event("control", holder=None)
        twin.publish_status()
    return twin.control.as_dict()


@router.get("/clients", tags=["server"], dependencies=[Authorized])
def clients(request: Request) -> dict:
    """Every subscriber of the live stream (websockets, recorder, 3D view): what waits, what it dropped."""
    hub = request.app.state.hub
    return {"subscribers": [{"name": s.name, "pending": s.pending, "delivered": s.delivered, "drops": s.drops,
                             "event_drops": s.event_drops} for s in hub.subscribers], "published": hub.published}
