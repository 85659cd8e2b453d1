"""The gait lab's question: how well does a gait swim, once it has settled?

:func:`evaluate` swims a batch of gaits (each with its own parameters, if wanted) from rest
until each reaches its periodic steady state, all at once in the compiled lanes
(``model._kernels_drivers.run_steady``), and returns the metrics of docs/gait-lab.md:

- the means over the last cycle of speed (m/s and body lengths per second), yaw rate and the
  hydrodynamic power the fins put into the water (``P_fins_W``, docs/model.md "Power"),
  extrapolated to the limit of the cycle-to-cycle sequence (Aitken's delta-squared);
- the turning radius V / |r| and the cost of transport P / (m g V) (m the body's mass);
- the sweep servo's peak speed with the stroke profile, and the share of the servos' speed
  and travel the gait uses, feasible or not (``model.servos.check_gait``, and why not);
- whether the steady state was reached (the cycle mean speed is within ``Steady.tol`` of its
  limit, as its last two changes from cycle to cycle tell) and when, in simulated seconds.

A run stops as soon as it is steady; it never simulates a fixed long time.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from model import _layout as L
from model._typing import BoolArray, FloatArray
from model.backend import Backend, kernels
from model.body import body_constants
from model.errors import ParameterError
from model.pack import _threads, laned, pack_members, scratch
from model.params import DEG, FishParams, Gait, Servo
from model.servos import check_gait, gait_servo_ranges_deg
from model.simulate import new_accumulator, start_phases


@dataclass(frozen=True)
class Metric:
    name: str
    unit: str
    text: str


METRICS: tuple[Metric, ...] = (
    Metric("speed_m_s", "m/s", "mean speed over a cycle at steady state"),
    Metric("speed_bl_s", "BL/s", "the same in body lengths per second"),
    Metric("yaw_rate_rad_s", "rad/s", "mean yaw rate (positive: turning left)"),
    Metric("turn_radius_m", "m", "speed over |yaw rate| (infinite when swimming straight)"),
    Metric("power_W", "W", "mean hydrodynamic power the fins put into the water"),
    Metric("cost_of_transport", "", "power over weight times speed, P / (m g V)"),
    Metric("peak_servo_speed_dps", "deg/s", "the sweep servos' peak speed with the stroke profile"),
    Metric("servo_speed_used", "", "that speed over the servo's limit (above 1: too fast)"),
    Metric("servo_travel_used", "", "the largest share of a servo's travel a cycle sweeps (above 1: past a limit)"),
    Metric("steady_after_s", "s", "simulated time until the cycle mean speed settled"),
    Metric("cycles", "", "cycles simulated"),
)
METRIC_NAMES = tuple(m.name for m in METRICS)
# the metrics a user can sort or optimise by (the rest describe how the run went)
OBJECTIVE_METRICS = ("speed_m_s", "speed_bl_s", "yaw_rate_rad_s", "turn_radius_m", "power_W", "cost_of_transport")


@dataclass(frozen=True)
class Steady:
    """When a run counts as settled, and how long it may try."""

    tol: float = 1e-3  # relative distance of the cycle mean speed from its limit
    min_cycles: int = 3  # at least this many cycles (the start-up transient)
    max_cycles: int = 60  # give up after this many (the row says steady = False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tol) and 0 < self.tol < 0.5):
            raise ParameterError("Steady.tol", self.tol, "must be in (0, 0.5)")
        if not 2 <= self.min_cycles <= self.max_cycles <= 1000:
            raise ParameterError("Steady.max_cycles", self.max_cycles, "must be >= min_cycles >= 2 and <= 1000")


@dataclass(frozen=True)
class Table:
    """One row per gait: every metric as an array, ``steady`` and ``feasible`` as booleans,
    ``why`` the reason a gait is infeasible (None when it is feasible)."""

    columns: dict[str, np.ndarray]
    steady: np.ndarray
    feasible: np.ndarray
    why: tuple[str | None, ...]
    elapsed_s: float = 0.0
    extra: dict[str, object] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.why)

    def row(self, i: int) -> dict[str, object]:
        """Row ``i`` as plain values (NaN and infinity as None, for JSON)."""
        out: dict[str, object] = {name: _plain(self.columns[name][i]) for name in METRIC_NAMES}
        out.update(steady=bool(self.steady[i]), feasible=bool(self.feasible[i]), why=self.why[i])
        return out


def _plain(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def servo_use(gait: Gait, params: FishParams) -> tuple[float, float, float]:
    """(peak sweep-servo speed in deg/s with the stroke profile, that over the servo's limit,
    the largest share of any servo's travel the cycle sweeps; 1 plus the excess past a limit)."""
    profile = math.pi / 2 if params.options.smooth_stroke else 1.0
    sweep = abs(gait.gamma1_rad - gait.gamma0_rad) / DEG
    peak = max(
        sweep * scale * gait.freq_hz / frac * profile
        for scale in (gait.scale_left, gait.scale_right)
        for frac in (gait.tr_pwr, gait.tr_rec)
    )
    limit = min(params.servos.left[1].max_speed_deg_s, params.servos.right[1].max_speed_deg_s)
    travel = 0.0
    for (lo, hi), servo in zip(gait_servo_ranges_deg(gait).values(), _servos_in_range_order(params), strict=True):
        span = servo.max_deg - servo.min_deg
        if span > 0:
            travel = max(travel, (hi - lo) / span)
            if lo < servo.min_deg - 1e-9 or hi > servo.max_deg + 1e-9:
                travel = max(travel, 1.0 + max(servo.min_deg - lo, hi - servo.max_deg) / span)
    return peak, peak / limit if limit > 0 else math.inf, travel


def _servos_in_range_order(params: FishParams) -> tuple[Servo, ...]:
    s = params.servos
    return (s.left[0], s.left[1], s.left[2], s.right[0], s.right[1], s.right[2])


def feasibility(gait: Gait, params: FishParams) -> str | None:
    """None when the servos can run ``gait``, else the reason (``check_gait``'s)."""
    try:
        check_gait(gait, params.servos)
    except ParameterError as e:
        return str(e)
    return None


def cycle_steps(gaits: Sequence[Gait], dt_s: float) -> FloatArray:
    """Each gait's step: the longest that is at most ``dt_s`` and fits its cycle a whole number
    of times. Every cycle is then swum in the same steps, so the cycle map the steady state is
    judged on is the same map from cycle to cycle; with one step for all, the steps fall
    differently in each cycle and the cycle means jitter by the step's error (at 2.5 ms, 3 of
    128 gaits of 0.5-2 Hz never looked steady within 60 cycles: tests/test_gait_lab.py,
    ``test_every_cycle_is_swum_in_the_same_steps_so_a_coarse_step_still_settles``)."""
    period: FloatArray = np.array([1.0 / g.freq_hz for g in gaits])
    return period / np.ceil(period / dt_s - 1e-9)


def evaluate(
    gaits: Sequence[Gait],
    params: Sequence[FishParams] | FishParams | None = None,
    steady: Steady | None = None,
    *,
    backend: Backend | None = None,
    initial: np.ndarray | None = None,
) -> Table:
    """Every gait (with its parameters) to its periodic steady state; see the module's text.

    Gaits the servos cannot run are swum all the same (the model does not know the limits)
    and marked infeasible, with the reason. ``initial`` (members, 3): u, v, r to start from
    instead of rest. ``extra["edge"]`` holds each member's (u, v, r) at its last cycle's end.
    """
    import time

    t0 = time.perf_counter()
    steady = steady or Steady()
    gait_list = list(gaits)
    size = len(gait_list)
    if size == 0:
        raise ParameterError("gaits", [], "must hold at least one gait")
    if params is None:
        params = FishParams()
    param_list = [params] * size if isinstance(params, FishParams) else list(params)
    if len(param_list) != size:
        raise ParameterError("params", len(param_list), f"must hold one set per gait ({size})")
    numerics = param_list[0].numerics
    if any(p.numerics != numerics for p in param_list):
        raise ParameterError("FishParams.numerics", None, "must be the same for every member of a batch")

    P, G, E = pack_members(gait_list, param_list)
    phases = start_phases(gait_list, param_list, 0.0)
    state = np.zeros((size, L.N_STATE))
    if initial is not None:
        state[:, :3] = np.asarray(initial, dtype=np.float64).reshape(size, 3)
    out = np.full((size, 11), np.nan)
    acc = new_accumulator(size)
    dt = cycle_steps(gait_list, numerics.dt_s)
    limit = np.array(
        [
            math.ceil((steady.max_cycles / g.freq_hz + p.servos.lag_s) / h) + 1
            for g, p, h in zip(gait_list, param_list, dt, strict=True)
        ],
        dtype=np.float64,
    )
    method = L.METHODS[numerics.method]
    K = kernels(backend)
    if K.BACKEND == "numba":
        chunks = max(1, min(4 * _threads(), -(-size // L.LANES)))
        K.run_steady(P, G, E, method, chunks, state, phases, limit, dt, steady.tol, float(steady.min_cycles), out, acc)
    else:
        K.run_steady_block(
            laned(P, "numpy"),
            laned(G, "numpy"),
            laned(E, "numpy"),
            method,
            size,
            scratch("numpy", size),
            laned(acc, "numpy"),
            state,
            phases,
            limit,
            dt,
            steady.tol,
            float(steady.min_cycles),
            out,
        )

    speed, _, yaw, power = out[:, 0], out[:, 1], out[:, 2], out[:, 3]
    lengths = np.array([p.body.length_m for p in param_list])
    weight: dict[int, float] = {}  # by identity, as pack_members
    for p in param_list:
        if id(p) not in weight:
            weight[id(p)] = body_constants(p).mass_kg * p.fluid.gravity_m_s2
    weights = np.array([weight[id(p)] for p in param_list])
    with np.errstate(divide="ignore", invalid="ignore"):
        radius = np.where(np.abs(yaw) > 1e-9, speed / np.abs(yaw), np.inf)
        cot = np.where(speed > 1e-9, power / (weights * speed), np.inf)
    use = np.array([servo_use(g, p) for g, p in zip(gait_list, param_list, strict=True)])
    why = tuple(feasibility(g, p) for g, p in zip(gait_list, param_list, strict=True))
    columns = {
        "speed_m_s": speed,
        "speed_bl_s": speed / lengths,
        "yaw_rate_rad_s": yaw,
        "turn_radius_m": radius,
        "power_W": power,
        "cost_of_transport": cot,
        "peak_servo_speed_dps": use[:, 0],
        "servo_speed_used": use[:, 1],
        "servo_travel_used": use[:, 2],
        "steady_after_s": np.where(out[:, 4] > 0.5, out[:, 5], np.nan),
        "cycles": out[:, 6],
    }
    return Table(
        columns=columns,
        steady=out[:, 4] > 0.5,
        feasible=np.array([w is None for w in why]),
        why=why,
        elapsed_s=time.perf_counter() - t0,
        extra={"edge": out[:, 8:11]},
    )


# ------------------------------------------------------------------------------------------
# Axes, points and grids: the gait space (and the fin's design space) as a table of points
# ------------------------------------------------------------------------------------------
MAX_AXIS_POINTS = 256


@dataclass(frozen=True)
class Axis:
    """One axis of a sweep: a gait field in the user's units (``gamma1_deg``) or a dotted model
    parameter (``fin.pivot_to_tip_m``), ``n`` values from ``lo`` to ``hi``."""

    name: str
    lo: float
    hi: float
    n: int

    def __post_init__(self) -> None:
        if not is_gait_field(self.name):
            check_parameter_name(self.name)
        for which, v in (("lo", self.lo), ("hi", self.hi)):
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ParameterError(f"axis.{self.name}.{which}", v, "must be a finite number")
        if isinstance(self.n, bool) or not isinstance(self.n, int) or not 1 <= self.n <= MAX_AXIS_POINTS:
            raise ParameterError(
                f"axis.{self.name}.n", self.n, f"must be a whole number of points in 1..{MAX_AXIS_POINTS}"
            )
        if self.n > 1 and not self.lo < self.hi:
            raise ParameterError(
                f"axis.{self.name}",
                f"{self.lo}:{self.hi}",
                "must run from a lower to a higher value (an empty or reversed range)",
            )
        if self.n == 1 and self.lo != self.hi:
            raise ParameterError(f"axis.{self.name}.n", self.n, "must be at least 2 for a range")
        if is_gait_field(self.name):
            from model.params import GAIT_USER_FIELD

            f = GAIT_USER_FIELD[self.name]
            for which, v in (("lo", self.lo), ("hi", self.hi)):
                try:
                    f.check(v * f.factor)
                except ParameterError as exc:
                    raise ParameterError(f"axis.{self.name}.{which}", v, exc.allowed) from None

    @classmethod
    def parse(cls, text: str) -> Axis:
        """``NAME=LO:HI:N`` (the CLI's ``--vary``), or ``NAME=VALUE`` for a single value."""
        name, sep, rest = text.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ParameterError("axis", text, "must read NAME=LO:HI:N, e.g. freq_hz=0.5:2:16")
        parts = rest.split(":")
        try:
            if len(parts) == 1:
                v = float(parts[0])
                return cls(name, v, v, 1)
            if len(parts) != 3:
                raise ValueError
            lo, hi, n_text = float(parts[0]), float(parts[1]), parts[2]
            n = int(n_text)
        except ValueError:
            raise ParameterError(f"axis.{name}", rest, "must read LO:HI:N, e.g. 0.5:2:16") from None
        return cls(name, lo, hi, n)

    def values(self) -> np.ndarray:
        return np.linspace(self.lo, self.hi, self.n)


def is_gait_field(name: str) -> bool:
    from model.params import GAIT_USER_FIELD

    return name in GAIT_USER_FIELD


def check_parameter_name(name: str) -> None:
    """Refuse a name that is neither a gait field nor a numeric model parameter."""
    from model.params import GAIT_USER_FIELD

    if "." not in name:
        raise ParameterError(
            f"axis.{name}",
            None,
            f"is not a gait field ({', '.join(GAIT_USER_FIELD)}) nor a "
            "dotted model parameter such as fin.pivot_to_tip_m",
        )
    value = FishParams().value(name)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterError(f"axis.{name}", value, "is not a numeric model parameter")


@dataclass(frozen=True)
class Point:
    """One point of a sweep: its gait and parameters, or why they could not be built."""

    values: tuple[float, ...]
    gait: Gait | None
    params: FishParams | None
    why: str | None = None


def points(axes: Sequence[Axis], base_gait: Gait, base_params: FishParams) -> list[Point]:
    """Every combination of the axes' values (the last axis fastest), each with its gait (the
    base gait with the gait axes' values) and parameters (the base with the parameter axes')."""
    names = [a.name for a in axes]
    if len(set(names)) != len(names):
        raise ParameterError("axes", names, "must name each field once")
    grids = np.meshgrid(*[a.values() for a in axes], indexing="ij")
    flat = np.stack([g.reshape(-1) for g in grids], axis=1) if axes else np.zeros((1, 0))
    out = []
    for row in flat:
        values = tuple(float(v) for v in row)
        gait_kw = {n: v for n, v in zip(names, values, strict=True) if is_gait_field(n)}
        overrides: dict[str, dict[str, float]] = {}
        for n, v in zip(names, values, strict=True):
            if not is_gait_field(n):
                section, _, rest = n.partition(".")
                overrides.setdefault(section, {})[rest] = v
        try:
            gait = base_gait.with_user(**gait_kw) if gait_kw else base_gait
            params = base_params.with_overrides(_nested(overrides)) if overrides else base_params
        except ParameterError as exc:
            out.append(Point(values, None, None, str(exc)))
            continue
        out.append(Point(values, gait, params))
    return out


def _nested(overrides: dict[str, dict[str, float]]) -> dict[str, dict[str, object]]:
    """``{"fin": {"pivot_to_tip_m": 0.1}}`` as with_overrides takes it (one level deep: the
    parameters' sections hold plain fields)."""
    return {k: dict(v) for k, v in overrides.items()}


def evaluate_points(
    pts: Sequence[Point],
    steady: Steady | None = None,
    *,
    shape: tuple[int, ...] | None = None,
    warm: bool = True,
    backend: Backend | None = None,
    batch: int | None = None,
    progress: Callable[[int, int, int, int], None] | None = None,
) -> Table:
    """:func:`evaluate` for sweep points (those that could not be built get NaN metrics and
    their reason). With ``shape`` (a grid, the last axis fastest) and ``warm``, every fourth
    point along each axis swims from rest first and the rest start from their nearest such
    neighbour's steady state: they settle in a few cycles instead of from rest, and
    ``steady_after_s`` then counts from there (the grid's own points from rest).

    ``batch``: swim at most this many gaits at once (the same table: each gait swims on a lane
    of its own, whatever batch it is in), calling ``progress(seeds_done, seeds, rest_done,
    rest)`` before the first and after each batch."""
    import time

    t0 = time.perf_counter()
    steady = steady or Steady()
    size = len(pts)
    ok = [i for i, p in enumerate(pts) if p.gait is not None and p.params is not None]
    columns = {name: np.full(size, np.nan) for name in METRIC_NAMES}
    steady_col = np.zeros(size, dtype=bool)
    feasible = np.zeros(size, dtype=bool)
    why: list[str | None] = [p.why for p in pts]
    warm_start = np.zeros(size, dtype=bool)
    seeds: list[int] = ok
    rest: list[int] = []
    if ok and warm and shape is not None and int(np.prod(shape)) == size and size >= 64:
        index = np.array(np.unravel_index(np.arange(size), shape)).T  # (size, axes)
        coarse = np.all((index % WARM_STRIDE == 0) | (index == np.array(shape) - 1), axis=1)
        seeds = [i for i in ok if coarse[i]]
        rest = [i for i in ok if not coarse[i]]
    done = [0, 0]

    def tell() -> None:
        if progress is not None:
            progress(done[0], len(seeds), done[1], len(rest))

    def swim(which: int, idx: list[int], st: Steady, initial: np.ndarray | None = None) -> list[np.ndarray]:
        edges = []
        step = batch or max(len(idx), 1)
        for k in range(0, len(idx), step):
            part = idx[k : k + step]
            t = evaluate(
                [pts[i].gait for i in part],  # type: ignore[misc]
                [pts[i].params for i in part],  # type: ignore[misc]
                st,
                backend=backend,
                initial=None if initial is None else initial[k : k + step],
            )
            _put(columns, steady_col, feasible, why, part, t)
            edges.append(np.asarray(t.extra["edge"]))
            done[which] += len(part)
            tell()
        return edges

    tell()
    if seeds:
        edges = swim(0, seeds, steady)
        if rest and shape is not None:
            initial = _interpolate(np.concatenate(edges), seeds, rest, shape)
            swim(1, rest, dataclasses.replace(steady, min_cycles=2), initial)
            warm_start[rest] = True
    return Table(
        columns=columns,
        steady=steady_col,
        feasible=feasible,
        why=tuple(why),
        elapsed_s=time.perf_counter() - t0,
        extra={"warm": warm_start},
    )


WARM_STRIDE = 4


def _interpolate(edge: np.ndarray, seeds: list[int], rest: list[int], shape: tuple[int, ...]) -> np.ndarray:
    """The steady state (u, v, r) of every point in ``rest``, interpolated (multilinearly, in
    index space) from the seeds' on the coarse grid; the nearest seed's where a corner is
    missing (a point that could not be built)."""
    seed_index = np.array(np.unravel_index(np.array(seeds), shape)).T
    rest_index = np.array(np.unravel_index(np.array(rest), shape)).T
    knots = [np.unique(np.concatenate([np.arange(0, n, WARM_STRIDE), [n - 1]])) for n in shape]
    grid = np.full((*[len(k) for k in knots], 3), np.nan)
    where = tuple(np.searchsorted(k, seed_index[:, a]) for a, k in enumerate(knots))
    grid[where] = edge
    out = np.zeros((len(rest), 3))
    lo = [
        np.clip(np.searchsorted(k, rest_index[:, a], side="right") - 1, 0, max(len(k) - 2, 0))
        for a, k in enumerate(knots)
    ]
    frac = [
        np.where(
            len(k) > 1,
            (rest_index[:, a] - k[lo[a]]) / np.maximum(k[np.minimum(lo[a] + 1, len(k) - 1)] - k[lo[a]], 1),
            0.0,
        )
        for a, k in enumerate(knots)
    ]
    for corner in np.ndindex(*([2] * len(shape))):
        w = np.ones(len(rest))
        idx = []
        for a, c in enumerate(corner):
            w = w * (frac[a] if c else 1.0 - frac[a])
            idx.append(np.minimum(lo[a] + c, len(knots[a]) - 1))
        out += w[:, None] * grid[tuple(idx)]
    missing = ~np.isfinite(out).all(axis=1)
    if missing.any():
        nearest = np.argmin(((rest_index[missing][:, None, :] - seed_index[None, :, :]) ** 2).sum(axis=2), axis=1)
        out[missing] = edge[nearest]
    return np.nan_to_num(out)


def _put(
    columns: dict[str, FloatArray],
    steady_col: BoolArray,
    feasible: BoolArray,
    why: list[str | None],
    where: list[int],
    table: Table,
) -> None:
    for name in METRIC_NAMES:
        columns[name][where] = table.columns[name]
    steady_col[where] = table.steady
    feasible[where] = table.feasible
    for i, w in zip(where, table.why, strict=True):
        why[i] = w
