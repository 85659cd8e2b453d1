"""Live fidelity: how well the prediction tracks the robot over the last seconds.

Fed one sample at a time by the twin (on the event loop); :meth:`FidelityWindow.summary`
computes the RMSE and the correlation of each channel (forward and lateral acceleration,
yaw rate) over the window when the status is built, twice a second.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from app import stream

CHANNELS = ("accel_x", "accel_y", "yaw_rate")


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
    def __init__(self, window_s: float = 10.0) -> None:
        self.window_s = window_s
        self._rows: deque[tuple[float, float, float, float, float, float, float]] = deque()

    def add(self, t_s: float, meas_ax: float, meas_ay: float, meas_gz: float,
            pred_ax: float, pred_ay: float, pred_gz: float) -> None:
        rows = self._rows
        if rows and t_s < rows[-1][0]:          # the robot's clock went back (a reboot)
            rows.clear()
        rows.append((t_s, meas_ax, pred_ax, meas_ay, pred_ay, meas_gz, pred_gz))
        while rows and rows[0][0] < t_s - self.window_s:
            rows.popleft()

    def clear(self) -> None:
        self._rows.clear()

    def summary(self) -> stream.Fidelity | None:
        if len(self._rows) < 2:
            return None
        a = np.array(self._rows, dtype=np.float64)
        return stream.Fidelity(window_s=self.window_s, accel_x=channel_metrics(a[:, 1], a[:, 2]),
                               accel_y=channel_metrics(a[:, 3], a[:, 4]),
                               yaw_rate=channel_metrics(a[:, 5], a[:, 6]))
