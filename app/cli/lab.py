"""``fintwin sweep`` and ``fintwin optimize``: the gait lab from the command line."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from app.cli.common import CliError, add_gait_options, explain, gait_from_args, overrides_from_args, params_from_args
from app.config import default_data_dir
from app.lab import OBJECTIVES
from app.lab import TARGET_UNITS as OBJECTIVE_UNITS
from app.profiles import ProfileError, Profiles
from model import FishParams, ParameterError
from model.lab import METRIC_NAMES
from model.params import BUILT_IN_VARIANTS, DEFAULT_VARIANT

SWEEP_HELP = (
    "the gait lab's metrics (docs/gait-lab.md) over gait fields and model parameters, at periodic "
    "steady state, as a CSV or Parquet table; on this machine or a Dask cluster"
)
OPTIMIZE_HELP = "the best gait for an objective within the servos' limits (differential evolution)"


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("sweep", help=SWEEP_HELP, description=SWEEP_HELP)
    p.add_argument(
        "--vary",
        action="append",
        default=[],
        metavar="NAME=LO:HI:N",
        required=True,
        help="an axis: a gait field in the CLI's units (freq_hz, gamma1_deg, ...) or a dotted model "
        "parameter (fin.pivot_to_tip_m); repeatable",
    )
    _model_options(p)
    add_gait_options(p)
    p.add_argument(
        "--metrics", default=None, metavar="A,B", help=f"columns to keep (default all: {', '.join(METRIC_NAMES)})"
    )
    p.add_argument("--out", type=Path, required=True, metavar="FILE", help="the table: FILE.csv or FILE.parquet")
    p.add_argument("--resume", action="store_true", help="continue an interrupted sweep into the same FILE")
    p.add_argument(
        "--engine",
        choices=("local", "dask"),
        default="local",
        help="local (every core of this machine, default) or dask (pip install 'fintwin[cluster]')",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="tcp://HOST:PORT",
        help="an existing Dask scheduler (default with --engine dask: a LocalCluster here)",
    )
    p.add_argument("--workers", type=int, default=None, metavar="N", help="LocalCluster workers (default: the cores)")
    p.add_argument(
        "--chunk-points",
        type=int,
        default=1024,
        metavar="N",
        help="points per chunk: the unit of work, of writing and of resuming (default 1024)",
    )
    p.add_argument("--cold", action="store_true", help="swim every point from rest (steady_after_s from rest)")
    p.add_argument("--yes", action="store_true", help="run a sweep of more than 50,000 points")
    p.add_argument("--json", action="store_true", help="print one JSON object when done (no progress bar)")
    p.set_defaults(run=run_sweep)

    o = sub.add_parser("optimize", help=OPTIMIZE_HELP, description=OPTIMIZE_HELP)
    o.add_argument(
        "--objective",
        required=True,
        metavar="KIND",
        help=", ".join(o + (f"=VALUE ({OBJECTIVE_UNITS[o]})" if o in OBJECTIVE_UNITS else "") for o in OBJECTIVES),
    )
    o.add_argument("--fix", action="append", default=[], metavar="FIELD=VALUE", help="pin a gait field (repeatable)")
    o.add_argument(
        "--within",
        action="append",
        default=[],
        metavar="FIELD=LO:HI",
        help="search a gait field in a range (repeatable; default: freq_hz, gamma1_deg, tr_pwr, tr_rec)",
    )
    _model_options(o)
    add_gait_options(o)
    o.add_argument("--seed", type=int, default=0, help="the search's seed: the same seed, the same answer (default 0)")
    o.add_argument("--json", action="store_true", help="print one JSON object")
    o.set_defaults(run=run_optimize)


def _model_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--variant",
        choices=BUILT_IN_VARIANTS,
        default=None,
        help=f"the paper's model, or every extension (default {DEFAULT_VARIANT})",
    )
    p.add_argument("--profile", default=None, metavar="NAME", help="a calibrated profile (fintwin profiles list)")
    p.add_argument(
        "--data", type=Path, default=None, metavar="DIR", help=f"the profiles' folder (default {default_data_dir()})"
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="change one model parameter (repeatable)",
    )


def model_from_args(args: argparse.Namespace) -> tuple[FishParams, str]:
    if args.profile is not None and args.variant is not None:
        raise CliError("--profile and --variant: give one")
    if args.profile is None:
        args.variant = args.variant or DEFAULT_VARIANT
        return params_from_args(args), args.variant
    try:
        base = Profiles(args.data or default_data_dir()).get(args.profile).params
    except ProfileError as exc:
        raise CliError(f"--profile {args.profile}: {exc}") from None
    args.variant = base.variant_name if base.variant_name in BUILT_IN_VARIANTS else DEFAULT_VARIANT
    if args.set:
        try:
            base = base.with_overrides(overrides_from_args(args))
        except ParameterError as exc:
            raise CliError(f"--set {exc.field}={exc.value}: {exc.allowed}") from None
    return base, f"profile {args.profile}"


class RateBar:
    """points done, the rate and the time left, on one line of a terminal's stderr."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled

    def __call__(self, done: int, total: int, elapsed: float) -> None:
        if not self.enabled:
            return
        frac = done / total if total else 1.0
        rate = done / elapsed if elapsed > 0 else 0.0
        left = (total - done) / rate if rate > 0 else float("nan")
        bar = "#" * int(frac * 25)
        eta = f"{left:,.0f} s left" if left == left else "…"
        sys.stderr.write(f"\rsweep [{bar:<25}] {frac:4.0%} {done:,}/{total:,} points, {rate:,.0f} points/s, {eta}  ")
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def run_sweep(args: argparse.Namespace) -> int:
    from app.sweep import SweepError, make_spec, sweep

    try:
        params, model = model_from_args(args)
        gait = gait_from_args(args)
    except ParameterError as exc:
        raise CliError(explain(exc)) from None
    metrics = None if args.metrics is None else [m.strip() for m in args.metrics.split(",") if m.strip()]
    try:
        spec = make_spec(
            args.vary, gait, params, model, metrics, yes=args.yes, warm=not args.cold, chunk_points=args.chunk_points
        )
        outcome = sweep(
            spec,
            args.out,
            resume=args.resume,
            engine=args.engine,
            scheduler=args.scheduler,
            workers=args.workers,
            progress=RateBar(sys.stderr.isatty() and not args.json),
        )
    except SweepError as exc:
        raise CliError(str(exc)) from None
    if args.json:
        print(json.dumps({**outcome.to_dict(), "points": spec.size, "model": model}))
    else:
        d = outcome.to_dict()
        print(
            f"{outcome.rows:,} rows in {args.out} ({model}); {outcome.points_computed:,} points computed in "
            f"{outcome.elapsed_s:.1f} s ({d['points_per_s'] or 0:,.0f} points/s, {args.engine})"
        )
    return 0


