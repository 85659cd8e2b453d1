"""A session recorded from synthetic, known signals through the real hub and recorder."""

from __future__ import annotations

import asyncio
import math

import numpy as np

from app import stream
from app.hub import Hub
from app.session.recorder import Recorder
from app.session.store import Store
from app.testing import synthetic_sample

GAIT = {
    "freq_hz": 1.0,
    "tr_pwr": 0.3,
    "tr_rec": 0.5,
    "gamma0_deg": 0.0,
    "gamma1_deg": 90.0,
    "beta_pwr_deg": 90.0,
    "beta_rec_deg": 0.0,
    "scale_left": 1.0,
    "scale_right": 1.0,
    "stroke_plane_deg": 0.0,
}
RATE = 100.0


def meas_ax(t):
    return 0.5 * np.sin(2 * np.pi * t)  # phase-locked at 1 Hz


def pred_ax(t):
    return 0.4 * np.sin(2 * np.pi * t)


def sample(t, robot_t0=100.0, meas_x=None, source="live"):
    ax = float(meas_ax(t)) if meas_x is None else meas_x
    return synthetic_sample(t, ax, float(pred_ax(t)), robot_t0, source)


def record(
    store: Store,
    seconds: float = 10.0,
    peak_at: float | None = None,
    name: str = "synthetic",
    change_at: float | None = None,
) -> int:
    """Record ``seconds`` of samples (100 Hz), fins (10 Hz) and a gait's command and ack; with
    ``change_at``, a second gait (0.5 Hz) acked then, after which the measured ax is 1 higher."""

    async def run() -> int:
        hub = Hub()
        rec = Recorder(store, hub)
        sid = await rec.start(
            name,
            "notes",
            "sim://?test",
            {"firmware": "x", "protocol": 1, "imu_rate_hz": 100},
            {"variant": "paper", "flags": {}, "params": {}},
        )
        hub.publish(stream.AckEvent(source="live", wall_s=1.0, command="GAIT", seq=1, t_effective_s=100.0, gait=GAIT))
        n = int(seconds * RATE)
        for k in range(n):
            t = k / RATE
            spike = peak_at is not None and abs(t - peak_at) < 1e-9  # one spike: decimation must keep it
            if change_at is not None and k == round(change_at * RATE):
                hub.publish(
                    stream.AckEvent(
                        source="live",
                        wall_s=2.0,
                        command="GAIT",
                        seq=2,
                        t_effective_s=100.0 + t,
                        gait={**GAIT, "freq_hz": 0.5},
                    )
                )
            after = change_at is not None and k >= round(change_at * RATE)
            hub.publish(sample(t, meas_x=7.5 if spike else (1.0 + float(meas_ax(t)) if after else None)))
            if k % 10 == 0:
                hub.publish(
                    stream.Fins(
                        t_s=100.0 + t,
                        source="live",
                        cycle=int(t),
                        left_deg=[0.0, 45.0 * math.sin(t), -90.0],
                        right_deg=[0.0, -45.0, -90.0],
                    )
                )
            if k % 200 == 0:
                await asyncio.sleep(0)
            if k == 5:  # a replayed sample is never recorded
                hub.publish(sample(0.0, robot_t0=0.0, source="replay"))
        await rec.stop()
        return sid

    return asyncio.run(run())
