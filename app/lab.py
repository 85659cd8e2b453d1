"""The gait lab beside the live robot: maps of the gait space and the optimiser.

Both run the batch model (``model.lab``) with the twin's own model (its profile or variant)
in a worker process (``app.jobs``), so the stream never waits for them. The optimiser is
scipy's ``differential_evolution`` with ``vectorized=True``: each generation is one batch
through the compiled lanes. It searches within the servos' limits and the stroke fractions'
constraint (a gait outside them scores a penalty, never a metric), is deterministic for a
seed, and reports its gait beside the current gait and the best point of a coarse grid.
"""

from __future__ import annotations

import math
import time
import typing
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from app.jobs import compile_first
from model import FishParams, Gait, ParameterError
from model import lab as mlab
from model.lab import METRICS, Axis, Point, Steady, Table, evaluate, evaluate_points, points
from model.params import GAIT_USER_FIELD

MAX_MAP_SIDE = 64
MAX_GENERATIONS = 40  # the optimiser's differential evolution
# what the optimiser varies when it is not told (the rest: the base gait's)
DEFAULT_SEARCH = ("freq_hz", "gamma1_deg", "tr_pwr", "tr_rec")
LABELS = {
    "speed_m_s": "speed",
    "speed_bl_s": "speed",
    "yaw_rate_rad_s": "yaw rate",
    "turn_radius_m": "turn radius",
    "power_W": "fin power",
    "cost_of_transport": "cost of transport",
    "peak_servo_speed_dps": "peak servo speed",
    "servo_speed_used": "servo speed used",
    "servo_travel_used": "servo travel used",
    "steady_after_s": "steady after",
    "cycles": "cycles",
}


def metric_list() -> list[dict[str, str]]:
    """GET /api/lab/metrics: every metric a map carries, with its unit and meaning."""
    return [{"name": m.name, "label": LABELS.get(m.name, m.name), "unit": m.unit, "text": m.text} for m in METRICS]


def objective_list() -> list[dict[str, str | None]]:
    """GET /api/lab/metrics: every objective the optimiser takes, its label and its target's unit
    (None: it takes none)."""
    return [{"name": o, "label": OBJECTIVE_LABELS[o], "target": TARGET_UNITS.get(o)} for o in OBJECTIVES]


def _grid(values: np.ndarray, ny: int, nx: int) -> list[list[Any]]:
    """(ny * nx,) in row-major order (y slow) as rows of plain values (NaN and inf as None)."""
    grid = values.reshape(ny, nx)
    return [[_plain(v) for v in row] for row in grid]


def _plain(v: Any) -> Any:
    if isinstance(v, np.bool_ | bool):
        return bool(v)
    if v is None or isinstance(v, str):
        return v
    x = float(v)
    return x if math.isfinite(x) else None


def gait_map(
    x: dict[str, Any],
    y: dict[str, Any],
    base: dict[str, float],
    params: FishParams,
    model: dict[str, Any],
    progress: Callable[[Any], None] | None = None,
) -> dict[str, Any]:
    """A map over two gait fields (``{"field", "lo", "hi", "n"}`` each, y the rows), every
    other field from ``base`` (user units), with ``params``: each metric as rows [y][x],
    feasible, why and steady alike (a worker-process job)."""
    ax = Axis(str(x["field"]), float(x["lo"]), float(x["hi"]), int(x["n"]))
    ay = Axis(str(y["field"]), float(y["lo"]), float(y["hi"]), int(y["n"]))
    for a in (ax, ay):
        if a.name not in GAIT_USER_FIELD:
            raise ParameterError(f"axis.{a.name}", a.name, "must be a gait field")
    base_gait = Gait.from_degrees(**base)
    pts = points([ay, ax], base_gait, params)
    compile_first(("lab",), progress, done=0, of=len(pts), unit="gaits")  # its time limit starts after
    table = map_table(pts, (ay.n, ax.n), progress)
    return {
        "x": {"field": ax.name, "values": [float(v) for v in ax.values()]},
        "y": {"field": ay.name, "values": [float(v) for v in ay.values()]},
        "metrics": {name: _grid(table.columns[name], ay.n, ax.n) for name in table.columns},
        "feasible": _grid(table.feasible, ay.n, ax.n),
        "steady": _grid(table.steady, ay.n, ax.n),
        "why": [list(table.why[j * ax.n : (j + 1) * ax.n]) for j in range(ay.n)],
        "base": {"gait": base_gait.to_degrees()},
        "model": model,
        "elapsed_s": round(table.elapsed_s, 3),
        "points": len(pts),
    }