def _pairs(items: list[str], flag: str, ranges: bool) -> dict[str, object]:
    out: dict[str, object] = {}
    for item in items:
        name, sep, raw = item.partition("=")
        if not sep or not name.strip():
            raise CliError(f"{flag} {item!r}: write FIELD={'LO:HI' if ranges else 'VALUE'}")
        try:
            if ranges:
                lo, hi = (float(x) for x in raw.split(":"))
                out[name.strip()] = [lo, hi]
            else:
                out[name.strip()] = float(raw)
        except ValueError:
            raise CliError(f"{flag} {item!r}: write FIELD={'LO:HI' if ranges else 'VALUE'} with numbers") from None
    return out


def run_optimize(args: argparse.Namespace) -> int:
    from app.lab import Objective, optimize, search_space

    fix = _pairs(args.fix, "--fix", ranges=False)
    within = _pairs(args.within, "--within", ranges=True)
    try:
        params, model = model_from_args(args)
        gait = gait_from_args(args)
        Objective.parse(args.objective)
        search_space(
            {k: float(v) for k, v in fix.items()},  # type: ignore[arg-type]
            {k: (v[0], v[1]) for k, v in within.items()},  # type: ignore[index]
            gait,
            params,
        )
    except ParameterError as exc:
        flag = {"objective": "--objective", "fix": "--fix", "within": "--within"}.get(exc.field.split(".")[0])
        if flag is None:
            raise CliError(explain(exc)) from None
        raise CliError(f"{flag} {exc.field.partition('.')[2] or exc.value}: {exc.allowed}") from None
    result = optimize(
        args.objective,
        fix,  # type: ignore[arg-type]
        within,  # type: ignore[arg-type]
        gait.to_degrees(),
        params,
        args.seed,
        {"variant": params.variant_name, "profile": args.profile},
    )
    if args.json:
        print(json.dumps(result, allow_nan=False))
        return 0
    m, cur, grid = result["metrics"], result["current"]["metrics"], result["grid_best"]["metrics"]
    print(
        f"objective {result['objective']} ({model}); {result['evaluations']:,} evaluations in "
        f"{result['elapsed_s']:.1f} s, seed {result['seed']}"
    )
    print("  gait   " + ", ".join(f"{k} {v:g}" for k, v in result["gait"].items() if k in result["searched"]))
    for name in ("speed_m_s", "cost_of_transport", "yaw_rate_rad_s", "power_W"):

        def show(x: object) -> str:
            return "n/a" if x is None else f"{x:.4g}"

        print(f"  {name:<20} {show(m[name]):>10}   current {show(cur[name]):>10}   grid best {show(grid[name]):>10}")
    return 0
