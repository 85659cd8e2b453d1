"""The prediction, in step with the robot: the model's live stepper fed with what the robot
reports (the acked gait and the phase in every ``$IMU`` line).

A gait the robot acked begins in the model at the robot time the ACK names (the next cycle
boundary), as it does on the robot; every IMU line advances the model to its robot time and
re-aligns the model's phase with the robot's. When the robot reports no gait (STOP,
FAILSAFE) the model's fins go still; when the robot runs a gait the host did not send (it was
swimming before fintwin connected) there is no prediction until a gait is sent.

Beside the open-loop prediction, the estimator (``model.estimator``: an unscented Kalman
filter on the same stepper's schedule and phase lock) is corrected by every IMU sample: the
twin's state follows its robot (``est``), with one standard deviation on each value, the
innovations of the three channels, and a fault detector on them (``fault_events``). It keeps
its state across a STOP, a new gait and a profile switch; a new Predictor (a link change)
starts it afresh, and a robot that reboots (its clock runs back) restarts it by itself.

A profile's fitted IMU biases (``biases``) are added to the open-loop prediction of the
sensors (it then predicts what the IMU reads) and start the estimator's bias states.

The model is planar; the hull also rolls and pitches, which puts gravity into the horizontal
accelerometer axes. Each sample's specific force is levelled with the attitude the IMU itself
measures (``model.attitude``: a complementary filter; ``level_accel``), and the estimator and
the live fidelity compare the levelled x and y with the model.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
from typing import Literal

from app.link.messages import Imu
from app.stream import Est, FaultEvent, Pred
from model import FishParams, Gait
from model.attitude import AttitudeFilter
from model.estimator import (
    DISTURBANCE_NAMES,
    ChangeDetector,
    Estimate,
    Estimator,
    EstimatorNoise,
    FaultDetector,
    Innovation,
)
from model.estimator import FaultEvent as ModelFault
from model.params import DEG
from model.stepper import Hold, Prediction, Stepper

Biases = tuple[float, float, float]  # accel x, accel y (m/s^2), gyro z (rad/s)
log = logging.getLogger("fintwin.predictor")
# The estimator's compiled lanes: on a fresh install they take a minute or more to compile, so
# they are compiled in a thread of their own (``warm_estimator``), never before the robot's
# HELLO, never on the loop; until then the samples carry no ``est``.
ESTIMATOR_READY = threading.Event()
_WARMING = threading.Event()  # its thread was started (once per process)
_warming = threading.Lock()


def warm_estimator(params: FishParams) -> None:
    """Compile (or load from numba's cache) the estimator's kernels; then ESTIMATOR_READY."""
    if ESTIMATOR_READY.is_set() or not _warming.acquire(blocking=False):
        return
    try:
        e = Estimator(params)
        e.schedule(Gait(), 0.0)
        e.update_imu(0.01, 0.0, 0.0, 0.0, phase=0.01)
        e.update_imu(0.02, 0.0, 0.0, 0.0, phase=0.02)
        ESTIMATOR_READY.set()
    except Exception:  # no estimate then, and the prediction goes on
        log.exception("the estimator could not be compiled: the twin runs open loop")
    finally:
        _warming.release()


class Predictor:
    def __init__(
        self,
        params: FishParams,
        biases: Biases | None = None,
        *,
        estimate: bool = True,
        noise: EstimatorNoise | None = None,
    ) -> None:
        self.stepper = Stepper(params)
        self.noise = noise or EstimatorNoise()  # the estimator's (a profile's fit measured its sensors')
        self.known = True  # the model knows what the fins do
        self.gait: Gait | None = None
        self.biases: Biases = biases or (0.0, 0.0, 0.0)
        self.estimates = estimate
        self.estimator: Estimator | None = None
        if estimate and ESTIMATOR_READY.is_set():
            self._start_estimator()
        self.faults = FaultDetector()  # innovations beyond 4 sigma (a sensor, a model known close)
        self.changes = ChangeDetector()  # the unmodelled forces changing within a motion (a fin)
        self.attitude = AttitudeFilter()
        self.level_accel: tuple[float, float] = (0.0, 0.0)  # the last sample's levelled ax, ay
        self.est: Est | None = None  # at the last IMU line
        self.innovation: Innovation | None = None
        self.fault_events: list[FaultEvent] = []  # raised or cleared at the last IMU line
        self._fed = False  # the estimator has followed a known motion

    @property
    def params(self) -> FishParams:
        return self.stepper.params

    def _start_estimator(self) -> None:
        """The estimator, on the stepper's schedule so far (its kernels are compiled)."""
        est = Estimator(self.params, self.noise)
        for t, motion in [(self.stepper.t_s, self.stepper.motion), *self.stepper.upcoming]:
            est.schedule(motion, t)
        if self.biases != (0.0, 0.0, 0.0):
            est.set_biases(*self.biases)
        self.estimator = est
        self._fed = False

    def set_params(self, params: FishParams, biases: Biases | None = None, noise: EstimatorNoise | None = None) -> None:
        """A profile switch: the open loop keeps its state; so does the estimator's body state,
        with the new profile's biases (none: zero for the open loop, the estimator keeps its own)
        and its sensors' noise (none: the defaults)."""
        self.stepper.set_params(params)
        self.noise = noise or EstimatorNoise()
        self.changes.restart()
        self.biases = biases or (0.0, 0.0, 0.0)
        if self.estimator is not None:
            self.estimator.set_noise(self.noise)
            self.estimator.set_params(params, biases=biases)

    def warm_up(self) -> None:
        """Run a throwaway stepper of the same model through what ``on_imu`` runs, so that the
        compiled code is loaded (from numba's cache: about 0.15 s) before the first IMU line,
        not while it waits."""
        s = Stepper(self.params)
        s.schedule(Gait(), 0.0)
        s.advance(0.05, 0.02)
        s.schedule(Hold.neutral(), 0.06)
        s.advance(0.08)

    def gait_acked(self, gait: Gait, t_effective_s: float) -> None:
        self.stepper.schedule(gait, t_effective_s)
        self.changes.restart(t_effective_s)
        if self.estimator is not None:
            self.estimator.schedule(gait, t_effective_s)
        self.gait = gait
        self.known = True

    def hold_acked(self, joint_angles_rad: tuple[float, ...], t_s: float) -> None:
        hold = Hold(tuple(joint_angles_rad))
        self.stepper.schedule(hold, t_s)
        self.changes.restart(t_s)
        if self.estimator is not None:
            self.estimator.schedule(hold, t_s)
        self.gait = None
        self.known = True

    def on_imu(self, imu: Imu) -> Pred | None:
        """The prediction at this IMU line's time, or None when the model cannot know."""
        st = self.stepper
        upcoming = st.upcoming
        running = isinstance(st.motion, Gait) or any(isinstance(m, Gait) for _, m in upcoming)
        self.est, self.innovation, self.fault_events = None, None, []
        if imu.phase is None:
            if isinstance(st.motion, Gait) and not upcoming:
                stop_at = max(imu.t_s, st.t_s)
                st.schedule(Hold.neutral(), stop_at)  # the robot stopped its gait
                if self.estimator is not None:
                    self.estimator.schedule(Hold.neutral(), stop_at)
                self.gait = None
            self.known = True
        elif not running:
            self.known = False
        if not self.known:
            if imu.t_s < st.t_s:
                st.reset(imu.t_s)
            else:
                st.advance(imu.t_s)
            self._fed = False
            self._level(imu, None)
            return None
        pred = prediction(st.advance(imu.t_s, imu.phase))
        self._level(imu, pred)
        if self.estimator is None and self.estimates:
            if ESTIMATOR_READY.is_set():
                self._start_estimator()
            elif not _WARMING.is_set():  # after the robot's HELLO, never before it: in a thread
                _WARMING.set()
                threading.Thread(
                    target=warm_estimator, args=(self.params,), name="estimator-warm-up", daemon=True
                ).start()
        if self.estimator is not None:
            self._estimate(imu)
        bx, by, bz = self.biases
        if bx or by or bz:
            a, g = pred.accel_m_s2, pred.gyro_rad_s
            pred = dataclasses.replace(
                pred, accel_m_s2=(a[0] + bx, a[1] + by, a[2]), gyro_rad_s=(g[0], g[1], g[2] + bz)
            )
        return pred

    def _level(self, imu: Imu, pred: Pred | None) -> None:
        """The attitude the IMU measures, aided by the model's own linear acceleration, and the
        sample's specific force levelled with it (``level_accel``)."""
        accel = (imu.ax, imu.ay, imu.az)
        linear = None if pred is None else (pred.accel_m_s2[0], pred.accel_m_s2[1], 0.0)
        self.attitude.step(imu.t_s, (imu.gx, imu.gy, imu.gz), accel, linear)
        lx, ly, _ = self.attitude.level(accel)
        self.level_accel = (lx, ly)

    def _estimate(self, imu: Imu) -> None:
        est = self.estimator
        assert est is not None
        if not self._fed:  # a known motion begins (at start, or after a gait the host did not send)
            est.reset(imu.t_s)  # from rest at this robot time, with the profile's biases
            if self.biases != (0.0, 0.0, 0.0):
                est.set_biases(*self.biases)
            self.faults.reset()
            self.changes.reset()
            self._fed = True
        lx, ly = self.level_accel
        inn = est.update_imu(imu.t_s, lx, ly, imu.gz, phase=imu.phase)
        self.innovation = inn
        self.est = estimate(est.state, inn)
        self.fault_events = [
            FaultEvent(
                source="live",
                wall_s=0.0,
                channel=channel(e.channel),
                state="fault" if e.kind == "fault" else "clear",
                t_s=e.t_s,
                level=round(e.level, 2),
                causes=e.causes,
                test="change" if e.test == "change" else "innovation",
            )
            for e in self._fault_events(est, inn)
        ]

    def _fault_events(self, est: Estimator, inn: Innovation) -> list[ModelFault]:
        events = self.faults.consume(inn)
        if est.disturbances:
            i = est.names.index(DISTURBANCE_NAMES[0])
            events += self.changes.consume(inn.t_s, est.x[i : i + 3].tolist())
        return events


def channel(name: str) -> Literal["accel_x", "accel_y", "gyro_z"]:
    """A fault's channel as the stream spells it (``model.estimator.CHANNELS``)."""
    for c in ("accel_x", "accel_y", "gyro_z"):
        if name == c:
            return c
    raise ValueError(f"no channel {name!r}")


def estimate(e: Estimate, inn: Innovation) -> Est:
    """The ``est`` part of a ``sample`` message (``app.stream.Est``), to a micro-unit (1 um/s,
    1 urad): the encoding's cost is in the digits (a float's 17 took 49 us a sample, 20 after)."""

    def r(x: float) -> float:
        return round(float(x), 6)

    return Est(
        speed_m_s=r(e.speed_m_s),
        speed_std_m_s=r(e.speed_std_m_s),
        u_m_s=r(e.u_m_s),
        u_std_m_s=r(e.u_std_m_s),
        v_m_s=r(e.v_m_s),
        v_std_m_s=r(e.v_std_m_s),
        r_rad_s=r(e.r_rad_s),
        r_std_rad_s=r(e.r_std_rad_s),
        heading_rad=r(e.psi_rad),
        heading_std_rad=r(e.psi_std_rad),
        x_m=r(e.x_m),
        x_std_m=r(e.x_std_m),
        y_m=r(e.y_m),
        y_std_m=r(e.y_std_m),
        accel_bias_m_s2=[r(e.accel_bias_x_m_s2), r(e.accel_bias_y_m_s2)],
        accel_bias_std_m_s2=[r(e.accel_bias_x_std_m_s2), r(e.accel_bias_y_std_m_s2)],
        gyro_bias_z_rad_s=r(e.gyro_bias_z_rad_s),
        gyro_bias_z_std_rad_s=r(e.gyro_bias_z_std_rad_s),
        innovation=[r(v) for v in inn.value],
        innovation_std=[r(v) for v in inn.std],
        nis=round(float(inn.nis), 4),
    )


def prediction(p: Prediction) -> Pred:
    """The ``pred`` part of a ``sample`` message (``app.stream.Pred``)."""
    g = p.__getitem__
    return Pred(
        accel_m_s2=p.accel_m_s2,
        gyro_rad_s=p.gyro_rad_s,
        thrust_N=g("X_N"),
        speed_m_s=p.speed_m_s,
        u_m_s=g("u_m_s"),
        v_m_s=g("v_m_s"),
        r_rad_s=g("r_rad_s"),
        x_m=g("x_m"),
        y_m=g("y_m"),
        heading_rad=g("psi_rad"),
        phase=g("phase"),
        quasi_static_accel_m_s2=g("quasi_static_accel_m_s2"),
        fins_deg=[
            g(n) / DEG
            for n in ("theta_l1_rad", "theta_l2_rad", "theta_l3_rad", "theta_r1_rad", "theta_r2_rad", "theta_r3_rad")
        ],
        fin_force_N=[[g("Fx_left_N"), g("Fy_left_N")], [g("Fx_right_N"), g("Fy_right_N")]],
    )
