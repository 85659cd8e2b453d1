"""Design sweeps: the gait lab's metrics over any axes, as a table, on one machine or a cluster.

A sweep is a :class:`Spec`: axes (gait fields in the user's units, or dotted model
parameters), the base gait and model, the metrics wanted. Its points are cut into chunks of
whole rows of the first axis (about ``chunk_points`` each, 1,024 unless told: each chunk a
grid of its own, warm started within itself); a chunk's result depends on nothing but the spec and its index, so
the table is the same on any engine, in any order, resumed or not.

Chunks are written as they finish, each to ``FILE.parts/part-NNNNN.csv`` beside a manifest of
the spec; ``--resume`` computes only the chunks that are missing. When all are done the parts
become FILE (CSV, or Parquet by the extension) and the folder goes.

Engines: ``local`` (this process, every core through the model's own threads) and ``dask``
(a ``distributed`` client: a LocalCluster of single-threaded worker processes, or an existing
scheduler; every worker needs fintwin installed).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import shutil
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from model import FishParams, Gait, ParameterError
from model.lab import METRIC_NAMES, Axis, Steady, evaluate_points, is_gait_field, points
from model.params import to_dict

CHUNK_POINTS = 1024
LIMIT_WITHOUT_YES = 50_000
FORMAT = "fintwin-sweep/1"


class SweepError(Exception):
    """Refused before any work, or a resume that does not match: the message says why."""


@dataclass(frozen=True)
class Spec:
    axes: tuple[Axis, ...]
    base: dict[str, float]  # the base gait, user units
    params: dict[str, Any]  # FishParams as to_dict shows them
    model: str  # the variant or profile it came from
    metrics: tuple[str, ...] = METRIC_NAMES
    warm: bool = True
    chunk_points: int = CHUNK_POINTS

    def __post_init__(self) -> None:
        if not 1 <= self.chunk_points <= 1_000_000:
            raise SweepError(f"--chunk-points {self.chunk_points}: must be in 1..1,000,000")
        if not self.axes:
            raise SweepError("a sweep needs at least one --vary axis")
        unknown = [m for m in self.metrics if m not in METRIC_NAMES]
        if unknown:
            raise SweepError(f"--metrics {unknown[0]}: not a metric ({', '.join(METRIC_NAMES)})")

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(a.n for a in self.axes)

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    def columns(self) -> list[str]:
        return [a.name for a in self.axes] + list(self.metrics) + ["steady", "feasible", "why"]

    def chunks(self) -> list[tuple[int, int]]:
        """(first, last + 1) along the first axis of every chunk."""
        inner = self.size // self.shape[0]
        rows = max(1, self.chunk_points // max(1, inner))
        return [(i, min(i + rows, self.shape[0])) for i in range(0, self.shape[0], rows)]

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "axes": [[a.name, a.lo, a.hi, a.n] for a in self.axes],
            "base": self.base,
            "params": self.params,
            "model": self.model,
            "metrics": list(self.metrics),
            "warm": self.warm,
            "chunk_points": self.chunk_points,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Spec:
        return cls(
            axes=tuple(Axis(str(n), float(lo), float(hi), int(k)) for n, lo, hi, k in d["axes"]),
            base=dict(d["base"]),
            params=dict(d["params"]),
            model=str(d["model"]),
            metrics=tuple(d["metrics"]),
            warm=bool(d["warm"]),
            chunk_points=int(d["chunk_points"]),
        )


def make_spec(
    axes: list[str],
    base: Gait,
    params: FishParams,
    model: str,
    metrics: list[str] | None = None,
    yes: bool = False,
    warm: bool = True,
    chunk_points: int = CHUNK_POINTS,
) -> Spec:
    """The spec from the command line's ``--vary`` texts; SweepError for anything wrong."""
    try:
        parsed = tuple(Axis.parse(a) for a in axes)
    except ParameterError as exc:
        raise SweepError(f"--vary {exc.field.removeprefix('axis.')}={exc.value}: {exc.allowed}") from None
    names = [a.name for a in parsed]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup:
        raise SweepError(f"--vary {dup}: given twice")
    spec = Spec(parsed, base.to_degrees(), to_dict(params), model, tuple(metrics or METRIC_NAMES), warm, chunk_points)
    if spec.size > LIMIT_WITHOUT_YES and not yes:
        raise SweepError(f"the sweep has {spec.size:,} points (over {LIMIT_WITHOUT_YES:,}): add --yes to run it")
    # every model value at both ends of its axis now, so that a bad one fails before any work
    for a in parsed:
        if is_gait_field(a.name):
            continue
        section, _, name = a.name.partition(".")
        for v in (a.lo, a.hi):
            try:
                params.with_overrides({section: {name: v}})
            except ParameterError as exc:
                raise SweepError(f"--vary {a.name}={v:g}: {exc.allowed}") from None
    return spec


