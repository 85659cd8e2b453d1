"""Video tracks: a CSV exported by Tracker (the video-analysis tool the paper used).

Tracker writes a header (often a track name such as ``mass A`` on its own line, then the
column names, sometimes with units), then rows of ``t, x, y`` in seconds and metres, with
empty cells where a frame was not marked. fintwin finds the time and position columns,
resamples to the video's frame interval if frames were skipped, derives velocity and
acceleration with a Savitzky-Golay filter (scipy.signal), and aligns the track to the
session: by a given offset, or by cross-correlating its forward acceleration with the IMU's.

The work is bounded whatever the file holds: at most MAX_ROWS frames, MAX_DURATION_S of
video, frame intervals of at least MIN_DT_S, a resampling grid at most MAX_GRID_FACTOR times
the frames marked, a filter window of at most MAX_WINDOW points; every value finite and of a
plausible size. The server runs :func:`compute` in a worker process with a time limit.
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.signal import correlate, correlation_lags, savgol_filter

if TYPE_CHECKING:
    from app.session.store import Store

MAX_BYTES = 20 * 1024 * 1024
MAX_ROWS = 500_000
MAX_DURATION_S = 24 * 3600.0
MIN_DT_S = 1e-4  # a 10,000 fps camera
MAX_GRID_FACTOR = 4  # the frame grid may hold at most 4x the marked frames (unmarked gaps)
MAX_WINDOW = 255  # Savitzky-Golay window, points
MAX_ABS = 1e6  # metres or seconds: anything larger is not a track
ALIGN_RATE_HZ = 50.0


class TrackError(ValueError):
    """A file that cannot be read as a track (its HTTP status: ``app/statuses.py``)."""

    @property
    def status(self) -> int | None:
        """The HTTP status it answers with (``app.statuses.status_of``)."""
        from app.statuses import status_of

        return status_of(self)


class TrackTooLarge(TrackError):
    """A file over the bounds read (size, frames, duration)."""


class TrackNotText(TrackError):
    """A file that is not text."""


@dataclass(frozen=True)
class Track:
    name: str
    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray

    @property
    def dt_s(self) -> float:
        return float(np.median(np.diff(self.t_s)))


_T = re.compile(r"^\s*(t|time)\b", re.I)
_X = re.compile(r"^\s*x\b", re.I)
_Y = re.compile(r"^\s*y\b", re.I)


def parse(data: bytes, filename: str = "track.csv") -> Track:
    if len(data) > MAX_BYTES:
        raise TrackTooLarge(f"{filename} is over 20 MB")
    if b"\x00" in data[:4096]:
        raise TrackNotText(f"{filename} is not a text file (a CSV exported by Tracker)")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = data.decode("latin-1")  # Tracker on Windows; every byte is a latin-1 character
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines:
        raise TrackError(f"{filename} is empty")
    sample = "\n".join(lines[:20])
    try:
        dialect = csv.Sniffer().sniff(sample, delimiters=",;\t")
        delim = dialect.delimiter
    except csv.Error:
        delim = ","
    if len(lines) > MAX_ROWS + 50:
        raise TrackTooLarge(f"{filename} has {len(lines)} lines: at most {MAX_ROWS} frames are read")
    rows = list(csv.reader(lines, delimiter=delim))
    header_at = next(
        (i for i, r in enumerate(rows[:20]) if any(_T.match(c) for c in r) and any(_X.match(c) for c in r)), None
    )
    if header_at is None:
        raise TrackError(
            f"{filename}: no header with a time column (t) and an x column: export the track's "
            "data table from Tracker with t and x (and y)"
        )
    header = rows[header_at]
    it = next(i for i, c in enumerate(header) if _T.match(c))
    ix = next(i for i, c in enumerate(header) if _X.match(c))
    iy = next((i for i, c in enumerate(header) if _Y.match(c)), None)
    name = rows[header_at - 1][0].strip() if header_at > 0 and rows[header_at - 1] else "track"
    t, x, y = [], [], []
    for n, r in enumerate(rows[header_at + 1 :], start=header_at + 2):
        try:
            tv = float(r[it])
        except (ValueError, IndexError):
            if any(c.strip() for c in r) and not _is_units_row(r):
                raise TrackError(f"{filename}: a row has no number in the time column: {','.join(r)[:60]!r}") from None
            continue
        xv = _num(r, ix, filename, n)
        yv = _num(r, iy, filename, n) if iy is not None else 0.0
        if not math.isfinite(tv) or abs(tv) > MAX_ABS:
            raise TrackError(f"{filename}, line {n}: the time {r[it][:20]!r} is not a finite number of seconds")
        if xv is None or yv is None:
            continue  # a frame Tracker did not mark
        t.append(tv)
        x.append(xv)
        y.append(yv)
    if len(t) < 7:
        raise TrackError(f"{filename}: {len(t)} marked frames; at least 7 are needed to derive an acceleration")
    t_a, x_a, y_a = (np.asarray(v, dtype=np.float64) for v in (t, x, y))
    order = np.argsort(t_a, kind="stable")
    t_a, x_a, y_a = t_a[order], x_a[order], y_a[order]
    if np.any(np.diff(t_a) <= 0):
        raise TrackError(f"{filename}: the time column repeats a value")
    track = Track(name or "track", t_a, x_a, y_a)
    check_grid(track, filename)
    return track


def _num(r: list[str], i: int, filename: str, line: int) -> float | None:
    """A position cell: None where Tracker left it empty; TrackError for NaN, inf or absurd sizes."""
    try:
        cell = r[i]
    except IndexError:
        return None
    if not cell.strip():
        return None
    try:
        v = float(cell)
    except ValueError:
        return None
    if not math.isfinite(v) or abs(v) > MAX_ABS:
        raise TrackError(f"{filename}, line {line}: {cell.strip()[:20]!r} is not a finite position in metres")
    return v


def check_grid(track: Track, filename: str = "track") -> None:
    """Refuse frame times that would make the resampling grid (and the filter) unbounded."""
    duration = float(track.t_s[-1] - track.t_s[0])
    if duration > MAX_DURATION_S:
        raise TrackError(f"{filename}: {duration:.0f} s of video; at most {MAX_DURATION_S:.0f} s are read")
    dt = track.dt_s
    if dt < MIN_DT_S:
        raise TrackError(f"{filename}: frames {dt:.2g} s apart; the shortest frame interval read is {MIN_DT_S:g} s")
    grid = duration / dt + 1
    if grid > MAX_GRID_FACTOR * len(track.t_s) + 10:
        raise TrackError(
            f"{filename}: the frame times are irregular ({len(track.t_s)} frames, but {grid:.0f} at "
            f"their median interval of {dt:.3g} s): export every frame from Tracker"
        )


def _is_units_row(r: list[str]) -> bool:
    return all(not c.strip() or c.strip().startswith("(") or c.strip() in ("s", "m") for c in r)


def derive(track: Track, window_s: float = 0.25, polyorder: int = 3) -> np.ndarray:
    """Columns t x y vx vy ax ay a_forward on the video's frame grid (gaps interpolated).

    a_forward is the acceleration along the direction of motion (the path's tangent), which
    is what the IMU's forward axis reads when the fish swims straight.
    """
    dt = track.dt_s
    grid = np.arange(track.t_s[0], track.t_s[-1] + dt / 2, dt)
    x = np.interp(grid, track.t_s, track.x_m)
    y = np.interp(grid, track.t_s, track.y_m)
    win = min(MAX_WINDOW, max(polyorder + 2, int(round(window_s / dt)) | 1))
    if win > len(grid):
        win = len(grid) if len(grid) % 2 else len(grid) - 1
    if win <= polyorder:
        raise ValueError("too few frames for the filter")
    xs = savgol_filter(x, win, polyorder)
    ys = savgol_filter(y, win, polyorder)
    vx = savgol_filter(x, win, polyorder, deriv=1, delta=dt)
    vy = savgol_filter(y, win, polyorder, deriv=1, delta=dt)
    ax = savgol_filter(x, win, polyorder, deriv=2, delta=dt)
    ay = savgol_filter(y, win, polyorder, deriv=2, delta=dt)
    speed = np.hypot(vx, vy)
    # the path's direction; where the fish is (nearly) still, the last direction it had
    moving = speed > 1e-6
    safe = np.where(moving, speed, 1.0)
    ux = _fill(np.where(moving, vx / safe, np.nan), 1.0)
    uy = _fill(np.where(moving, vy / safe, np.nan), 0.0)
    a_fwd = ax * ux + ay * uy
    return np.column_stack([grid, xs, ys, vx, vy, ax, ay, a_fwd])


def _fill(v: np.ndarray, default: float) -> np.ndarray:
    """NaNs take the last value before them (``default`` before the first one)."""
    last = np.maximum.accumulate(np.where(np.isnan(v), -1, np.arange(len(v))))
    return np.where(last >= 0, v[np.maximum(last, 0)], default)


def align(points: np.ndarray, sess_s: np.ndarray, forward_accel: np.ndarray) -> tuple[float, float]:
    """The offset (session time = track time + offset) that best lines the track's forward
    acceleration up with the IMU's, by normalised cross-correlation; and that correlation."""
    if len(sess_s) < 10:
        raise TrackError("the session has too few samples to align a track to")
    dt = 1.0 / ALIGN_RATE_HZ
    tg = np.arange(points[0, 0], points[-1, 0], dt)
    sg = np.arange(sess_s[0], sess_s[-1], dt)
    a = np.interp(tg, points[:, 0], points[:, 7])
    b = np.interp(sg, sess_s, forward_accel)
    a = (a - a.mean()) / (a.std() or 1.0)
    b = (b - b.mean()) / (b.std() or 1.0)
    c = correlate(b, a, mode="full")
    lags = correlation_lags(len(b), len(a), mode="full")
    overlap = (np.minimum(len(b), lags + len(a)) - np.maximum(0, lags)).astype(float)
    ok = overlap >= max(10, 0.5 * min(len(a), len(b)))
    if not ok.any():
        raise TrackError("the track and the session do not overlap enough to align")
    score = np.where(ok, c / np.maximum(overlap, 1), -np.inf)
    k = int(np.argmax(score))
    offset = sg[0] + lags[k] * dt - tg[0]
    return float(offset), float(score[k])


def compute(
    data: bytes,
    filename: str,
    sess_s: np.ndarray,
    forward_accel: np.ndarray,
    offset_s: float | None = None,
    progress: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Parse, derive and align a Tracker file against a session's IMU (``sess_s``, forward
    acceleration); the points and how they were aligned. Bounded work (see the limits above);
    the server runs it in a worker process with a time limit."""
    track = parse(data, filename)
    points = derive(track)
    if offset_s is not None:
        if not math.isfinite(offset_s) or abs(offset_s) > MAX_DURATION_S:
            raise TrackError("offset_s must be a finite number of seconds, at most a day")
        by, score = "given", None
    else:
        offset_s, score = align(points, sess_s, forward_accel)
        by = "cross-correlation"
    return {
        "name": track.name,
        "points": points,
        "offset_s": float(offset_s),
        "aligned_by": by,
        "score": None if score is None or not math.isfinite(score) else float(score),
        "frames": int(len(track.t_s)),
        "frame_interval_s": track.dt_s,
    }


def store_track(
    store: Store, session_id: int, result: dict[str, Any], filename: str, name: str | None = None
) -> dict[str, Any]:
    """Keep a computed track in its session."""
    name = name or result["name"]
    tid = store.add_track(
        session_id, name, filename, result["offset_s"], result["aligned_by"], result["score"], result["points"]
    )
    return {
        "id": tid,
        "name": name,
        "source": filename,
        "offset_s": result["offset_s"],
        "aligned_by": result["aligned_by"],
        "score": result["score"],
        "frames": result["frames"],
        "frame_interval_s": result["frame_interval_s"],
    }


def import_into(
    store: Store,
    session_id: int,
    data: bytes,
    filename: str,
    offset_s: float | None = None,
    name: str | None = None,
) -> dict[str, Any]:
    """Parse, derive, align and store a Tracker file in a session, in this process (the CLI);
    nothing is stored if any step fails (an unknown session, a bad file, no overlap)."""
    store.get(session_id)
    a = store.array(session_id, ("sess_s", "ax"))
    return store_track(store, session_id, compute(data, filename, a[:, 0], a[:, 1], offset_s), filename, name)


def synthetic_csv(t: np.ndarray, x: np.ndarray, y: np.ndarray, name: str = "mass A") -> str:
    """A file as Tracker writes it (for tests and the benchmark)."""
    buf = io.StringIO()
    buf.write(f"{name}\n")
    buf.write("t,x,y\n")
    for ti, xi, yi in zip(t, x, y, strict=True):
        buf.write(f"{ti:.6f},{xi:.6f},{yi:.6f}\n")
    return buf.getvalue()
