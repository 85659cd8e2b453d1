"""``fintwin study``: the paper's parametric study (Figs. 2-5) as CSV files and a figure page."""

from __future__ import annotations

import argparse
import csv
import html
from pathlib import Path

from app.cli.common import CliError, add_gait_options, add_model_options, explain, gait_from_args, params_from_args
from model import ParameterError
from model.study import COLUMNS, DEFAULT_SPEEDS_M_S, StrokeStudy, study

HELP = "the paper's parametric study: power.csv, recovery.csv and index.html in --out"


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("study", help=HELP, description=HELP)
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder to write into")
    p.add_argument(
        "--speeds",
        default=",".join(f"{v:g}" for v in DEFAULT_SPEEDS_M_S),
        metavar="LIST",
        help="swimming speeds in m/s, comma-separated (default %(default)s)",
    )
    add_model_options(p)
    add_gait_options(p)
    p.set_defaults(run=run)


def parse_speeds(text: str) -> list[float]:
    try:
        speeds = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise CliError(f"--speeds {text!r}: write numbers in m/s separated by commas") from None
    if not speeds or any(not 0.0 <= v <= 5.0 for v in speeds):
        raise CliError(f"--speeds {text!r}: give at least one speed, each within 0-5 m/s")
    return speeds


def write_table(path: Path, table: StrokeStudy) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for row in table.rows():
            w.writerow([f"{x:.9g}" for x in row])


FIGURES = (
    ("alpha_deg", "angle of attack (deg)", "Figs. 2a/3a: angle of attack"),
    ("rel_speed_m_s", "relative speed at mid-span (m/s)", "Figs. 2b/3b: fluid relative velocity"),
    ("Fn_N", "Fn, one fin (N)", "Figs. 4a/5a: normal force"),
    ("Fs_N", "Fs, one fin (N)", "Figs. 4b/5b: spanwise force"),
    ("Fc_N", "Fc, one fin (N)", "Figs. 4c/5c: chordwise force"),
    ("Fx_N", "Fx, both fins (N)", "Eqs. 21/24: the stroke's thrust"),
)


def figures_html(tables: dict[str, StrokeStudy], title: str) -> str:
    import plotly.graph_objects as go
    from plotly.offline import get_plotlyjs
    from plotly.subplots import make_subplots

    divs = []
    for column, axis, caption in FIGURES:
        fig = make_subplots(rows=1, cols=2, subplot_titles=("power stroke", "recovery stroke"))
        for col, table in enumerate(tables.values(), start=1):
            speeds = sorted(set(table.columns["speed_m_s"]))
            for v in speeds:
                mask = table.columns["speed_m_s"] == v
                fig.add_trace(
                    go.Scatter(
                        x=table.columns["gamma_deg"][mask],
                        y=table.columns[column][mask],
                        mode="lines",
                        name=f"V = {v:g} m/s",
                        legendgroup=f"{v:g}",
                        showlegend=col == 1,
                    ),
                    row=1,
                    col=col,
                )
            fig.update_xaxes(title_text="fin orientation gamma (deg)", row=1, col=col)
            fig.update_yaxes(title_text=axis, row=1, col=col)
        fig.update_layout(title=caption, height=380, margin=dict(t=70, b=40))
        divs.append(fig.to_html(full_html=False, include_plotlyjs=False))
    body = "\n".join(f"<section>{d}</section>" for d in divs)
    return (
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
        f"<script>{get_plotlyjs()}</script></head><body style='font-family:sans-serif'>"
        f"<h1>{html.escape(title)}</h1>{body}</body></html>"
    )


def run(args: argparse.Namespace) -> int:
    speeds = parse_speeds(args.speeds)
    try:
        gait = gait_from_args(args)
        params = params_from_args(args)
        tables = study(params, gait, speeds)
    except ParameterError as exc:
        raise CliError(explain(exc)) from None
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        for name, table in tables.items():
            write_table(args.out / f"{name}.csv", table)
        title = (
            f"fintwin parametric study: variant {params.variant_name}, f = {gait.freq_hz:g} Hz, "
            f"tr_pwr = {gait.tr_pwr:g}, tr_rec = {gait.tr_rec:g}"
        )
        (args.out / "index.html").write_text(figures_html(tables, title), encoding="utf-8")
    except OSError as exc:
        raise CliError(f"--out {args.out}: {exc.strerror or exc}") from None
    print(f"wrote {args.out / 'power.csv'}, {args.out / 'recovery.csv'} and {args.out / 'index.html'}")
    return 0
