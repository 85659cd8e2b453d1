"""``fintwin sessions``: the recorded sessions, without a running server."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from app.cli.common import CliError, Progress, add_model_options, explain, params_from_args
from app.config import default_data_dir
from app.session.faults import StoreError
from app.session.store import Store
from model import ParameterError
from model.params import BUILT_IN_VARIANTS, DEFAULT_VARIANT

# The comparison, export, tracker and fit modules are imported by the subcommands that use them:
# they bring the estimator (and its compiled kernels) and scipy's fitting, which every other
# `fintwin` command would otherwise load at its start (about half of `fintwin simulate`'s).

HELP = "list, export, import video tracks into and compare recorded sessions"


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("sessions", help=HELP, description=HELP)
    p.add_argument("--data", type=Path, default=None, metavar="DIR", help=f"default {default_data_dir()}")
    s = p.add_subparsers(dest="action", metavar="ACTION")
    s.required = True
    ls = s.add_parser("list", help="the sessions, newest first")
    ls.add_argument("--json", action="store_true")
    ex = s.add_parser("export", help="write a session to a file")
    ex.add_argument("id", type=int)
    ex.add_argument("--format", choices=("csv", "mcap"), default="csv")
    ex.add_argument(
        "--table",
        choices=("samples", "comparison"),
        default="samples",
        help="csv: the samples (default) or the comparison per gait segment",
    )
    ex.add_argument("--out", type=Path, required=True, metavar="FILE")
    im = s.add_parser("import-tracker", help="add a video track (a Tracker CSV) to a session")
    im.add_argument("id", type=int)
    im.add_argument("file", type=Path)
    im.add_argument(
        "--offset-s",
        type=float,
        default=None,
        help="session time = track time + offset; default: found by cross-correlation with the IMU",
    )
    im.add_argument("--name", default=None)
    co = s.add_parser("compare", help="model against measurement; with --variant or --set, a what-if re-run")
    co.add_argument("id", type=int)
    co.add_argument("--json", action="store_true")
    add_model_options(co)
    co.set_defaults(variant=None)
    fi = s.add_parser(
        "fit",
        help="fit the model to a session: force scale, servo lag, drag and the IMU's biases",
        description="Replays the session's commands through the model and fits the chosen parameters "
        "(and the IMU's biases) to the measured forward and lateral acceleration and yaw "
        "rate by bounded least squares; the end of every gait segment is held out.",
    )
    fi.add_argument("id", type=int)
    fi.add_argument(
        "--params",
        default=None,
        metavar="A,B,...",
        help="dotted model parameters to fit (default fin.force_scale,servos.lag_s,body.drag_coefficient)",
    )
    fi.add_argument(
        "--from",
        dest="start",
        default=None,
        metavar="VARIANT|PROFILE",
        help=f"the model to start from (default: the better variant for the session, {' or '.join(BUILT_IN_VARIANTS)})",
    )
    fi.add_argument(
        "--holdout",
        type=float,
        default=0.3,
        metavar="FRACTION",
        help="the share at the end of every gait segment that is never fitted (default 0.3)",
    )
    fi.add_argument("--save", default=None, metavar="NAME", help="keep the fitted model as a profile")
    fi.add_argument("--json", action="store_true", help="print the report as one JSON object")
    sm = s.add_parser(
        "smooth",
        help="the session's path, speed and heading from the IMU and its video track together",
        description="Runs the estimator over the session's IMU samples with the track's positions as "
        "fixes, then the RTS smoother backwards (docs/sessions.md, Smoothed).",
    )
    sm.add_argument("id", type=int)
    sm.add_argument("--track", type=int, default=None, help="a track's id (default: the last imported)")
    sm.add_argument(
        "--sigma-m",
        type=float,
        default=None,
        help="the track's position error, m (default: app.session.smooth.DEFAULT_SIGMA_M, 5 mm)",
    )
    sm.add_argument(
        "--from",
        dest="start",
        default=None,
        metavar="VARIANT|PROFILE",
        help="the model (default: the one that predicted the session)",
    )
    sm.add_argument("--out", type=Path, default=None, metavar="FILE", help="write the points as CSV")
    sm.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(run=run)


def _store(args: argparse.Namespace) -> Store:
    try:
        return Store.open(args.data or default_data_dir())
    except (StoreError, OSError) as exc:
        raise CliError(f"cannot open the session store: {exc}", 1) from None


def run(args: argparse.Namespace) -> int:
    store = _store(args)
    try:
        return {
            "list": _list,
            "export": _export,
            "import-tracker": _import,
            "compare": _compare,
            "fit": _fit,
            "smooth": _smooth,
        }[args.action](store, args)
    except StoreError as exc:
        raise CliError(str(exc), 1) from None


def _list(store: Store, args: argparse.Namespace) -> int:
    sessions = store.sessions()
    if args.json:
        print(json.dumps(sessions))
        return 0
    if not sessions:
        print("no sessions yet: record one from the dashboard, or with fintwin serve --record")
        return 0
    print(f"{'id':>4}  {'started':19}  {'duration':>9}  {'samples':>8}  {'state':11}  gaits  name")
    for s in sessions:
        started = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(s["started_wall"]))
        print(
            f"{s['id']:>4}  {started}  {s['duration_s']:>8.1f}s  {s['samples']:>8}  {s['state']:11}  "
            f"{len(s['gaits']):>5}  {s['name']}"
        )
    return 0


def _export(store: Store, args: argparse.Namespace) -> int:
    from app.session import compare as cmp
    from app.session import export

    store.get(args.id)
    try:
        with args.out.open("wb") as fh:
            if args.format == "mcap":
                fh.write(export.mcap_bytes(store, args.id, _plain(cmp.compare(store, args.id))))
            elif args.table == "comparison":
                fh.write(export.comparison_csv(cmp.compare(store, args.id)))
            else:
                for chunk in export.csv_chunks(store, args.id):
                    fh.write(chunk)
    except OSError as exc:
        raise CliError(f"--out {args.out}: {exc.strerror or exc}", 1) from None
    print(f"wrote {args.out}")
    return 0


def _import(store: Store, args: argparse.Namespace) -> int:
    from app.session import tracker

    try:
        data = args.file.read_bytes()
    except OSError as exc:
        raise CliError(f"{args.file}: {exc.strerror or exc}", 1) from None
    try:
        t = tracker.import_into(store, args.id, data, args.file.name, args.offset_s, args.name)
    except tracker.TrackError as exc:
        raise CliError(str(exc), 1) from None
    how = "given" if t["aligned_by"] == "given" else f"cross-correlation, r = {t['score']:.2f}"
    print(
        f"track {t['id']} '{t['name']}' ({t['frames']} frames at {t['frame_interval_s'] * 1000:.1f} ms) "
        f"in session {args.id}, offset {t['offset_s']:.3f} s ({how})"
    )
    return 0


def _plain(result: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in result.items() if k != "prediction"}


def _compare(store: Store, args: argparse.Namespace) -> int:
    from app.session import compare as cmp

    params = None
    if args.variant is not None or args.set:
        if args.variant is None:
            args.variant = DEFAULT_VARIANT
        try:
            params = params_from_args(args)
        except ParameterError as exc:
            raise CliError(explain(exc)) from None
    result = _plain(cmp.compare(store, args.id, params))
    if args.json:
        print(json.dumps(result))
        return 0
    o = result["overall"]
    what = "what-if " if result["model"].get("what_if") else ""
    print(f"session {args.id} '{result['name']}': {what}model {result['model']['variant']}, forward acceleration")
    if o["rmse"] is None:
        print("  no samples with a prediction")
        return 0
    print(
        f"  overall  n {o['n']}  rmse {o['rmse']:.4f} m/s^2  r {o['correlation'] or float('nan'):.3f}  "
        f"peak ratio {o['peak_ratio'] or float('nan'):.2f}  trough ratio {o['trough_ratio'] or float('nan'):.2f}"
    )
    for i, s in enumerate(result["segments"]):
        g = s.get("gait") or {}
        print(
            f"  gait {i}  {s['start_s']:.1f}-{s['end_s']:.1f} s  {g.get('freq_hz', '?')} Hz  rmse "
            f"{(s['rmse'] or float('nan')):.4f}  r {(s['correlation'] or float('nan')):.3f}  "
            f"peak ratio {(s['peak_ratio'] or float('nan')):.2f}"
        )
    return 0


def _fit(store: Store, args: argparse.Namespace) -> int:
    from app.calibrate import fit_session, parse_names
    from app.profiles import ProfileError
    from model.calibrate import FitError

    progress = Progress("fitting") if not args.json else None
    try:
        report = fit_session(
            store.data_dir,
            args.id,
            parse_names(args.params),
            args.start,
            args.holdout,
            args.save,
            progress=(lambda info: progress(min(0.99, info["evaluations"] / 60))) if progress is not None else None,
        )
    except ParameterError as exc:
        raise CliError(f"--params: {exc.field.removeprefix('FishParams.')}: {exc.allowed}") from None
    except (FitError, ProfileError) as exc:
        raise CliError(str(exc), 1) from None
    if progress is not None:
        progress(1.0)
    if args.json:
        report.pop("params")
        print(json.dumps(report))
        return 0
    print(
        f"session {args.id}: fitted from {report['from']} in {report['elapsed_s']:.1f} s "
        f"({report['iterations']} evaluations)"
    )
    for name, f in report["fitted"].items():
        lo, hi = f["ci95"]
        ci = "not identifiable" if lo is None else f"95% {lo:.5g} .. {hi:.5g}, {f.get('method', 'jacobian')}"
        print(f"  {name:28s} {f['value']:.5g}   ({ci})")
    noise = report.get("noise") or {}
    if noise:
        print(
            "  noise (the weights):  "
            + "  ".join(
                f"{ch} {d['sigma']:.3g} (sensor {d['sensor_noise']:.3g}, "
                f"correlation {1000 * d['correlation_time_s']:.0f} ms)"
                for ch, d in noise.items()
            )
        )
    for what in ("fit", "holdout"):
        b, a = report["before"][what], report["after"][what]
        cells = "  ".join(
            f"{ch} {b[ch] if b[ch] is not None else float('nan'):.4g} -> "
            f"{a[ch] if a[ch] is not None else float('nan'):.4g}"
            for ch in b
        )
        print(f"  RMSE ({what:7s})  {cells}")
    for w in report["warnings"]:
        print(f"  warning: {w}")
    if report["profile"]:
        print(f"  saved as profile {report['profile']!r}: fintwin serve --profile {report['profile']}")
    return 0


def _smooth(store: Store, args: argparse.Namespace) -> int:
    from app.session import smooth as smoothing
    from model.calibrate import FitError

    sigma_m = smoothing.DEFAULT_SIGMA_M if args.sigma_m is None else args.sigma_m
    try:
        out = smoothing.smooth(store, args.id, start=args.start, track_id=args.track, sigma_m=sigma_m)
    except (smoothing.SmoothError, FitError) as exc:
        raise CliError(str(exc), 1) from None
    points = out.pop("points")
    if args.out is not None:
        names = list(points)
        with open(args.out, "w", newline="") as f:
            f.write(",".join(names) + "\n")
            for row in zip(*(points[n] for n in names), strict=True):
                f.write(",".join(f"{v:.6g}" for v in row) + "\n")
    if args.json:
        print(json.dumps({**out, "points": points if args.out is None else str(args.out)}))
        return 0
    track = out["track"]
    print(
        f"session {args.id}: {out['samples']} IMU samples and {out['fixes']} position fixes smoothed with "
        f"{out['model']}"
        + (
            f"; {track['rms_m'] * 100:.2f} cm RMS from track {track['id']} ({track['name']})"
            if track and track["rms_m"] is not None
            else "; no track"
        )
    )
    if points["t_s"]:
        print(
            f"  end: x {points['x_m'][-1]:.3f} +- {points['x_std_m'][-1]:.3f} m, y {points['y_m'][-1]:.3f} "
            f"+- {points['y_std_m'][-1]:.3f} m, speed {points['speed_m_s'][-1]:.3f} +- "
            f"{points['speed_std_m_s'][-1]:.3f} m/s"
        )
    if args.out is not None:
        print(f"  wrote {len(points['t_s'])} rows to {args.out}")
    return 0
