"""Trajectories: one fish (:func:`simulate`) or many at once (:func:`simulate_batch`).

Both integrate eqs 2-4 and 8-9 with the fins' blade-element forces, in fixed steps of
``Numerics.dt_s`` (or, when sampled every ``sample_dt_s``, the longest step up to it that
divides the interval) that are split exactly at the stroke's phase boundaries (so that a step
never straddles the jump of the fin's angular velocity between a stroke and an idle). The
batch runs its members in blocks of SIMD lanes, a single run in registers, with the same
arithmetic, so member ``i`` of a batch equals ``simulate`` of its gait and parameters to the
last bit.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from model import _layout as L
from model.backend import Backend, kernels
from model.errors import ParameterError
from model.pack import block_counts, block_size, laned, pack_members, scratch, unlaned
from model.params import FishParams, Gait
from model.servos import check_gait


@dataclass(frozen=True)
class State:
    """Body velocities and pose (eqs 2-4, 8-9): surge, sway, yaw rate; X, Y, heading."""

    u_m_s: float = 0.0
    v_m_s: float = 0.0
    r_rad_s: float = 0.0
    x_m: float = 0.0
    y_m: float = 0.0
    psi_rad: float = 0.0

    def as_array(self) -> np.ndarray:
        return np.array(dataclasses.astuple(self), dtype=np.float64)


@dataclass(frozen=True)
class Summary:
    """What ``fintwin simulate --json`` prints, for one run."""

    mean_speed_m_s: float | None  # over the last complete fin-beat cycle (None: no cycle ended)
    final_speed_m_s: float
    peak_thrust_N: float  # max of X over every force evaluation at a step start
    peak_accel_m_s2: float  # max of du/dt at the same points
    final_x_m: float
    final_y_m: float
    final_heading_deg: float
    cycles: int
    duration_s: float
    variant: str
    flags: dict[str, bool]

    def to_dict(self) -> dict[str, object]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Trajectory:
    """Samples of every output channel (``names``) at ``t_s``, and the run's summary."""

    data: np.ndarray
    summary: Summary
    gait: Gait
    params: FishParams
    names: tuple[str, ...] = L.OUT_NAMES

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[:, L.OUT[name]]

    @property
    def final_state(self) -> State:
        last = self.data[-1]
        return State(*(float(last[L.OUT[n]]) for n in L.STATE_NAMES))


@dataclass(frozen=True)
class Batch:
    """A batch of runs: ``data[i]`` is member i's samples; ``trajectory(i)`` one of them."""

    data: np.ndarray
    summaries: tuple[Summary, ...]
    gaits: tuple[Gait, ...]
    params: tuple[FishParams, ...]

    def __len__(self) -> int:
        return int(self.data.shape[0])

    def trajectory(self, i: int) -> Trajectory:
        return Trajectory(self.data[i], self.summaries[i], self.gaits[i], self.params[i])

    def column(self, name: str) -> np.ndarray:
        return self.data[:, :, L.OUT[name]]


MIN_SAMPLE_DT_S = 1e-6  # as Numerics.dt_s: a sampled run steps no shorter than the shortest step


def _sampling(dt_s: float, sample_dt_s: float | None) -> tuple[int, float]:
    """Steps per sample and the step: ``dt_s`` when every step is sampled, else the longest
    step that is at most ``dt_s`` and divides ``sample_dt_s``, so that the samples fall exactly
    ``sample_dt_s`` apart (a 1 ms sample interval is sampled every 1 ms, not every 2.5 ms)."""
    if sample_dt_s is None:
        return 1, dt_s
    if not (math.isfinite(sample_dt_s) and sample_dt_s >= MIN_SAMPLE_DT_S):
        raise ParameterError("sample_dt_s", sample_dt_s, f"must be a number of seconds >= {MIN_SAMPLE_DT_S:g}")
    every = max(1, int(math.ceil(sample_dt_s / dt_s - 1e-9)))
    return every, sample_dt_s / every


