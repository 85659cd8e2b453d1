"""Routes that talk to the robot: link, ports, gait, pose, STOP, control, health.

Every route here runs on the event loop (``async def``): the twin, the hub and control are
the loop's, and no route changes them from another thread.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request

from app import __version__
from app.api.deps import AnyoneDep, ClientDep, TwinDep, same_client
from app.api.schemas import COMMON, ClientLabelIn, CommandAck, ControlIn, GaitAck, GaitIn, LinkIn, PoseIn, responses
from app.link.transport import list_serial_ports
from app.link.url import check_from_network, parse
from model import DEG, Gait
from model.params import GAIT_FIELDS
from model.servos import SERVO_NAMES

router = APIRouter(prefix="/api")
COMMAND_ERRORS = responses(*COMMON, 409, 502, 503, 504)


@router.get("/health", tags=["server"], responses=responses(400, 403))
async def health(twin: TwinDep) -> dict[str, Any]:
    """Is the server up, and the robot link (no token needed)."""
    return {
        "status": "ok",
        "version": __version__,
        "link": None if twin.link is None else twin.link.state,
        "uptime_s": twin.uptime_s,
    }


@router.get("/link", tags=["link"], responses=responses(*COMMON))
async def get_link(twin: TwinDep) -> dict[str, Any]:
    """The robot link: URL, state, robot, statistics (lines/s by type, bytes/s, share of the baud,
    rejected lines by reason, round trip, last error)."""
    return twin.link_status()


@router.put("/link", tags=["link"], responses=responses(*COMMON, 409))
async def put_link(body: LinkIn, request: Request, twin: TwinDep, client: ClientDep) -> dict[str, Any]:
    """Switch the robot link (needs control), e.g. to ``serial:///dev/rfcomm0?baud=57600`` or back to
    ``sim://``; ``{"url": null}`` disconnects. From the network only sim://, serial ports and
    sockets to this machine are allowed (docs/security.md); the URL is checked before anything
    changes."""
    twin.control.check(client)
    parsed = None
    if body.url is not None:
        parsed = parse(body.url)
        ports = [p["device"] for p in list_serial_ports()]
        check_from_network(parsed, request.app.state.settings.link_hosts, ports)
    return await twin.set_link(parsed)


@router.get("/ports", tags=["link"], responses=responses(*COMMON))
async def ports() -> dict[str, Any]:
    """Serial ports on this machine (pyserial's list_ports), and the simulated robot."""
    return {"ports": list_serial_ports(), "simulated": "sim://"}


@router.get("/gait/fields", tags=["gait"], responses=responses(*COMMON))
async def gait_fields(twin: TwinDep) -> dict[str, Any]:
    """Every gait field: its name, label, unit, range, step and default (the model's own rules;
    the dashboard draws its sliders from this); and ``joints``, the servos a pose sets, in
    the order of its ``angles_deg``, with the limits the host holds them to (degrees)."""
    defaults = Gait().to_degrees()
    return {
        "fields": [
            {
                "name": f.user_name,
                "label": f.label,
                "doc": f.doc,
                "unit": f.unit,
                "min": f.lo,
                "max": f.hi,
                "min_open": f.lo_open,
                "max_open": f.hi_open,
                "step": f.step,
                "default": defaults[f.user_name],
            }
            for f in GAIT_FIELDS
        ],
        "joints": [
            {"name": name, "min": s.min_deg, "max": s.max_deg}
            for name, s in zip(SERVO_NAMES, twin.params.servos.all(), strict=True)
        ],
    }


@router.get("/gait", tags=["gait"], responses=responses(*COMMON))
async def get_gait(twin: TwinDep) -> dict[str, Any]:
    """The last gait the robot acked (degrees), when it took effect, and what the robot reports."""
    return {"gait": None if twin.gait is None else twin.gait.to_degrees(), **twin.status().gait.to_dict()}


@router.put("/gait", tags=["gait"], responses=COMMAND_ERRORS)
async def put_gait(body: GaitIn, twin: TwinDep, client: ClientDep) -> GaitAck:
    """Send a gait (needs control). Answers after the robot's ACK, with the robot time at which the
    gait takes effect (its next cycle boundary). Invalid values: 422 naming the field, in the
    API's units; nothing is sent."""
    gait = (twin.gait or Gait()).with_user(**body.model_dump(exclude_none=True))
    result = await twin.set_gait(gait, client)
    assert twin.gait is not None
    return GaitAck(
        seq=result.ack.seq,
        t_effective_s=result.ack.t_s,
        rtt_ms=round(result.rtt_s * 1000, 2),
        gait=twin.gait.to_degrees(),
    )


@router.post("/stop", tags=["gait"], responses=responses(400, 401, 403, 413, 502, 503, 504))
async def stop(twin: TwinDep, client: AnyoneDep) -> CommandAck:
    """STOP: fins to the neutral pose. For every client, with or without control, always."""
    result = await twin.stop_fins(client)
    return CommandAck(seq=result.ack.seq, t_effective_s=result.ack.t_s, rtt_ms=round(result.rtt_s * 1000, 2))


@router.post("/pose", tags=["gait"], responses=COMMAND_ERRORS)
async def pose(body: PoseIn, twin: TwinDep, client: ClientDep) -> CommandAck:
    """Hold the six servos at these angles (degrees) until the next command (needs control)."""
    result = await twin.set_pose(tuple(a * DEG for a in body.angles_deg), client)
    return CommandAck(seq=result.ack.seq, t_effective_s=result.ack.t_s, rtt_ms=round(result.rtt_s * 1000, 2))


@router.get("/control", tags=["control"], responses=responses(*COMMON))
async def get_control(twin: TwinDep) -> dict[str, Any]:
    """Who holds control (may change shared state: gait, pose, link, model, sessions). STOP is for everyone."""
    return twin.control.state().to_dict()


@router.post("/control", tags=["control"], responses=responses(*COMMON, 409))
async def take_control(body: ControlIn, twin: TwinDep, client: ClientDep) -> dict[str, Any]:
    """Take control, by the name others will see. Refused (409, naming the holder) while another
    client holds it, unless ``force``: then the previous holder is told at once. ``client_id``
    must be your own, proven by X-Fintwin-Client and X-Fintwin-Secret (403 otherwise)."""
    holder = twin.take_control(same_client(body.client_id, client), body.label, body.force)
    return {"holder": holder.to_dict()}


@router.delete("/control", tags=["control"], responses=responses(*COMMON))
async def release_control(twin: TwinDep, client: ClientDep) -> dict[str, Any]:
    """Release control (if the caller, by X-Fintwin-Client, holds it)."""
    if client:
        twin.release_control(client)
    return twin.control.state().to_dict()


@router.post("/clients", tags=["control"], status_code=201, responses=responses(*COMMON))
async def register_client(body: ClientLabelIn, request: Request) -> dict[str, Any]:
    """An identity for a script without a websocket: its ``client_id`` (public) and
    ``client_secret`` (send both, as X-Fintwin-Client and X-Fintwin-Secret, on every request)."""
    cid, secret = request.app.state.views.identities.register_script(body.label)
    return {"client_id": cid, "client_secret": secret}


@router.get("/clients", tags=["server"], responses=responses(*COMMON))
async def clients(request: Request) -> dict[str, Any]:
    """Every subscriber of the live stream (websockets, recorder, 3D view): what waits, what it dropped."""
    hub = request.app.state.hub
    return {
        "subscribers": [
            {
                "name": s.name,
                "pending": s.pending,
                "delivered": s.delivered,
                "drops": s.drops,
                "event_drops": s.event_drops,
            }
            for s in hub.subscribers
        ],
        "published": hub.published,
    }