def compute_chunk(spec: dict[str, Any], index: int, threads: int | None = None) -> dict[str, list[Any]]:
    """One chunk's rows, column by column (runs on any engine: a pure function of its input)."""
    if threads is not None:
        import numba

        numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))  # type: ignore[attr-defined]
    s = Spec.from_dict(spec)
    lo, hi = s.chunks()[index]
    first = s.axes[0]
    values = first.values()[lo:hi]
    sub = (
        Axis(first.name, float(values[0]), float(values[-1]), len(values))
        if len(values) > 1
        else Axis(first.name, float(values[0]), float(values[0]), 1),
        *s.axes[1:],
    )
    pts = points(sub, Gait.from_degrees(**s.base), FishParams.from_dict(s.params))
    table = evaluate_points(pts, Steady(), shape=tuple(a.n for a in sub), warm=s.warm)
    out: dict[str, list[Any]] = {a.name: [p.values[i] for p in pts] for i, a in enumerate(sub)}
    for m in s.metrics:
        out[m] = [float(x) for x in table.columns[m]]
    out["steady"] = [bool(x) for x in table.steady]
    out["feasible"] = [bool(x) for x in table.feasible]
    out["why"] = [w or "" for w in table.why]
    return out


# ------------------------------------------------------------------------------------------
# Parts on disk
# ------------------------------------------------------------------------------------------
def parts_dir(out: Path) -> Path:
    return out.with_name(out.name + ".parts")


def _part(folder: Path, index: int) -> Path:
    return folder / f"part-{index:05d}.csv"


def _fmt(x: Any) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, float):
        return repr(x) if math.isfinite(x) else ("" if math.isnan(x) else ("inf" if x > 0 else "-inf"))
    return str(x)


def part_text(spec: dict[str, Any], index: int, threads: int | None = None) -> str:
    """One chunk as the CSV text of its part, header first: computed and formatted where it
    runs (a Dask worker formats its own rows, so the client, which shares the machine with
    the workers of a LocalCluster, only writes them down)."""
    rows = compute_chunk(spec, index, threads)
    cols = Spec.from_dict(spec).columns()
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for i in range(len(rows[cols[0]])):
        w.writerow([_fmt(rows[c][i]) for c in cols])
    return buf.getvalue()


def write_part(folder: Path, index: int, text: str) -> None:
    """Write a chunk's part atomically (a temporary file, renamed)."""
    tmp = _part(folder, index).with_suffix(".tmp")
    tmp.write_text(text)
    os.replace(tmp, _part(folder, index))


def prepare(out: Path, spec: Spec, resume: bool) -> tuple[Path, list[int]]:
    """The parts folder (made, or checked against the spec) and the chunks still to compute."""
    if out.suffix.lower() not in (".csv", ".parquet"):
        raise SweepError(f"--out {out}: name a .csv or a .parquet file")
    if out.suffix.lower() == ".parquet":
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise SweepError("--out *.parquet needs pyarrow: pip install 'fintwin[parquet]' (or write .csv)") from None
    folder = parts_dir(out)
    manifest = folder / "manifest.json"
    n = len(spec.chunks())
    if folder.exists():
        if not resume:
            raise SweepError(f"{folder} holds an unfinished sweep: --resume to continue it, or delete it")
        try:
            old = json.loads(manifest.read_text())
        except (OSError, ValueError):
            raise SweepError(f"{manifest} is missing or unreadable: delete {folder} to start again") from None
        if old != spec.to_dict():
            raise SweepError(
                f"{folder} is a different sweep (axes, gait, model or metrics): delete it, or give the same options"
            )
    else:
        if not out.parent.exists():
            raise SweepError(f"--out {out}: the folder {out.parent} does not exist")
        folder.mkdir()
        manifest.write_text(json.dumps(spec.to_dict()))
    todo = [i for i in range(n) if not _part(folder, i).exists()]
    return folder, todo