BATCH = 256  # gaits per batch of a map: enough to keep both cores' lanes busy
WARM_GAIN = 10.0  # a gait from rest takes about this many times a warm-started one's time (32x32: 7.4 / 0.64 ms)


def map_table(
    pts: Sequence[Point], shape: tuple[int, int], progress: Callable[[Any], None] | None = None, batch: int = BATCH
) -> Table:
    """``model.lab.evaluate_points(pts, shape=shape)`` in batches of ``batch`` gaits (the same
    table), reporting ``{"done": gaits swum, "of": all of them, "stage", "eta_s"}``: the
    warm-start grid's seeds from rest first, then the rest from their neighbours' steady
    states; the time left from the rest's own rate once known, else from the seeds' (a seed
    costs about ``WARM_GAIN`` warm gaits)."""
    size = len(pts)
    t0 = time.perf_counter()
    clock: dict[str, float | None] = {"rest_t0": None}

    def eta(seeds_done: int, seeds: int, rest_done: int, rest: int) -> float | None:
        now = time.perf_counter()
        if rest_done and clock["rest_t0"] is not None:
            return (now - clock["rest_t0"]) / rest_done * (rest - rest_done)
        if seeds_done:
            per_seed = (now - t0) / seeds_done
            return per_seed * ((seeds - seeds_done) + (rest - rest_done) / WARM_GAIN)
        return None

    def report(seeds_done: int, seeds: int, rest_done: int, rest: int) -> None:
        if seeds_done == seeds and clock["rest_t0"] is None:
            clock["rest_t0"] = time.perf_counter()
        if progress is None:
            return
        unbuilt = size - seeds - rest  # the points that could not be built need no swim
        if seeds_done == 0 and rest_done == 0:
            stage = "starting"
        elif rest_done == 0:
            stage = "from rest: every fourth gait along each axis"
        else:
            stage = "the rest, from their neighbours' steady states"
        left = eta(seeds_done, seeds, rest_done, rest)
        progress(
            {
                "done": unbuilt + seeds_done + rest_done,
                "of": size,
                "unit": "gaits",
                "stage": stage,
                "eta_s": None if left is None else round(left, 1),
            }
        )

    return mlab.evaluate_points(pts, shape=shape, batch=batch, progress=report)


# ------------------------------------------------------------------------------------------
# The optimiser
# ------------------------------------------------------------------------------------------
# The optimiser's objectives: the one home of their names, labels and targets (the API's
# schema, GET /api/lab/metrics, the dashboard's select and the CLI's help are made from these).
ObjectiveName = Literal["max-speed", "min-cost-of-transport", "yaw-rate"]
OBJECTIVES: tuple[ObjectiveName, ...] = typing.get_args(ObjectiveName)
OBJECTIVE_LABELS: dict[ObjectiveName, str] = {
    "max-speed": "fastest",
    "min-cost-of-transport": "least cost of transport",
    "yaw-rate": "a yaw rate",
}
TARGET_UNITS: dict[ObjectiveName, str] = {"yaw-rate": "rad/s"}  # objectives that take a target, its unit
MAX_YAW_RATE = 5.0  # a yaw-rate target's bound, rad/s
PENALTY = 1e6


@dataclass(frozen=True)
class Objective:
    kind: str
    target: float | None = None

    @classmethod
    def parse(cls, text: str) -> Objective:
        """``max-speed``, ``min-cost-of-transport`` or ``yaw-rate=VALUE`` (rad/s)."""
        name, sep, value = text.partition("=")
        name = name.strip()
        if name not in OBJECTIVES:
            raise ParameterError("objective", text, f"must be one of {', '.join(OBJECTIVES)} (yaw-rate=VALUE, rad/s)")
        if name == "yaw-rate":
            try:
                target = float(value)
            except ValueError:
                raise ParameterError(
                    "objective", text, "must give the yaw rate to reach: yaw-rate=0.3 (rad/s)"
                ) from None
            if not math.isfinite(target) or abs(target) > MAX_YAW_RATE:
                raise ParameterError("objective", text, f"must give a yaw rate within +/- {MAX_YAW_RATE:g} rad/s")
            return cls(name, target)
        if sep:
            raise ParameterError("objective", text, f"{name} takes no value")
        return cls(name)

    def score(self, table: Table) -> np.ndarray:
        """Lower is better; infeasible or unsettled gaits get a penalty above any metric."""
        c = table.columns
        if self.kind == "max-speed":
            s = -c["speed_m_s"]
        elif self.kind == "min-cost-of-transport":
            s = np.where(c["speed_m_s"] > 1e-3, c["cost_of_transport"], np.inf)
        else:
            s = np.abs(c["yaw_rate_rad_s"] - (self.target or 0.0))
        s = np.where(np.isfinite(s), s, PENALTY)
        return np.where(
            table.feasible, s, PENALTY + c["servo_speed_used"].clip(0, 1e3) + c["servo_travel_used"].clip(0, 1e3)
        )

    def describe(self) -> str:
        return f"yaw-rate={self.target:g}" if self.kind == "yaw-rate" else self.kind


