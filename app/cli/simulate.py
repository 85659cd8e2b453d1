"""``fintwin simulate``: swim one gait with the model and print or save the result."""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from app.cli.common import (
    CliError,
    Progress,
    add_gait_options,
    add_model_options,
    explain,
    gait_from_args,
    params_from_args,
)
from model import Numerics, ParameterError, simulate
from model.params import DEG
from model.simulate import Trajectory

HELP = "simulate a gait with the model (docs/model.md) and print a summary, JSON or a CSV time series"


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("simulate", help=HELP, description=HELP)
    add_model_options(p)
    add_gait_options(p)
    p.add_argument("--duration-s", type=float, default=10.0, metavar="S", help="simulated time (default 10)")
    p.add_argument(
        "--dt-s", type=float, default=None, metavar="S", help=f"integration step (default {Numerics().dt_s:g})"
    )
    p.add_argument("--csv", type=Path, default=None, metavar="PATH", help="write the time series here")
    p.add_argument("--json", action="store_true", help="print one JSON object with the summary")
    p.set_defaults(run=run)


def csv_columns(names: tuple[str, ...]) -> list[tuple[str, int, float]]:
    """(header, channel, factor): angles in degrees, everything else in SI as named."""
    cols = []
    for i, name in enumerate(names):
        if name.endswith("_rad") and not name.endswith("_rad_s"):
            cols.append((name[:-4] + "_deg", i, 1.0 / DEG))
        else:
            cols.append((name, i, 1.0))
    return cols


def write_csv(path: Path, traj: Trajectory) -> None:
    cols = csv_columns(traj.names)
    try:
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([c[0] for c in cols])
            for row in traj.data:
                w.writerow([f"{row[i] * k:.9g}" for _, i, k in cols])
    except OSError as exc:
        raise CliError(f"--csv {path}: {exc.strerror or exc}") from None


def run(args: argparse.Namespace) -> int:
    try:
        gait = gait_from_args(args)
        params = params_from_args(args, dt_s=args.dt_s)
        progress = Progress("simulating") if args.duration_s >= 60 else None
        traj = simulate(gait, params, args.duration_s, progress=progress)
    except ParameterError as exc:
        raise CliError(explain(exc)) from None
    if args.csv is not None:
        write_csv(args.csv, traj)
    s = traj.summary
    if args.json:
        out = s.to_dict()
        out["gait"] = gait.to_degrees()
        print(json.dumps(out, allow_nan=False))
        return 0
    mean = "n/a (no full cycle)" if s.mean_speed_m_s is None else f"{s.mean_speed_m_s:.4f} m/s"
    print(f"variant {s.variant}; {s.duration_s:g} s, {s.cycles} cycles at {gait.freq_hz:g} Hz")
    print(f"  mean speed over the last full cycle  {mean}")
    print(f"  final speed                          {s.final_speed_m_s:.4f} m/s")
    print(f"  peak thrust (both fins)              {s.peak_thrust_N:.4f} N")
    print(f"  peak forward acceleration            {s.peak_accel_m_s2:.4f} m/s^2")
    print(
        f"  final pose                           x {s.final_x_m:.3f} m, y {s.final_y_m:.3f} m, "
        f"heading {s.final_heading_deg:.1f} deg"
    )
    if args.csv is not None:
        print(f"  time series                          {args.csv}")
    return 0
