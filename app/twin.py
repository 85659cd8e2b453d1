"""The live twin: the robot link, the prediction beside it, control and the gait, publishing
everything into the hub. The HTTP and websocket routes call this; so do replay and tests.

Data flow: link (reader thread) -> ``_on_link`` in the event loop -> predictor -> hub
(``sample``, ``fins``, ``event``, ``status``) -> every subscriber (websockets, recorder,
3D view), each at its own pace.
"""

from __future__ import annotations

import asyncio
import time
from typing import Any

from app.config import Settings
from app.control import Control
from app.hub import Hub, Message
from app.link.link import CommandResult, Link, LinkError, LinkEvent
from app.link.messages import FAULTS, Ack, Fin, Hello, Imu, Status
from app.link.url import LinkUrl, parse
from app.predictor import Predictor
from model import FishParams, Gait
from model.params import DEG, to_dict
from model.stepper import Hold


class Twin:
    def __init__(self, settings: Settings, hub: Hub) -> None:
        self.settings = settings
        self.hub = hub
        self.control = Control()
        self.params = FishParams.variant(settings.variant)
        self.predictor = Predictor(self.params)
        self.link: Link | None = None
        self.gait: Gait | None = None
        self.gait_info: dict[str, Any] = {}
        self.last_fins: dict[str, Any] | None = None
        self.last_phase: float | None = None
        self.mode = "live"            # "replay" while a session plays back
        self.started_wall = time.time()
        self.recorder = None          # app.session.recorder.Recorder, set by the server
        self.replay = None            # app.session.replay.Replay, set by the server
        self._status_task: asyncio.Task | None = None
        self._link_lock = asyncio.Lock()

    # --- life cycle --------------------------------------------------------------------------
    async def start(self) -> None:
        await self.set_link(self.settings.link_url)
        self._status_task = asyncio.create_task(self._status_loop(), name="twin-status")

    async def stop(self) -> None:
        if self._status_task is not None:
            self._status_task.cancel()
        if self.link is not None:
            await self.link.stop()

    async def set_link(self, url: str | LinkUrl) -> dict[str, Any]:
        """Switch the robot link (the old one stops first); LinkUrlError for a bad URL."""
        parsed = url if isinstance(url, LinkUrl) else parse(url)
        async with self._link_lock:
            if self.link is not None:
                await self.link.stop()
            self.link = Link(parsed, sink=self._on_link, servos=self.params.servos)
            self.predictor = Predictor(self.params)
            self.gait = None
            self.gait_info = {}
            await self.link.start()
        self.event("link", url=parsed.raw, state="connecting")
        self.publish_status()
        return self.link.status()

    # --- from the robot ----------------------------------------------------------------------
    def _on_link(self, batch: list) -> None:
        publish = self.hub.publish
        for m in batch:
            kind = type(m)
            if kind is Imu:
                self.last_phase = m.phase
                pred = self.predictor.on_imu(m)
                publish(Message({"type": "sample", "t_s": m.t_s, "source": "live", "phase": m.phase,
                                 "meas": {"accel_m_s2": [m.ax, m.ay, m.az], "gyro_rad_s": [m.gx, m.gy, m.gz]},
                                 "pred": pred}))
            elif kind is Fin:
                self.last_fins = {"type": "fins", "t_s": m.t_s, "source": "live", "cycle": m.cycle,
                                  "left_deg": [a / DEG for a in m.angles_rad[:3]],
                                  "right_deg": [a / DEG for a in m.angles_rad[3:]]}
                publish(Message(self.last_fins))
            elif kind is LinkEvent:
                self.event("link", state=m.state, detail=m.detail)
                self.publish_status()
            elif kind is Status:
                if m.state == "FAILSAFE" and self.gait_info.get("robot_state") != "FAILSAFE":
                    self.event("robot", state="FAILSAFE", detail="the robot heard no host line for 1.5 s")
                self.gait_info["robot_state"] = m.state
                self.gait_info["battery_v"] = m.battery_v
                faults = [text for bit, text in FAULTS.items() if m.faults & bit]
                if faults != self.gait_info.get("faults", []):
                    self.event("robot", faults=faults)
                self.gait_info["faults"] = faults
            elif kind is Hello:
                self.event("robot", hello=m._asdict())
            elif kind is Ack:
                pass          # commands resolve through the link's futures

    def event(self, kind: str, **fields: Any) -> None:
        self.hub.publish(Message({"type": "event", "kind": kind, "source": "live", "wall_s": time.time(), **fields},
                                 kind="event"))

    # --- commands ----------------------------------------------------------------------------
    def _require_link(self) -> Link:
        if self.link is None:
            raise LinkError("no robot link is configured")
        return self.link

    async def _send(self, name: str, send, client: str | None, **fields: Any) -> CommandResult:
        """A command to the robot with its events: ``command`` first, then ``command_failed``
        (and the LinkError raised) if it does not reach an OK ACK."""
        link = self._require_link()
        self.event("command", command=name, **fields, client=client)
        try:
            return await send(link)
        except LinkError as exc:
            self.event("command_failed", command=name, error=str(exc), client=client)
            raise

    def _acked(self, name: str, result: CommandResult, acked: dict[str, Any] | None, **fields: Any) -> None:
        self.gait_info.update(acked=acked, t_effective_s=result.ack.t_s, seq=result.ack.seq)
        self.event("ack", command=name, seq=result.ack.seq, t_effective_s=result.ack.t_s, **fields)
        self.publish_status()

    async def set_gait(self, gait: Gait, client: str | None = None) -> CommandResult:
        self.control.check(client)
        result = await self._send("GAIT", lambda link: link.gait(gait), client, gait=gait.to_degrees())
        self.predictor.gait_acked(gait, result.ack.t_s)
        self.gait = gait
        self._acked("GAIT", result, gait.to_degrees(), rtt_ms=round(result.rtt_s * 1000, 2), gait=gait.to_degrees())
        return result

    async def set_pose(self, joint_angles_rad: tuple[float, ...], client: str | None = None) -> CommandResult:
        self.control.check(client)
        degrees = [a / DEG for a in joint_angles_rad]
        result = await self._send("POSE", lambda link: link.pose(joint_angles_rad), client, joint_angles_deg=degrees)
        self.predictor.hold_acked(tuple(joint_angles_rad), result.ack.t_s)
        self.gait = None
        self._acked("POSE", result, None, joint_angles_deg=degrees)
        return result

    async def stop_fins(self, client: str | None = None) -> CommandResult:
        """STOP: anyone may, always."""
        result = await self._send("STOP", lambda link: link.stop_fins(), client)
        self.predictor.hold_acked(Hold.neutral().joint_angles_rad, result.ack.t_s)
        self.gait = None
        self._acked("STOP", result, None)
        return result

    def set_params(self, params: FishParams, client: str | None = None) -> None:
        self.control.check(client)
        self.params = params
        self.predictor.set_params(params)
        if self.link is not None:
            self.link.servos = params.servos
        self.event("model", variant=params.variant_name, flags=params.options.flags(), client=client)
        self.publish_status()

    # --- status ------------------------------------------------------------------------------
    def model_info(self) -> dict[str, Any]:
        return {"variant": self.params.variant_name, "flags": self.params.options.flags(),
                "params": to_dict(self.params)}

    @property
    def uptime_s(self) -> float:
        return round(time.time() - self.started_wall, 1)

    def status(self) -> dict[str, Any]:
        link = None if self.link is None else self.link.status()
        return {
            "type": "status", "source": self.mode,
            "link": link,
            "gait": {**self.gait_info, "phase": self.last_phase, "prediction": self.predictor.known},
            "control": self.control.as_dict(),
            "model": {"variant": self.params.variant_name, "flags": self.params.options.flags()},
            "mode": self.mode,
            "recording": None if self.recorder is None else self.recorder.status(),
            "replay": None if self.replay is None else self.replay.status(),
            "clients": sum(1 for s in self.hub.subscribers if s.name.startswith("ws:")),
            "uptime_s": self.uptime_s,
        }

    def set_mode(self, mode: str) -> None:
        """"live" or "replay": while a session plays back, the websockets hold live samples back."""
        self.mode = mode
        self.event("mode", mode=mode)
        self.publish_status()

    async def start_recording(self, name: str, notes: str) -> int:
        """A new session of the live stream, with where it came from (link, robot, model);
        its first event says what the fins were doing. Conflict if one is recording."""
        link = self.link
        sid = await self.recorder.start(name, notes, "" if link is None else link.url.raw,
                                        None if link is None or link.hello is None else link.hello._asdict(),
                                        self.model_info())
        info = self.gait_info
        self.event("session", state="recording", session_id=sid, name=name,
                   gait=info.get("acked") if self.gait is not None else None,
                   t_effective_s=info.get("t_effective_s"))
        self.publish_status()
        return sid

    def publish_status(self) -> None:
        self.hub.publish(Message(self.status(), kind="state", key="status"))

    async def _status_loop(self) -> None:
        period = 1.0 / self.settings.status_hz
        while True:
            await asyncio.sleep(period)
            self.publish_status()