def search_space(
    fix: dict[str, float], within: dict[str, tuple[float, float]], base: Gait, params: FishParams
) -> tuple[list[str], list[tuple[float, float]], dict[str, float]]:
    """(fields searched, their bounds, fields pinned) in user units. Fields named in neither
    are pinned at the base gait's value, unless nothing was said (then DEFAULT_SEARCH moves)."""
    for name in (*fix, *within):
        if name not in GAIT_USER_FIELD:
            raise ParameterError(
                f"fix.{name}" if name in fix else f"within.{name}",
                name,
                f"is not a gait field ({', '.join(GAIT_USER_FIELD)})",
            )
    both = set(fix) & set(within)
    if both:
        raise ParameterError(f"within.{sorted(both)[0]}", sorted(both), "cannot be both fixed and searched")
    pinned = {**base.to_degrees(), **fix}
    names = list(within) or [n for n in DEFAULT_SEARCH if n not in fix]
    if not names:
        raise ParameterError("within", within, "leaves nothing to search: name a field to vary")
    bounds = []
    for name in names:
        f = GAIT_USER_FIELD[name]
        lo, hi = within.get(name, default_bounds(name, params))
        for which, v in (("lo", lo), ("hi", hi)):
            try:
                f.check(float(v) * f.factor)
            except ParameterError as exc:
                raise ParameterError(f"within.{name}", v, f"{which}: {exc.allowed}") from None
        if not lo < hi:
            raise ParameterError(f"within.{name}", [lo, hi], "must run from a lower to a higher value")
        bounds.append((float(lo), float(hi)))
        pinned.pop(name, None)
    for name, value in fix.items():
        f = GAIT_USER_FIELD[name]
        try:
            f.check(float(value) * f.factor)
        except ParameterError as exc:
            raise ParameterError(f"fix.{name}", value, exc.allowed) from None
    return names, bounds, pinned


def default_bounds(name: str, params: FishParams) -> tuple[float, float]:
    """The searched range of a field the user gave no range for: its servo's travel for the
    angles, the field's own range (away from an open end) for the rest."""
    s = params.servos
    angle_servo = {
        "gamma0_deg": s.left[1],
        "gamma1_deg": s.left[1],
        "beta_pwr_deg": s.left[2],
        "beta_rec_deg": s.left[2],
        "stroke_plane_deg": s.left[0],
    }
    if name in angle_servo:
        sv = angle_servo[name]
        lo, hi = sv.min_deg, sv.max_deg
        if name in ("gamma0_deg", "gamma1_deg"):
            lo = max(lo, -90.0)
            hi = min(hi, 90.0)
        return lo, hi
    if name == "freq_hz":
        return 0.2, 3.0
    if name in ("tr_pwr", "tr_rec"):
        return 0.1, 0.8
    f = GAIT_USER_FIELD[name]
    return f.lo, f.hi


def _points_for(xs: np.ndarray, names: Sequence[str], pinned: dict[str, float], params: FishParams) -> list[Point]:
    out = []
    for row in xs:
        values = {**pinned, **{n: float(v) for n, v in zip(names, row, strict=True)}}
        try:
            out.append(Point(tuple(float(v) for v in row), Gait.from_degrees(**values), params))
        except ParameterError as exc:
            out.append(Point(tuple(float(v) for v in row), None, None, str(exc)))
    return out


def _scores(objective: Objective, pts: list[Point], steady: Steady) -> tuple[np.ndarray, Table]:
    table = evaluate_points(pts, steady)
    s = objective.score(table)
    return np.where([p.gait is None for p in pts], 2 * PENALTY, s), table


