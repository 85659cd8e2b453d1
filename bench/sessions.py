"""Session store speed (issue: sessions). Run: python -m bench.sessions

- sustained recording rate: IMU samples per second the recorder keeps up with (target
  >= 20,000: 200x the robot's rate), while a probe measures how late the event loop runs
  (the live stream's latency lives on that loop);
- a one-hour session at 100 Hz (360,000 samples): open the store, read the session, seek and
  return a 2,000-point chart window, at an arbitrary point and over the whole hour (target
  <= 100 ms); CSV export of the hour (target <= 3 s).
"""

from __future__ import annotations

import asyncio
import contextlib
import statistics
import tempfile
import time
from pathlib import Path

from app.session.schema import PRED_KEYS
from app.testing import synthetic_sample, until
from bench.common import report


async def recording_rate(rate_hz: float = 25_000, seconds: float = 8.0) -> dict[str, float]:
    import dataclasses
    import math

    from app.hub import Hub
    from app.session.recorder import Recorder
    from app.session.store import Store

    store = Store.open(Path(tempfile.mkdtemp()))
    hub = Hub()
    rec = Recorder(store, hub)
    await rec.start("bench", "", "bench://", None, {"variant": "paper", "flags": {}, "params": {}})
    lags: list[float] = []
    stop = False

    async def probe() -> None:
        loop = asyncio.get_running_loop()
        while not stop:
            t = loop.time()
            await asyncio.sleep(0.001)
            lags.append(loop.time() - t - 0.001)

    task = asyncio.create_task(probe())
    template = [synthetic_sample(k / 100.0, math.sin(k / 16), 0.8 * math.sin(k / 16)) for k in range(100)]
    per_tick = int(rate_hz / 100)
    t0 = time.monotonic()
    n = 0
    while time.monotonic() - t0 < seconds:
        for _ in range(per_tick):
            hub.publish(dataclasses.replace(template[n % 100], t_s=100.0 + n / rate_hz))
            n += 1
        await asyncio.sleep(max(0.0, t0 + n / rate_hz - time.monotonic()))
    published_s = time.monotonic() - t0
    with contextlib.suppress(AssertionError):  # report what was written, however far it got
        await until(lambda: rec.written["samples"] >= n, seconds + 30, "the recorder")
    done_s = time.monotonic() - t0
    stop = True
    await task
    written = rec.written["samples"]
    await rec.stop()
    lags.sort()
    return {
        "offered_per_s": round(n / published_s),
        "written_per_s": round(written / done_s),
        "written": written,
        "offered": n,
        "drops": n - written,
        "loop_lag_p50_ms": round(1000 * lags[len(lags) // 2], 3),
        "loop_lag_p99_ms": round(1000 * lags[int(len(lags) * 0.99)], 3),
    }


def one_hour() -> dict[str, float]:
    import math

    from app.session.export import csv_chunks
    from app.session.store import Store, pack_extra

    d = Path(tempfile.mkdtemp())
    store = Store.open(d)
    sid = store.create("one hour", "", "bench://", None, {"variant": "paper", "flags": {}, "params": {}})
    n = 360_000
    t = time.perf_counter()
    with store.connect() as db:
        rows = []
        for k in range(n):
            s = synthetic_sample(k / 100.0, math.sin(k / 16), 0.8 * math.sin(k / 16))
            m, p = s.meas, s.pred
            rows.append(
                (
                    sid,
                    k + 1,
                    s.t_s,
                    k / 100.0,
                    s.phase,
                    *m.accel_m_s2,
                    *m.gyro_rad_s,
                    *p.accel_m_s2,
                    *p.gyro_rad_s,
                    *(getattr(p, key) for key in PRED_KEYS),
                    pack_extra(p.fins_deg, p.fin_force_N),
                )
            )
            if len(rows) == 20_000:
                store.write(db, rows, [], [])
                rows = []
        store.write(db, rows, [], [])
    fill_s = time.perf_counter() - t
    t = time.perf_counter()
    store.finish(sid)
    finish_s = time.perf_counter() - t

    def open_seek_window(t0: float | None, t1: float | None) -> float:
        t = time.perf_counter()
        s2 = Store.open(d)
        s2.get(sid)
        w = s2.window(sid, t0, t1, 2000)
        assert len(w["t_s"]) >= 900
        return time.perf_counter() - t

    seek = [open_seek_window(1800.0, 1820.0) for _ in range(5)]
    full = [open_seek_window(None, None) for _ in range(5)]
    t = time.perf_counter()
    size = sum(len(c) for c in csv_chunks(store, sid))
    csv_s = time.perf_counter() - t
    return {
        "samples": n,
        "fill_s": round(fill_s, 2),
        "finish_and_summaries_s": round(finish_s, 2),
        "open_seek_20s_window_ms": round(1000 * statistics.median(seek), 1),
        "open_full_hour_window_ms": round(1000 * statistics.median(full), 1),
        "csv_export_s": round(csv_s, 2),
        "csv_mb": round(size / 1e6, 1),
        "db_mb": round((d / "fintwin.sqlite").stat().st_size / 1e6, 1),
    }


def main() -> None:
    figures = {
        "recording_25k": asyncio.run(recording_rate(25_000)),
        "recording_60k": asyncio.run(recording_rate(60_000, 6.0)),
        "one_hour_session": one_hour(),
    }
    report("sessions", figures)


if __name__ == "__main__":
    main()
