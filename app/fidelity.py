"""Live fidelity: how well the prediction tracks the robot over the last seconds.

Fed one sample at a time by the twin (on the event loop); :meth:`FidelityWindow.summary`
computes the RMSE and the correlation of each channel (forward and lateral acceleration,
yaw rate) over the window when the status is built, twice a second.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Literal

import numpy as np

from app import stream
from model.estimator import nis_band as _nis_band

CHANNELS = ("accel_x", "accel_y", "yaw_rate")


@lru_cache(maxsize=256)
def nis_band(samples: int, dof: int = 3) -> tuple[float, float]:
    return _nis_band(samples, dof)


def channel_metrics(meas: np.ndarray, pred: np.ndarray) -> stream.ChannelFidelity:
    """RMSE and Pearson correlation of the finite pairs (None where undefined)."""
    ok = np.isfinite(meas) & np.isfinite(pred)
    m, p = meas[ok], pred[ok]
    n = int(len(m))
    if n < 2:
        return stream.ChannelFidelity(n=n, rmse=None, correlation=None)
    rmse = float(np.sqrt(np.mean((m - p) ** 2)))
    corr = None
    if m.std() > 0 and p.std() > 0:
        c = float(np.corrcoef(m, p)[0, 1])
        corr = c if math.isfinite(c) else None
    return stream.ChannelFidelity(n=n, rmse=round(rmse, 6), correlation=None if corr is None else round(corr, 4))


class FidelityWindow:
    """The last ``window_s`` of robot time of measured and predicted channels, in a ring of
    numpy rows (adding is O(1); a summary reads the ring's rows once: ~0.3 ms at 1 kHz, where
    a deque of tuples made into an array took ~5 ms twice a second on the loop)."""

    COLUMNS = 8  # t_s, then measured and predicted of each channel, the estimator's NIS

    def __init__(self, window_s: float = 10.0, capacity: int = 4096) -> None:
        self.window_s = window_s
        self._buf = np.full((capacity, self.COLUMNS), np.nan)
        self._next = 0  # the row the next sample goes to
        self._count = 0  # rows in use (at most the capacity)

    def add(
        self,
        t_s: float,
        meas_ax: float,
        meas_ay: float,
        meas_gz: float,
        pred_ax: float,
        pred_ay: float,
        pred_gz: float,
        nis: float = math.nan,
    ) -> None:
        buf = self._buf
        if self._count and t_s < buf[self._next - 1, 0]:  # the robot's clock went back (a reboot)
            self.clear()
        if self._count == len(buf) and buf[self._next, 0] >= t_s - self.window_s:
            self._grow()  # the row to overwrite is still inside the window
            buf = self._buf
        buf[self._next] = (t_s, meas_ax, pred_ax, meas_ay, pred_ay, meas_gz, pred_gz, nis)
        self._next = (self._next + 1) % len(buf)
        self._count = min(self._count + 1, len(buf))

    def _grow(self) -> None:
        old = self._buf
        rows = np.concatenate([old[self._next :], old[: self._next]])  # oldest first
        self._buf = np.full((2 * len(old), self.COLUMNS), np.nan)
        self._buf[: len(rows)] = rows
        self._next = len(rows)
        self._count = len(rows)

    def clear(self) -> None:
        self._buf[:] = np.nan
        self._next = 0
        self._count = 0

    def summary(self, faults: tuple[str, ...] = ()) -> stream.Fidelity | None:
        if self._count < 2:
            return None
        buf = self._buf
        last_t = buf[self._next - 1, 0]
        a = buf[buf[:, 0] >= last_t - self.window_s]
        return stream.Fidelity(
            window_s=self.window_s,
            accel_x=channel_metrics(a[:, 1], a[:, 2]),
            accel_y=channel_metrics(a[:, 3], a[:, 4]),
            yaw_rate=channel_metrics(a[:, 5], a[:, 6]),
            consistency=consistency(a[:, 7], faults),
        )


def consistency(nis: np.ndarray, faults: tuple[str, ...]) -> stream.Consistency | None:
    """The mean NIS of the window against its chi-square 95% band (``model.estimator``)."""
    v = nis[np.isfinite(nis)]
    if len(v) < 10:
        return None
    lo, hi = nis_band(len(v), dof=3)
    mean = float(v.mean())
    verdict: Literal["consistent", "model mismatch", "overconfident noise"] = (
        "model mismatch" if mean > hi else "overconfident noise" if mean < lo else "consistent"
    )
    return stream.Consistency(
        samples=len(v), mean_nis=round(mean, 3), lo=round(lo, 3), hi=round(hi, 3), verdict=verdict, faults=list(faults)
    )
