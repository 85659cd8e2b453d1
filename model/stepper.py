"""The live model: advance to the robot's clock, phase-aligned with the gait it reports.

The robot runs the gait itself and reports, in every ``$IMU`` line, its time and the gait's
phase; an acked ``$GAIT`` says at which robot time the new gait begins (the next cycle
boundary). :class:`Stepper` follows exactly that: :meth:`Stepper.schedule` queues a motion
(a :class:`model.params.Gait`, or a :class:`Hold` of still fins) at a robot time, and
:meth:`Stepper.advance` integrates to the next robot time, switching motions at their
times, and re-aligns its phase to the one the robot reported if they drift apart.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from model import _layout as L
from model.backend import Backend, kernels
from model.pack import one, pack_elements, pack_gait, pack_hold, pack_params
from model.params import FishParams, Gait
from model.servos import check_gait, check_pose
from model.simulate import State, new_accumulator


@dataclass(frozen=True)
class Hold:
    """Fins held still at six joint angles (L1 L2 L3 R1 R2 R3, radians)."""

    joint_angles_rad: tuple[float, ...] = (0.0,) * 6  # six: L1 L2 L3 R1 R2 R3

    @classmethod
    def neutral(cls) -> Hold:
        """The neutral pose, feathered: fins straight out, plates level (edge-on to the flow)."""
        return cls()


Motion = Gait | Hold

PHASE_TOLERANCE = 0.0015  # cycle fraction; the robot reports whole per mille


class Prediction:
    """One predicted sample: every channel of ``model._layout.OUT_NAMES`` by name."""

    __slots__ = ("row",)

    def __init__(self, row: np.ndarray) -> None:
        self.row = row

    def __getitem__(self, name: str) -> float:
        return float(self.row[L.OUT[name]])

    @property
    def accel_m_s2(self) -> tuple[float, float, float]:
        i = L.OUT["imu_ax_m_s2"]
        return float(self.row[i]), float(self.row[i + 1]), float(self.row[i + 2])

    @property
    def gyro_rad_s(self) -> tuple[float, float, float]:
        i = L.OUT["imu_gx_rad_s"]
        return float(self.row[i]), float(self.row[i + 1]), float(self.row[i + 2])

    @property
    def speed_m_s(self) -> float:
        return math.hypot(self.row[L.OUT["u_m_s"]], self.row[L.OUT["v_m_s"]])

    def as_dict(self) -> dict[str, float]:
        return {name: float(x) for name, x in zip(L.OUT_NAMES, self.row, strict=True)}


class Stepper:
    """A single fish advanced in robot time. Not thread-safe: one owner calls it."""

    def __init__(
        self,
        params: FishParams | None = None,
        *,
        backend: Backend | None = None,
        t_s: float = 0.0,
        state: State | None = None,
    ) -> None:
        self._K = kernels(backend)
        self._backend = self._K.BACKEND
        self._lane = 0 if self._backend == "numba" else Ellipsis
        self._set_params(params or FishParams())
        self._motion: Motion = Hold.neutral()
        self._G = one(pack_hold(self._motion.joint_angles_rad), self._backend)
        self._pending: list[tuple[float, int, Motion]] = []
        self._serial = 0
        self.reset(t_s, state)

    # --- configuration ------------------------------------------------------------------
    def _set_params(self, params: FishParams) -> None:
        self.params = params
        self._P = one(pack_params(params), self._backend)
        self._E = one(pack_elements(params), self._backend)
        self._method = L.METHODS[params.numerics.method]
        self._dt = params.numerics.dt_s

    def set_params(self, params: FishParams) -> None:
        """Change the model (variant or values) and keep the state and the motion."""
        self._set_params(params)

    def reset(self, t_s: float = 0.0, state: State | None = None) -> None:
        """Start again at rest (or at ``state``) at robot time ``t_s``; keep the motion."""
        self.t_s = float(t_s)
        self._y = (state or State()).as_array()
        self.phase = 0.0
        self._acc = one(new_accumulator(1)[0], self._backend)
        self.resyncs = 0

    @property
    def motion(self) -> Motion:
        return self._motion

    @property
    def upcoming(self) -> list[tuple[float, Motion]]:
        """Motions scheduled but not begun, with their robot times."""
        return [(t, m) for t, _, m in self._pending]

    @property
    def state(self) -> State:
        return State(*map(float, self._y))

    def schedule(self, motion: Motion, t_effective_s: float) -> None:
        """The robot commands ``motion`` at robot time ``t_effective_s``; the fins begin it
        ``servos.lag_s`` later (now, if that has passed).

        A gait begins at phase 0 then: the robot starts a new gait on a cycle boundary.
        """
        if isinstance(motion, Gait):
            check_gait(motion, self.params.servos)
        else:
            check_pose(motion.joint_angles_rad, self.params.servos)
        self._serial += 1
        t_fins = float(t_effective_s) + self.params.servos.lag_s
        bisect.insort(self._pending, (t_fins, self._serial, motion))
        if t_fins <= self.t_s:
            self._apply_due(self.t_s)

    def _apply_due(self, t: float) -> None:
        while self._pending and self._pending[0][0] <= t + 1e-12:
            _, _, motion = self._pending.pop(0)
            self._motion = motion
            self._G = one(
                pack_gait(motion) if isinstance(motion, Gait) else pack_hold(motion.joint_angles_rad), self._backend
            )
            self.phase = 0.0

    # --- stepping -----------------------------------------------------------------------
    def advance(self, t_s: float, phase: float | None = None) -> Prediction:
        """Integrate to robot time ``t_s`` and return the prediction there.

        ``phase`` is the gait phase the robot reported at ``t_s`` (a cycle fraction, or None
        when it runs no gait); the fins run ``servos.lag_s`` behind it. When they run that gait
        and the model's phase differs from the robot's by more than PHASE_TOLERANCE, the model
        takes the robot's. A robot clock that runs backwards (a reboot) restarts the model at rest.
        """
        t_s = float(t_s)
        if t_s < self.t_s - 1e-9:
            self.reset(t_s)
        while self._pending and self._pending[0][0] <= t_s:
            t_switch = self._pending[0][0]
            self._integrate(t_switch)
            self._apply_due(t_switch)
        self._integrate(t_s)
        if phase is not None and isinstance(self._motion, Gait) and not self._pending:
            fins_phase = (float(phase) - self.params.servos.lag_s * self._motion.freq_hz) % 1.0
            diff = (self.phase - fins_phase + 0.5) % 1.0 - 0.5
            if abs(diff) > PHASE_TOLERANCE:
                self.phase = fins_phase
                self.resyncs += 1
        return self.predict()

    def _integrate(self, t_end: float) -> None:
        duration = t_end - self.t_s
        if duration <= 0.0:
            return
        n = max(1, int(math.ceil(duration / self._dt - 1e-9)))
        y = self._y
        out = self._K.advance_one(
            self._P,
            self._G,
            self._E,
            self._method,
            self._lane,
            self.phase,
            duration,
            n,
            y[0],
            y[1],
            y[2],
            y[3],
            y[4],
            y[5],
            self._acc,
        )
        self.phase = float(out[0])
        y[:] = [float(c) for c in out[1:]]
        self.t_s = t_end

    def predict(self) -> Prediction:
        """The prediction at the current time, without advancing."""
        cols = self._K.sample(self._P, self._G, self._E, self._lane, self.t_s, self.phase, *map(float, self._y))
        row = np.array([float(c) for c in cols])
        return Prediction(row)
