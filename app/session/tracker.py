"""Video tracks: a CSV exported by Tracker (the video-analysis tool the paper used).

Tracker writes a header (often a track name such as ``mass A`` on its own line, then the
column names, sometimes with units), then rows of ``t, x, y`` in seconds and metres, with
empty cells where a frame was not marked. fintwin finds the time and position columns,
resamples to the video's frame interval if frames were skipped, derives velocity and
acceleration with a Savitzky-Golay filter (scipy.signal), and aligns the track to the
session: by a given offset, or by cross-correlating its forward acceleration with the IMU's.
"""

from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass

import numpy as np
from scipy.signal import correlate, correlation_lags, savgol_filter

MAX_BYTES = 20 * 1024 * 1024
ALIGN_RATE_HZ = 50.0


class TrackError(ValueError):
    """A file that cannot be read as a track; ``status`` is the HTTP code to answer with."""

    def __init__(self, message: str, status: int = 422) -> None:
        super().__init__(message)
        self.status = status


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
        raise TrackError(f"{filename} is over 20 MB", 413)
    if b"\x00" in data[:4096]:
        raise TrackError(f"{filename} is not a text file (a CSV exported by Tracker)", 415)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = data.decode("latin-1")          # Tracker on Windows; every byte is a latin-1 character
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines:
        raise TrackError(f"{filename} is empty")
    sample = "\n".join(lines[:20])
    try:
        dialect = csv.Sniffer().sniff(sample, delimiters=",;\t")
        delim = dialect.delimiter
    except csv.Error:
        delim = ","
    rows = list(csv.reader(lines, delimiter=delim))
    header_at = next((i for i, r in enumerate(rows[:20]) if any(_T.match(c) for c in r) and any(_X.match(c) for c in r)),
                     None)
    if header_at is None:
        raise TrackError(f"{filename}: no header with a time column (t) and an x column: export the track's "
                         "data table from Tracker with t and x (and y)")
    header = rows[header_at]
    it = next(i for i, c in enumerate(header) if _T.match(c))
    ix = next(i for i, c in enumerate(header) if _X.match(c))
    iy = next((i for i, c in enumerate(header) if _Y.match(c)), None)
    name = rows[header_at - 1][0].strip() if header_at > 0 and rows[header_at - 1] else "track"
    t, x, y = [], [], []
    for r in rows[header_at + 1:]:
        try:
            tv = float(r[it])
        except (ValueError, IndexError):
            if any(c.strip() for c in r) and not _is_units_row(r):
                raise TrackError(f"{filename}: a row has no number in the time column: {','.join(r)[:60]!r}") from None
            continue
        xv = _num(r, ix)
        yv = _num(r, iy) if iy is not None else 0.0
        if xv is None or yv is None:
            continue                        # a frame Tracker did not mark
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
    return Track(name or "track", t_a, x_a, y_a)


def _num(r: list[str], i: int) -> float | None:
    try:
        v = float(r[i])
    except (ValueError, IndexError):
        return None
    return v if math.isfinite(v) else None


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
    win = max(polyorder + 2, int(round(window_s / dt)) | 1)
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


def import_into(store, session_id: int, data: bytes, filename: str, offset_s: float | None = None,
                name: str | None = None) -> dict:
    """Parse, derive, align and store a Tracker file in a session; nothing is stored if any
    step fails (an unknown session, a bad file, a track that does not overlap)."""
    store.get(session_id)
    track = parse(data, filename)
    points = derive(track)
    if offset_s is not None:
        if not math.isfinite(offset_s):
            raise TrackError("offset_s must be a number of seconds")
        by, score = "given", None
    else:
        a = store.array(session_id, ("sess_s", "ax"))
        offset_s, score = align(points, a[:, 0], a[:, 1])
        by = "cross-correlation"
    tid = store.add_track(session_id, name or track.name, filename, float(offset_s), by, score, points)
    return {"id": tid, "name": name or track.name, "source": filename, "offset_s": offset_s, "aligned_by": by,
            "score": score, "frames": int(len(track.t_s)), "frame_interval_s": track.dt_s}


def synthetic_csv(t: np.ndarray, x: np.ndarray, y: np.ndarray, name: str = "mass A") -> str:
    """A file as Tracker writes it (for tests and the benchmark)."""
    buf = io.StringIO()
    buf.write(f"{name}\n")
    buf.write("t,x,y\n")
    for ti, xi, yi in zip(t, x, y):
        buf.write(f"{ti:.6f},{xi:.6f},{yi:.6f}\n")
    return buf.getvalue()