def optimize(
    objective: str,
    fix: dict[str, float],
    within: dict[str, list[float]],
    base: dict[str, float],
    params: FishParams,
    seed: int,
    model: dict[str, Any],
    max_generations: int = MAX_GENERATIONS,
    grid_side: int = 8,
    progress: Callable[[Any], None] | None = None,
) -> dict[str, Any]:
    """The best gait for ``objective`` (a worker-process job; see the module's text)."""
    from scipy.optimize import differential_evolution

    compile_first(("lab",), progress, done=0, of=max_generations, unit="generations")  # the limit starts after
    t0 = time.perf_counter()
    obj = Objective.parse(objective)
    base_gait = Gait.from_degrees(**base)
    names, bounds, pinned = search_space(
        dict(fix), {k: (float(v[0]), float(v[1])) for k, v in within.items()}, base_gait, params
    )
    steady = Steady()
    evaluations = 0
    batches = 0  # the first: the initial population; then one per generation

    def report(done: int, stage: str) -> None:
        """``done`` generations of at most ``max_generations``; the time left at the rate of the
        batches so far (the initial population is one more; the search may settle sooner)."""
        if progress is not None:
            spent = time.perf_counter() - t_search
            left = spent / batches * (max_generations - done) if batches and done < max_generations else None
            progress(
                {
                    "done": done,
                    "of": max_generations,
                    "unit": "generations",
                    "stage": stage,
                    "evaluations": evaluations,
                    "eta_s": 0.0 if done >= max_generations else None if left is None else round(left, 1),
                }
            )

    def f(x: np.ndarray) -> np.ndarray:  # x: (dims, population), vectorized=True
        nonlocal evaluations, batches
        pts = _points_for(np.atleast_2d(x.T), names, pinned, params)
        evaluations += len(pts)
        s, _ = _scores(obj, pts, steady)
        batches += 1
        if batches <= max_generations + 1:
            report(batches - 1, "searching")
        return s

    t_search = time.perf_counter()
    report(0, "starting (the first search after an install compiles the model first)")

    result = differential_evolution(
        f,
        bounds,
        vectorized=True,
        updating="deferred",
        seed=seed,
        maxiter=max_generations,
        popsize=max(5, 40 // len(names)),
        tol=1e-3,
        polish=False,
        init="sobol",
    )
    # the coarse grid over the same space, with the same model
    side = 8 if len(names) <= 2 else 4 if len(names) <= 4 else 3
    axes = [Axis(n, lo, hi, side) for n, (lo, hi) in zip(names, bounds, strict=True)]
    grid = points(
        axes, Gait.from_degrees(**{**pinned, **{n: lo for n, (lo, _) in zip(names, bounds, strict=True)}}), params
    )
    report(max_generations, f"the grid and the polish (the search settled after {int(result.nit)} generations)")
    batches = max_generations + 2  # f's calls from here on are the polish's
    grid_scores, grid_table = _scores(obj, grid, steady)
    evaluations += len(grid)
    g = int(np.argmin(grid_scores))
    # polish: a compass search from the better of the two, every probe of a round one batch
    x = np.array(result.x, dtype=float) if result.fun <= grid_scores[g] else np.array(grid[g].values, dtype=float)
    fx = float(min(result.fun, grid_scores[g]))
    lo_b = np.array([b[0] for b in bounds])
    hi_b = np.array([b[1] for b in bounds])
    step = 0.05 * (hi_b - lo_b)
    for _ in range(8):
        probes = np.clip(np.concatenate([x + np.diag(step), x - np.diag(step)]), lo_b, hi_b)
        s_probe = f(probes.T)
        k = int(np.argmin(s_probe))
        if s_probe[k] < fx:
            x, fx = probes[k], float(s_probe[k])
        else:
            step = step / 2
    best = _points_for(np.atleast_2d(x), names, pinned, params)
    current = evaluate([base_gait], params, steady)
    best_table = evaluate([best[0].gait], params, steady) if best[0].gait is not None else None
    out: dict[str, Any] = {
        "objective": obj.describe(),
        "searched": {n: [lo, hi] for n, (lo, hi) in zip(names, bounds, strict=True)},
        "fixed": {k: v for k, v in pinned.items()},
        "gait": best[0].gait.to_degrees() if best[0].gait is not None else None,
        "metrics": best_table.row(0) if best_table is not None else None,
        "current": {"gait": base_gait.to_degrees(), "metrics": current.row(0)},
        "grid_best": {
            "gait": None if (gg := grid[g].gait) is None else gg.to_degrees(),
            "metrics": grid_table.row(g),
            "points": len(grid),
        },
        "evaluations": evaluations,
        "generations": int(result.nit),
        "seed": seed,
        "model": model,
        "elapsed_s": round(time.perf_counter() - t0, 3),
    }
    return out
