"""A recorded schedule of commands, replayed through the model for many parameter sets at once.

Calibration asks the same question many times: what would the IMU have read, at the times the
robot sampled it, had the fish been this model? :func:`predict` answers it for a batch of
parameter sets in one compiled call (in parallel over the members), following the robot's
commands exactly as the live :class:`model.stepper.Stepper` does: each motion begins when the
robot said it would (a gait at its cycle boundary, at phase 0), and the fins follow it
``servos.lag_s`` later. The numpy backend runs the stepper itself, member by member.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from model import _layout as L
from model.backend import Backend, kernels
from model.errors import ParameterError
from model.pack import laned, pack_elements, pack_gait, pack_hold, pack_params
from model.params import FishParams, Gait
from model.simulate import State, new_accumulator
from model.stepper import Hold, Motion, Stepper

CHANNELS = ("accel_x_m_s2", "accel_y_m_s2", "yaw_rate_rad_s", "speed_m_s")
BEFORE_ANY = -1e300


@dataclass(frozen=True)
class Schedule:
    """Motions with the robot time each was commanded to begin, in order."""

    times_s: tuple[float, ...]
    motions: tuple[Motion, ...]

    def __post_init__(self) -> None:
        if len(self.times_s) != len(self.motions):
            raise ValueError("a schedule needs one time per motion")
        if any(b < a for a, b in zip(self.times_s, self.times_s[1:], strict=False)):
            raise ValueError("a schedule's times must be in order")

    @property
    def gaits(self) -> list[Gait]:
        return [m for m in self.motions if isinstance(m, Gait)]


def predict(
    params: Sequence[FishParams],
    schedule: Schedule,
    times_s: np.ndarray,
    initial: State | Sequence[State] | None = None,
    backend: Backend | None = None,
) -> np.ndarray:
    """(members, samples, 4): forward and lateral acceleration (m/s^2), yaw rate (rad/s) and
    speed (m/s) at each of ``times_s`` (robot time, increasing), for each parameter set. The
    fish starts at ``initial`` (at rest; or one state per member) at the first sample, the fins
    held neutral until the schedule says otherwise."""
    members = list(params)
    if initial is None or isinstance(initial, State):
        initials = [initial or State()] * len(members)
    else:
        initials = list(initial)
        if len(initials) != len(members):
            raise ValueError("predict needs one initial state per member, or one for all")
    times = np.ascontiguousarray(times_s, dtype=np.float64)
    if len(times) == 0:
        return np.zeros((len(members), 0, 4))
    numerics = members[0].numerics
    if any(p.numerics != numerics for p in members):
        raise ParameterError("FishParams.numerics", None, "must be the same for every member of a batch")
    K = kernels(backend)
    if K.BACKEND != "numba":
        return np.stack([_predict_stepping(p, schedule, times, s0) for p, s0 in zip(members, initials, strict=True)])
    P = laned(np.array([pack_params(p) for p in members]), "numba", 1)  # one member to a block
    G = laned(
        np.array(
            [pack_hold(Hold.neutral().joint_angles_rad)]
            + [pack_gait(m) if isinstance(m, Gait) else pack_hold(m.joint_angles_rad) for m in schedule.motions]
        ),
        "numba",
        1,
    )
    t_switch = np.array([BEFORE_ANY, *schedule.times_s], dtype=np.float64)
    E = laned(np.array([pack_elements(p) for p in members]), "numba", 1)
    state = np.array([s0.as_array() for s0 in initials], dtype=np.float64).reshape(len(members), 6)
    out = np.zeros((len(members), len(times), 4))
    acc = laned(new_accumulator(len(members)), "numba", 1)
    K.run_schedule(P, G, E, L.METHODS[numerics.method], t_switch, times, state, numerics.dt_s, out, acc)
    return out


def _predict_stepping(params: FishParams, schedule: Schedule, times: np.ndarray, initial: State | None) -> np.ndarray:
    st = Stepper(params, t_s=float(times[0]), state=initial)
    for t, m in zip(schedule.times_s, schedule.motions, strict=True):
        st.schedule(m, t)
    out = np.zeros((len(times), 4))
    for i, t in enumerate(times):
        p = st.advance(float(t))
        out[i] = (p["imu_ax_m_s2"], p["imu_ay_m_s2"], p["imu_gz_rad_s"], p.speed_m_s)
    return out
