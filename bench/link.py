"""Link speed (issue: the robot link). Run: python -m bench.link

- decoder throughput, lines per second on one core (target >= 100,000);
- reader CPU share at 1 kHz of IMU lines over a pty (target <= 10% of a core): a separate
  writer process feeds the pty; this process runs a Link on it and counts its own CPU time;
- sim:// CPU share at its default rates, a gait running (target <= 5% of a core): Link and
  simulated robot in this process.
"""

from __future__ import annotations

import asyncio
import os
import resource
import subprocess
import sys
import time
import tty

from app.link.codec import Decoder, encode
from app.link.link import Link
from app.link.messages import Fin, Imu, Status
from app.testing import IMU_WRITER
from bench.common import rate, report, spread, times
from model import Gait


def cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def decoder_lines_per_s() -> dict[str, object]:
    lines = [
        encode(Imu(1000 + i, 0, (i % 1000) / 1000, 0.123, -0.456, 9.81, 0.0012, -0.0034, 0.5678)) for i in range(9000)
    ]
    lines += [encode(Fin(i, 0, 3, (0, 0.5, -1.5, 0, -0.5, -1.5))) for i in range(900)]
    lines += [encode(Status(i, 0, "RUN", 7.9, 0)) for i in range(100)]
    data = b"".join(lines)
    chunks = [data[i : i + 4096] for i in range(0, len(data), 4096)]

    def run() -> None:
        d = Decoder()
        for c in chunks:
            d.feed(c)

    return rate(len(lines), times(run, 7))


async def reader_share_1khz(seconds: float = 8.0) -> dict[str, float]:
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    path = os.ttyname(slave)
    count = 0

    def sink(batch: list) -> None:
        nonlocal count
        count += sum(isinstance(m, Imu) for m in batch)

    link = Link(f"serial://{path}?baud=921600", sink=sink)
    await link.start(require_open=True)
    writer = await asyncio.to_thread(
        subprocess.Popen, [sys.executable, "-c", IMU_WRITER, str(master), "1000", str(seconds + 1)], pass_fds=(master,)
    )
    await asyncio.sleep(1.0)
    c0, n0, t0 = cpu_s(), count, time.monotonic()
    await asyncio.sleep(seconds)
    c1, n1, t1 = cpu_s(), count, time.monotonic()
    await link.stop()
    await asyncio.to_thread(writer.wait)
    os.close(master)
    os.close(slave)
    return {"lines_per_s": round((n1 - n0) / (t1 - t0), 1), "cpu_share": round((c1 - c0) / (t1 - t0), 4)}


async def sim_share(seconds: float = 10.0) -> dict[str, float]:
    link = Link("sim://?seed=1", sink=lambda batch: None)
    await link.start(require_open=True)
    await asyncio.sleep(0.5)
    await link.gait(Gait())
    await asyncio.sleep(1.0)
    c0, t0 = cpu_s(), time.monotonic()
    await asyncio.sleep(seconds)
    c1, t1 = cpu_s(), time.monotonic()
    st = link.status()
    await link.stop()
    return {
        "cpu_share": round((c1 - c0) / (t1 - t0), 4),
        "lines_per_s": st["lines_per_s"],
        "baud_share": st["baud_share"],
    }


def main(runs: int = 3) -> None:
    figures: dict[str, object] = {"decoder_lines_per_s": decoder_lines_per_s()}
    readers = [asyncio.run(reader_share_1khz()) for _ in range(runs)]
    figures["reader_1khz_pty_cpu_share"] = spread([r["cpu_share"] for r in readers], 4)
    figures["reader_1khz_pty_lines_per_s"] = spread([r["lines_per_s"] for r in readers], 1)
    sims = [asyncio.run(sim_share()) for _ in range(runs)]
    figures["sim_default_rates_cpu_share"] = spread([r["cpu_share"] for r in sims], 4)
    report("link", figures)


if __name__ == "__main__":
    main()