def simulate(
    gait: Gait,
    params: FishParams | None = None,
    duration_s: float = 10.0,
    *,
    sample_dt_s: float | None = None,
    initial: State | None = None,
    initial_phase: float = 0.0,
    backend: Backend | None = None,
    progress: Callable[[float], None] | None = None,
) -> Trajectory:
    """Swim ``gait`` for ``duration_s`` from ``initial`` (at rest) and phase ``initial_phase``.

    Samples are taken every ``sample_dt_s`` (default: every step). ``progress``, if given, is
    called with the fraction done as the run goes.
    """
    batch = simulate_batch(
        [gait],
        [params or FishParams()],
        duration_s,
        sample_dt_s=sample_dt_s,
        initial=[initial or State()],
        initial_phase=[initial_phase],
        backend=backend,
        progress=progress,
    )
    return batch.trajectory(0)


def simulate_batch(
    gaits: Sequence[Gait] | Gait,
    params: Sequence[FishParams] | FishParams | None = None,
    duration_s: float = 10.0,
    *,
    sample_dt_s: float | None = None,
    initial: Sequence[State] | None = None,
    initial_phase: Sequence[float] | float = 0.0,
    backend: Backend | None = None,
    progress: Callable[[float], None] | None = None,
) -> Batch:
    """Many runs at once. ``gaits`` and ``params`` are sequences of one length (or one value,
    repeated); every member must share the numerical settings (dt, elements, method)."""
    gait_list = [gaits] if isinstance(gaits, Gait) else list(gaits)
    if params is None:
        params = FishParams()
    param_list = [params] if isinstance(params, FishParams) else list(params)
    size = max(len(gait_list), len(param_list))
    if len(gait_list) == 1:
        gait_list *= size
    if len(param_list) == 1:
        param_list *= size
    if len(gait_list) != size or len(param_list) != size or size == 0:
        raise ValueError(f"gaits ({len(gait_list)}) and params ({len(param_list)}) must have one length")
    numerics = param_list[0].numerics
    for p in param_list:
        if p.numerics != numerics:
            raise ParameterError("FishParams.numerics", p.numerics, "must be the same for every member of a batch")
    for g, p in zip(gait_list, param_list, strict=True):
        check_gait(g, p.servos)
    duration = _check_duration(duration_s)
    every, dt = _sampling(numerics.dt_s, sample_dt_s)
    n_steps = max(1, int(round(duration / dt)))
    n_steps = int(math.ceil(n_steps / every)) * every
    phases = start_phases(gait_list, param_list, initial_phase)
    states = np.array([s.as_array() for s in (initial or [State()] * size)], dtype=np.float64)
    if states.shape != (size, L.N_STATE):
        raise ValueError("initial must hold one State per member")

    P, G, E = pack_members(gait_list, param_list)
    method = L.METHODS[numerics.method]
    n_samples = n_steps // every
    out = np.empty((size, n_samples + 1, L.N_OUT))  # the kernels write every sample of every member
    acc = new_accumulator(size)
    if progress is None:  # in one go, straight into the result (a copy of it would double the memory)
        run(backend, P, G, E, method, states, phases, 0.0, dt, n_steps, every, out, acc)
    else:  # in a hundred chunks, saying how far it got after each
        chunk = max(1, -(-n_samples // 100))
        done = 0
        while done < n_samples:
            m = min(chunk, n_samples - done)
            buf = np.empty((size, m + 1, L.N_OUT))
            run(backend, P, G, E, method, states, phases, done * every * dt, dt, m * every, every, buf, acc)
            out[:, done : done + m + 1] = buf
            done += m
            progress(done / n_samples)
    summaries = tuple(summarize(out[i], acc[i], param_list[i], n_steps * dt) for i in range(size))
    return Batch(out, summaries, tuple(gait_list), tuple(param_list))


def start_phases(
    gaits: Sequence[Gait], params: Sequence[FishParams], initial_phase: Sequence[float] | float
) -> np.ndarray:
    """Each member's phase at t = 0, with its servos' lag: a gait that begins at t = 0
    (``initial_phase`` 0) starts ``lag_s`` later, its fins held at the gait's first pose until
    then (a negative phase); a gait already running (``initial_phase`` > 0) runs ``lag_s``
    behind."""
    given = np.broadcast_to(np.asarray(initial_phase, dtype=np.float64), (len(gaits),)) % 1.0
    lag = np.array([p.servos.lag_s * g.freq_hz for g, p in zip(gaits, params, strict=True)])
    return np.where(given == 0.0, -lag, (given - lag) % 1.0)


def _check_duration(duration_s: float) -> float:
    try:
        d = float(duration_s)
    except (TypeError, ValueError):
        raise ParameterError("duration_s", duration_s, "must be a number of seconds") from None
    if not math.isfinite(d) or d <= 0 or d > 24 * 3600:
        raise ParameterError("duration_s", duration_s, "must be > 0 and at most a day")
    return d


def new_accumulator(size: int) -> np.ndarray:
    acc = np.zeros((size, L.N_SUM))
    acc[:, L.SUM_PEAK_THRUST] = -np.inf
    acc[:, L.SUM_PEAK_ACCEL] = -np.inf
    acc[:, L.SUM_LAST_MEAN] = np.nan
    return acc


def run(
    backend: Backend | None,
    P: np.ndarray,
    G: np.ndarray,
    E: np.ndarray,
    method: int,
    states: np.ndarray,
    phases: np.ndarray,
    t0: float,
    dt: float,
    n_steps: int,
    every: int,
    out: np.ndarray,
    acc: np.ndarray,
) -> None:
    """Fill ``out`` (members, samples, channels) from time ``t0``; update ``states``,
    ``phases`` and ``acc`` in place. ``P``, ``G``, ``E``, ``acc``: one row per member."""
    K = kernels(backend)
    size = P.shape[0]
    if K.BACKEND == "numba":
        per = block_size(size)
        acc_l = laned(acc, "numba", per)
        K.run_batch(
            laned(P, "numba", per),
            laned(G, "numba", per),
            laned(E, "numba", per),
            method,
            block_counts(size, per),
            per,
            states,
            phases,
            t0,
            dt,
            n_steps,
            every,
            out,
            acc_l,
        )
        acc[:] = unlaned(acc_l, "numba", size, per)
        return
    acc_l = laned(acc, "numpy")
    K.run_block(
        laned(P, "numpy"),
        laned(G, "numpy"),
        laned(E, "numpy"),
        method,
        size,
        scratch("numpy", size),
        acc_l,
        states,
        phases,
        0,
        t0,
        dt,
        n_steps,
        every,
        out,
    )
    acc[:] = acc_l.T


def summarize(data: np.ndarray, acc: np.ndarray, params: FishParams, duration_s: float) -> Summary:
    last = data[-1]
    mean = acc[L.SUM_LAST_MEAN]
    return Summary(
        mean_speed_m_s=None if not math.isfinite(mean) else float(mean),
        final_speed_m_s=float(math.hypot(last[L.OUT["u_m_s"]], last[L.OUT["v_m_s"]])),
        peak_thrust_N=float(max(acc[L.SUM_PEAK_THRUST], data[:, L.OUT["X_N"]].max())),
        peak_accel_m_s2=float(max(acc[L.SUM_PEAK_ACCEL], data[:, L.OUT["du_dt_m_s2"]].max())),
        final_x_m=float(last[L.OUT["x_m"]]),
        final_y_m=float(last[L.OUT["y_m"]]),
        final_heading_deg=float(math.degrees(last[L.OUT["psi_rad"]])),
        cycles=int(acc[L.SUM_CYCLES]),
        duration_s=float(duration_s),
        variant=params.variant_name,
        flags=params.options.flags(),
    )
