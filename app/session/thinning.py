"""Chart thinning: a session's samples cut to at most so many points a channel, every peak
kept (the min and the max of each bucket), from the samples themselves or from the min/max
summaries the store keeps (``SUMMARY_LEVELS_S``), whichever is fine enough. Pure: numpy arrays
in, JSON-ready dicts out; the store reads and writes the rows.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from app.session.schema import SUMMARY_CHANNELS

SUMMARY_LEVELS_S = (0.1, 1.0, 10.0)  # the summaries' bucket widths, kept when a session ends
EMPTY: dict[str, Any] = {"t_s": [], "bucket_s": None, "resolution": "raw", "channels": {}}


def summaries(a: np.ndarray) -> list[tuple[float, bytes]]:
    """Rows (sess_s, SUMMARY_CHANNELS...) -> each summary level with its buckets, as stored."""
    return [(level, bucketize(a, a[0, 0], level).astype(np.float64).tobytes()) for level in SUMMARY_LEVELS_S]


def window(
    t0: float,
    t1: float,
    max_points: int,
    period_s: float,
    levels: list[tuple[float, bytes]],
    read: Callable[[float, float], np.ndarray],
) -> dict[str, Any]:
    """Min and max of every chart channel per bucket over [t0, t1], at most ``max_points``
    points per channel (two per bucket): from the coarsest stored summary of ``levels`` that is
    still finer than a bucket, else from the samples (``read(t0, t1)``: rows of sess_s and
    SUMMARY_CHANNELS), which are given as they are when they are few enough. ``period_s``: the
    samples' mean spacing."""
    buckets = max(1, max_points // 2)
    width = max((t1 - t0) / buckets, 1e-9)
    usable = [(b, d) for b, d in levels if b <= width]
    if width <= 1.5 * period_s or not usable:
        a = read(t0, t1)
        if len(a) <= max_points:
            return _raw(a)
        return _windowed(bucketize(a, t0, width, buckets), width, "raw, bucketed")
    level, blob = usable[-1]
    s = np.frombuffer(blob, dtype=np.float64).reshape(-1, 2 + 2 * len(SUMMARY_CHANNELS))
    s = s[(s[:, 1] >= t0) & (s[:, 0] <= t1)]
    return _windowed(merge_buckets(s, t0, width, buckets), width, f"summary {level:g} s")


def _bucket_starts(t: np.ndarray, t0: float, width: float, buckets: int | None) -> np.ndarray:
    """Where each bucket of ``width`` from ``t0`` begins in the sorted times ``t``; with
    ``buckets``, a time at the range's very end joins the last bucket."""
    idx = np.floor((t - t0) / width).astype(np.int64)
    if buckets is not None:
        idx = np.minimum(idx, buckets - 1)
    return np.flatnonzero(np.r_[True, idx[1:] != idx[:-1]])


def bucketize(a: np.ndarray, t0: float, width: float, buckets: int | None = None) -> np.ndarray:
    """Rows (t, channels...) -> per bucket: t_min, t_max, min of each channel, max of each."""
    starts = _bucket_starts(a[:, 0], t0, width, buckets)
    vals = a[:, 1:]
    with np.errstate(invalid="ignore"):
        mins = np.fmin.reduceat(vals, starts, axis=0)
        maxs = np.fmax.reduceat(vals, starts, axis=0)
    tmin = a[starts, 0]
    tmax = np.maximum.reduceat(a[:, 0], starts)
    return np.column_stack([tmin, tmax, mins, maxs])


def merge_buckets(s: np.ndarray, t0: float, width: float, buckets: int | None = None) -> np.ndarray:
    """Coarser buckets from finer summary rows."""
    if len(s) == 0:
        return s
    n = (s.shape[1] - 2) // 2
    starts = _bucket_starts(s[:, 0], t0, width, buckets)
    with np.errstate(invalid="ignore"):
        mins = np.fmin.reduceat(s[:, 2 : 2 + n], starts, axis=0)
        maxs = np.fmax.reduceat(s[:, 2 + n :], starts, axis=0)
    return np.column_stack([s[starts, 0], np.maximum.reduceat(s[:, 1], starts), mins, maxs])


def clean_floats(x: np.ndarray) -> list[float | None]:
    """JSON-ready: rounded to 1e-6, NaN and infinities as None."""
    return [None if not math.isfinite(v) else round(float(v), 6) for v in x]


def _windowed(data: np.ndarray, width: float, resolution: str) -> dict[str, Any]:
    n = len(SUMMARY_CHANNELS)
    t = (data[:, 0] + data[:, 1]) / 2 if len(data) else np.zeros(0)
    channels = {
        ch: {"min": clean_floats(data[:, 2 + i]), "max": clean_floats(data[:, 2 + n + i])}
        for i, ch in enumerate(SUMMARY_CHANNELS)
    }
    return {"t_s": clean_floats(t), "bucket_s": round(width, 6), "resolution": resolution, "channels": channels}


def _raw(a: np.ndarray) -> dict[str, Any]:
    channels = {
        ch: {"min": clean_floats(a[:, 1 + i]), "max": clean_floats(a[:, 1 + i])}
        for i, ch in enumerate(SUMMARY_CHANNELS)
    }
    return {"t_s": clean_floats(a[:, 0]), "bucket_s": None, "resolution": "raw", "channels": channels}