def finish(out: Path, spec: Spec, folder: Path) -> int:
    """Join the parts into ``out``; the row count."""
    n = len(spec.chunks())
    if out.suffix.lower() == ".parquet":
        import pyarrow as pa
        import pyarrow.csv as pacsv
        import pyarrow.parquet as pq

        types = (
            {a.name: pa.float64() for a in spec.axes}
            | {m: pa.float64() for m in spec.metrics}
            | {"steady": pa.bool_(), "feasible": pa.bool_(), "why": pa.string()}
        )
        opts = pacsv.ConvertOptions(
            column_types=types, strings_can_be_null=False, true_values=["true"], false_values=["false"]
        )
        tables = [pacsv.read_csv(_part(folder, i), convert_options=opts) for i in range(n)]
        table = pa.concat_tables(tables)
        tmp = out.with_suffix(".parquet.tmp")
        pq.write_table(table, tmp)
        rows: int = table.num_rows
    else:
        tmp = out.with_suffix(".csv.tmp")
        rows = 0
        with tmp.open("w") as fh:
            for i in range(n):
                lines = _part(folder, i).read_text().splitlines(keepends=True)
                fh.writelines(lines if i == 0 else lines[1:])
                rows += len(lines) - 1
    os.replace(tmp, out)
    shutil.rmtree(folder)
    return rows


# ------------------------------------------------------------------------------------------
# Engines
# ------------------------------------------------------------------------------------------
def run_local(spec: Spec, todo: list[int]) -> Iterator[tuple[int, str]]:
    d = spec.to_dict()
    for i in todo:
        yield i, part_text(d, i)


def run_dask(spec: Spec, todo: list[int], scheduler: str | None, workers: int | None) -> Iterator[tuple[int, str]]:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise SweepError("--engine dask needs Dask: pip install 'fintwin[cluster]'") from None
    cluster = None
    if scheduler:
        try:
            client = Client(scheduler, timeout=10)
        except OSError as exc:
            raise SweepError(f"--scheduler {scheduler}: cannot reach it ({exc})") from None
    else:
        cluster = LocalCluster(
            n_workers=workers or os.cpu_count() or 1,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            host="127.0.0.1",
        )
        client = Client(cluster)
    try:
        d = spec.to_dict()
        futures = {client.submit(part_text, d, i, 1, pure=False): i for i in todo}
        for fut in as_completed(futures):
            yield futures[fut], fut.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


@dataclass
class Outcome:
    out: Path
    rows: int
    points_computed: int
    chunks: int
    resumed: int
    elapsed_s: float
    engine: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "out": str(self.out),
            "rows": self.rows,
            "points_computed": self.points_computed,
            "chunks": self.chunks,
            "chunks_resumed": self.resumed,
            "elapsed_s": round(self.elapsed_s, 3),
            "points_per_s": round(self.points_computed / self.elapsed_s, 1) if self.elapsed_s > 0 else None,
            "engine": self.engine,
        }


def sweep(
    spec: Spec,
    out: Path,
    *,
    resume: bool = False,
    engine: str = "local",
    scheduler: str | None = None,
    workers: int | None = None,
    progress: Callable[[int, int, float], None] | None = None,
) -> Outcome:
    """Run the sweep into ``out``; ``progress(done_points, total_points, elapsed_s)`` as chunks finish."""
    if engine not in ("local", "dask"):
        raise SweepError(f"--engine {engine}: use local or dask")
    if scheduler and engine != "dask":
        raise SweepError("--scheduler needs --engine dask")
    folder, todo = prepare(out, spec, resume)
    chunks = spec.chunks()
    inner = spec.size // spec.shape[0]
    done = sum((hi - lo) * inner for i, (lo, hi) in enumerate(chunks) if i not in todo)
    computed = 0
    t0 = time.perf_counter()
    if progress is not None:
        progress(done, spec.size, 0.0)
    stream = run_local(spec, todo) if engine == "local" else run_dask(spec, todo, scheduler, workers)
    for i, text in stream:
        write_part(folder, i, text)
        n = (chunks[i][1] - chunks[i][0]) * inner
        done += n
        computed += n
        if progress is not None:
            progress(done, spec.size, time.perf_counter() - t0)
    rows = finish(out, spec, folder)
    return Outcome(out, rows, computed, len(chunks), len(chunks) - len(todo), time.perf_counter() - t0, engine)
