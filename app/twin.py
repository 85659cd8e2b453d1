"""The live twin: the robot link, the prediction beside it, control and the gait, publishing
everything into the hub. The HTTP and websocket routes call this; so do tests.

Threads: the link's reader and writer threads hand their batches to ``_on_link`` through the
event loop (``call_soon_threadsafe``); everything here runs on the loop's thread, which owns
the twin's state, the predictor and the hub.

Data flow: link -> ``_on_link`` -> predictor -> hub (``sample``, ``fins``, events, ``status``)
-> every subscriber (websockets, recorder, 3D view), each at its own pace.
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import time
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING, Any

from app import stream
from app.config import Settings
from app.control import Control, LimitsWidened
from app.fidelity import FidelityWindow
from app.hub import Hub
from app.link.link import FAILSAFE_NOTE, STOP_ANSWER_S, Batch, CommandResult, CommandTimeout, Link, LinkError
from app.link.link import LinkEvent as LinkStateChange
from app.link.messages import FAULTS, Ack, Fin, Hello, Imu, Status
from app.link.url import LinkUrl, parse
from app.predictor import Biases, Predictor
from model import FishParams, Gait
from model.estimator import EstimatorNoise
from model.params import DEG, to_dict
from model.servos import widened_limits
from model.stepper import Hold

if TYPE_CHECKING:
    from app.session.recorder import Recorder


class Twin:
    def __init__(
        self,
        settings: Settings,
        hub: Hub,
        params: FishParams | None = None,
        profile: str | None = None,
        biases: Biases | None = None,
        noise: EstimatorNoise | None = None,
    ) -> None:
        self.settings = settings
        self.hub = hub
        self.control = Control()
        self.params = params or FishParams.variant(settings.variant)
        # the limits the host enforces on every command: the operator's configuration at start
        # (its variant, --set, --profile); a change over the network may only narrow them
        self.safety_servos = self.params.servos
        self.profile = profile
        self.biases = biases  # the profile's fitted IMU biases, applied live
        self.noise = noise  # ... and its sensors' noise, for the estimator
        self.predictor = Predictor(self.params, biases, estimate=settings.estimator, noise=noise)
        self.fidelity = FidelityWindow()
        self.link: Link | None = None
        self.gait: Gait | None = None
        self.gait_state = stream.GaitState()
        self.last_phase: float | None = None
        self.started_wall = time.time()
        self.recorder: Recorder | None = None  # set by the server
        self.sample_sinks: list[Callable[[Imu, stream.Pred | None], None]] = []
        self.command_sinks: list[Callable[[str, Any, float], None]] = []
        self._status_task: asyncio.Task[None] | None = None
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

    async def set_link(self, url: str | LinkUrl | None) -> dict[str, Any]:
        """Switch the robot link (the old one stops first), or disconnect with None.
        LinkUrlError for a bad URL, before anything changes."""
        parsed = None if url is None else (url if isinstance(url, LinkUrl) else parse(url))
        async with self._link_lock:
            if self.link is not None:
                await self.link.stop()
                self.link = None
            # the estimator starts afresh
            self.predictor = Predictor(self.params, self.biases, estimate=self.settings.estimator, noise=self.noise)
            self.fidelity.clear()
            self.gait = None
            self.gait_state = stream.GaitState()
            self.last_phase = None
            if parsed is not None:
                self.link = Link(parsed, sink=self._on_link, servos=self.params.servos)
                await self.link.start()
        if parsed is None:
            self.emit(stream.LinkEvent(source="live", wall_s=time.time(), state="stopped", detail="disconnected"))
        else:
            self.emit(stream.LinkEvent(source="live", wall_s=time.time(), state="connecting", url=parsed.raw))
        self.publish_status()
        return self.link_status()

    def link_status(self) -> dict[str, Any]:
        return self.link.status() if self.link is not None else {"state": "none", "url": None}

    # --- from the robot (on the loop's thread) -------------------------------------------------
    def _on_link(self, batch: Batch) -> None:
        publish = self.hub.publish
        for m in batch:
            if type(m) is Imu:
                self.last_phase = m.phase
                predictor = self.predictor
                pred = predictor.on_imu(m)
                est = predictor.est
                publish(
                    stream.Sample(
                        t_s=m.t_s,
                        source="live",
                        phase=m.phase,
                        meas=stream.Meas(accel_m_s2=(m.ax, m.ay, m.az), gyro_rad_s=(m.gx, m.gy, m.gz)),
                        pred=pred,
                        est=est,
                    )
                )
                if pred is not None:
                    lx, ly = predictor.level_accel  # levelled: the model is planar
                    self.fidelity.add(
                        m.t_s,
                        lx,
                        ly,
                        m.gz,
                        pred.accel_m_s2[0],
                        pred.accel_m_s2[1],
                        pred.gyro_rad_s[2],
                        math.nan if est is None else est.nis,
                    )
                for fault in predictor.fault_events:
                    self.emit(dataclasses.replace(fault, wall_s=time.time()))
                for sink in self.sample_sinks:
                    sink(m, pred)
            elif type(m) is Fin:
                publish(
                    stream.Fins(
                        t_s=m.t_s,
                        source="live",
                        cycle=m.cycle,
                        left_deg=[a / DEG for a in m.angles_rad[:3]],
                        right_deg=[a / DEG for a in m.angles_rad[3:]],
                    )
                )
            elif type(m) is LinkStateChange:
                self.emit(stream.LinkEvent(source="live", wall_s=m.wall_s, state=m.state, detail=m.detail))
                if m.state != "up":
                    # what the robot does now is unknown until its next status line (it may be
                    # in FAILSAFE already): say so, rather than repeat its last state
                    self.last_phase = None
                    g = self.gait_state
                    self.gait_state = stream.GaitState(
                        acked=g.acked, t_effective_s=g.t_effective_s, seq=g.seq, prediction=g.prediction
                    )
                self.publish_status()
            elif type(m) is Status:
                self._robot_status(m)
            elif type(m) is Hello:
                self.emit(stream.RobotEvent(source="live", wall_s=time.time(), hello=m._asdict()))
            elif type(m) is Ack:
                pass  # commands resolve through the link's futures

    def _robot_status(self, m: Status) -> None:
        g = self.gait_state
        if m.state == "FAILSAFE" and g.robot_state != "FAILSAFE":
            self.emit(
                stream.RobotEvent(
                    source="live",
                    wall_s=time.time(),
                    state="FAILSAFE",
                    detail="the robot heard no host line for 1.5 s: fins neutral",
                )
            )
        faults = [text for bit, text in FAULTS.items() if m.faults & bit]
        if faults != g.faults:
            self.emit(stream.RobotEvent(source="live", wall_s=time.time(), faults=faults))
        changed = m.state != g.robot_state
        # in FAILSAFE the fins are neutral: no gait of the host's runs any more
        acked = None if m.state == "FAILSAFE" else g.acked
        self.gait_state = stream.GaitState(
            robot_state=m.state,
            battery_v=m.battery_v,
            faults=faults,
            acked=acked,
            t_effective_s=g.t_effective_s,
            seq=g.seq,
            phase=g.phase,
            prediction=g.prediction,
        )
        if changed:
            self.publish_status()

    def emit(self, event: stream.Event) -> None:
        self.hub.publish(event)

    # --- commands ----------------------------------------------------------------------------
    def _require_link(self) -> Link:
        if self.link is None:
            raise LinkError("no robot link is connected: choose one (PUT /api/link)")
        return self.link

    async def _send(
        self, name: str, send: Callable[[Link], Awaitable[CommandResult]], client: str | None, **fields: Any
    ) -> CommandResult:
        """A command to the robot with its events: ``command`` first, then ``ack`` or
        ``command_failed`` (and the LinkError raised) if it does not reach an OK ACK."""
        link = self._require_link()
        self.emit(stream.CommandEvent(source="live", wall_s=time.time(), command=name, client=client, **fields))
        try:
            result = await send(link)
        except LinkError as exc:
            self.emit(
                stream.CommandFailedEvent(
                    source="live", wall_s=time.time(), command=name, error=str(exc), client=client
                )
            )
            raise
        g = self.gait_state
        self.gait_state = stream.GaitState(
            robot_state=g.robot_state,
            battery_v=g.battery_v,
            faults=g.faults,
            acked=fields.get("gait"),
            t_effective_s=result.ack.t_s,
            seq=result.ack.seq,
            phase=g.phase,
            prediction=True,
        )
        self.emit(
            stream.AckEvent(
                source="live",
                wall_s=time.time(),
                command=name,
                seq=result.ack.seq,
                t_effective_s=result.ack.t_s,
                rtt_ms=round(result.rtt_s * 1000, 2),
                client=client,
                **fields,
            )
        )
        for sink in self.command_sinks:
            sink(name, fields.get("gait") or fields.get("joint_angles_deg"), result.ack.t_s)
        self.publish_status()
        return result

    async def set_gait(self, gait: Gait, client: str | None = None) -> CommandResult:
        """Send a gait (control needed). The robot runs, and the model predicts, the gait as the
        wire carries it (whole mHz, per mille, tenths of a degree)."""
        self.control.check(client)
        link = self._require_link()
        wire = link.wire_gait(gait)  # checked and encoded, once: CommandInvalid for a gait the servos cannot do
        result = await self._send("GAIT", lambda lk: lk.gait(wire), client, gait=wire.gait.to_degrees())
        self.predictor.gait_acked(wire.gait, result.ack.t_s)
        self.gait = wire.gait
        return result

    async def set_pose(self, joint_angles_rad: tuple[float, ...], client: str | None = None) -> CommandResult:
        self.control.check(client)
        degrees = [a / DEG for a in joint_angles_rad]
        result = await self._send("POSE", lambda lk: lk.pose(joint_angles_rad), client, joint_angles_deg=degrees)
        self.predictor.hold_acked(tuple(joint_angles_rad), result.ack.t_s)
        self.gait = None
        return result

    async def stop_fins(self, client: str | None = None) -> CommandResult:
        """STOP: anyone may, always; answered within ``STOP_ANSWER_S`` whatever the link does
        (the link keeps that deadline itself; this is the last guard)."""
        try:
            result = await asyncio.wait_for(self._send("STOP", lambda lk: lk.stop_fins(), client), STOP_ANSWER_S + 0.1)
        except TimeoutError:
            raise CommandTimeout(f"STOP was not answered within {STOP_ANSWER_S + 0.1:g} s; {FAILSAFE_NOTE}") from None
        self.predictor.hold_acked(Hold.neutral().joint_angles_rad, result.ack.t_s)
        self.gait = None
        return result

    def set_params(
        self,
        params: FishParams,
        client: str | None = None,
        profile: str | None = None,
        biases: Biases | None = None,
        noise: EstimatorNoise | None = None,
    ) -> None:
        """Switch the prediction's model (variant, parameters, or a profile) while it runs.
        LimitsWidened (and nothing changes) if its servos would go beyond ``safety_servos``."""
        self.control.check(client)
        widened = widened_limits(self.safety_servos, params.servos)
        if widened:
            raise LimitsWidened(widened)
        self.params = params
        self.profile = profile
        self.biases = biases
        self.noise = noise
        self.predictor.set_params(params, biases, noise)  # the estimator keeps the body's state
        self.fidelity.clear()
        if self.link is not None:
            self.link.servos = params.servos
        self.emit(
            stream.ModelEvent(
                source="live",
                wall_s=time.time(),
                variant=params.variant_name,
                flags=params.options.flags(),
                profile=profile,
                params=to_dict(params),
                client=client,
            )
        )
        self.publish_status()

    # --- control -----------------------------------------------------------------------------
    def take_control(self, client_id: str, label: str, force: bool) -> stream.Holder:
        holder, previous = self.control.take(client_id, label, force)
        self.emit(
            stream.ControlEvent(
                source="live",
                wall_s=time.time(),
                holder=holder,
                previous=previous,
                detail="taken over" if previous is not None else "taken",
            )
        )
        self.publish_status()
        return holder

    def release_control(self, client_id: str, detail: str = "released") -> bool:
        released = self.control.release(client_id)
        if released is not None:
            self.emit(
                stream.ControlEvent(source="live", wall_s=time.time(), holder=None, previous=released, detail=detail)
            )
            self.publish_status()
        return released is not None

    # --- status ------------------------------------------------------------------------------
    def model_state(self) -> stream.ModelState:
        return stream.ModelState(
            variant=self.params.variant_name, flags=self.params.options.flags(), profile=self.profile
        )

    def model_info(self) -> dict[str, Any]:
        """The prediction's model as GET /api/model shows it (every parameter)."""
        return {
            "variant": self.params.variant_name,
            "flags": self.params.options.flags(),
            "profile": self.profile,
            "params": to_dict(self.params),
        }

    @property
    def uptime_s(self) -> float:
        return round(time.time() - self.started_wall, 1)

    def status(self) -> stream.Status:
        g = self.gait_state
        gait = stream.GaitState(
            robot_state=g.robot_state,
            battery_v=g.battery_v,
            faults=g.faults,
            acked=g.acked if self.gait is not None else None,
            t_effective_s=g.t_effective_s,
            seq=g.seq,
            phase=self.last_phase,
            prediction=self.predictor.known,
        )
        return stream.Status(
            source="live",
            mode="live",
            link=None if self.link is None else self.link.status(),
            gait=gait,
            control=self.control.state(),
            model=self.model_state(),
            recording=None if self.recorder is None else self.recorder.status(),
            fidelity=self.fidelity.summary(self.predictor.faults.active),
            clients=sum(1 for s in self.hub.subscribers if s.name.startswith("ws:")),
            uptime_s=self.uptime_s,
        )

    async def start_recording(self, name: str, notes: str) -> int:
        """A new session of the live stream, with where it came from (link, robot, model);
        its first event says what the fins were doing. Conflict if one is recording."""
        assert self.recorder is not None
        link = self.link
        sid = await self.recorder.start(
            name,
            notes,
            "" if link is None else link.url.raw,
            None if link is None or link.hello is None else link.hello._asdict(),
            self.model_info(),
        )
        self.emit(
            stream.SessionEvent(
                source="live",
                wall_s=time.time(),
                state="recording",
                session_id=sid,
                name=name,
                gait=self.gait_state.acked if self.gait is not None else None,
                t_effective_s=self.gait_state.t_effective_s,
            )
        )
        self.publish_status()
        return sid

    def publish_status(self) -> None:
        self.hub.publish(self.status())

    async def _status_loop(self) -> None:
        period = 1.0 / self.settings.status_hz
        while True:
            await asyncio.sleep(period)
            self.publish_status()
