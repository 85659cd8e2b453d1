"""``fintwin monitor URL``: a serial monitor that knows the protocol."""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import sys
import time
from typing import Any

from app.cli.common import CliError
from app.link.codec import frame
from app.link.link import Link, LinkDown, LinkEvent
from app.link.messages import FAULTS, Ack, Fin, Hello, Imu, Status, kind
from app.link.url import LinkUrlError, parse

HELP = "print what a robot link carries, decoded (or raw), and send it protocol lines"


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("monitor", help=HELP, description=HELP)
    p.add_argument("url", nargs="?", default="sim://", help="link URL (default sim://)")
    p.add_argument("--raw", action="store_true", help="print the bytes as they arrive, not decoded lines")
    p.add_argument(
        "--send",
        action="append",
        default=[],
        metavar="LINE",
        help="send a line once the port is open, e.g. '$PING,1' (the checksum is added; repeatable)",
    )
    p.add_argument("--seconds", type=float, default=None, metavar="N", help="stop after N seconds")
    p.add_argument("--json", action="store_true", help="with --seconds: print one JSON summary at the end")
    p.add_argument("--quiet", action="store_true", help="print nothing while running")
    p.set_defaults(run=run)


def framed(text: str) -> bytes:
    """'$PING,1', 'PING,1' or '$PING,1*0A' -> a framed line with a fresh checksum."""
    body = text.strip()
    if body.startswith("$"):
        body = body[1:]
    if "*" in body:
        body = body.split("*", 1)[0]
    if not body or len(body) > 90 or not body.isascii() or any(c in body for c in "$\r\n"):
        raise CliError(f"--send {text!r}: give a protocol line such as '$PING,1'")
    return frame(body)


def describe(m: Any) -> str:
    if isinstance(m, Imu):
        ph = "  -  " if m.phase is None else f"{m.phase:.3f}"
        return (
            f"IMU   t={m.t_s:10.3f} s  phase {ph}  a=({m.ax:+.3f},{m.ay:+.3f},{m.az:+.3f}) m/s^2  "
            f"w=({m.gx:+.4f},{m.gy:+.4f},{m.gz:+.4f}) rad/s"
        )
    if isinstance(m, Fin):
        angles = " ".join(f"{math.degrees(a):+6.1f}" for a in m.angles_rad)
        return f"FIN   t={m.t_s:10.3f} s  cycle {m.cycle}  {angles} deg"
    if isinstance(m, Status):
        batt = "?" if m.battery_v is None else f"{m.battery_v:.2f} V"
        faults = "".join(f"  FAULT: {text}" for bit, text in FAULTS.items() if m.faults & bit)
        return f"STA   t={m.t_s:10.3f} s  {m.state}  battery {batt}  bad lines {m.bad_lines}{faults}"
    if isinstance(m, Ack):
        return f"ACK   seq {m.seq} {'OK ' if m.ok else 'ERR'} t={m.t_s:.3f} s" + (f"  {m.reason}" if m.reason else "")
    if isinstance(m, Hello):
        return f"HELLO {m.firmware} protocol {m.protocol}, IMU at {m.imu_rate_hz} Hz"
    if isinstance(m, LinkEvent):
        return f"-- link {m.state}" + (f": {m.detail}" if m.detail else "")
    return f"{kind(m):5s} {m}"


async def monitor(args: argparse.Namespace) -> dict[str, object]:
    try:
        url = parse(args.url)
    except LinkUrlError as exc:
        raise CliError(str(exc)) from None
    out = sys.stdout
    verbose = not args.quiet and not args.json
    done = asyncio.Event()

    def say(text: str) -> None:
        """Print; a reader that went away (``| head``) ends the monitor, quietly."""
        if done.is_set():
            return
        try:
            out.write(text)
            out.flush()
        except (BrokenPipeError, ValueError):
            done.set()

    def on_bytes(data: bytes) -> None:
        if verbose:
            say(data.decode("ascii", "backslashreplace"))

    imu_times: list[float] = []
    link = Link(url, on_bytes=on_bytes if args.raw else None)
    try:
        await link.start(require_open=True)
    except LinkDown as exc:
        raise CliError(str(exc), code=1) from None
    lines = [framed(s) for s in args.send]
    start = time.monotonic()

    async def consume() -> None:
        async for m in link.messages():
            if isinstance(m, Imu):
                imu_times.append(m.t_s)
            if verbose and not args.raw:
                say(describe(m) + "\n")

    task = asyncio.create_task(consume())
    try:
        for line in lines:
            await link.raw(line)
            if verbose:
                say(f">> {line.decode().strip()}\n")
        timeout = None if args.seconds is None else max(0.0, args.seconds - (time.monotonic() - start))
        try:
            await asyncio.wait_for(done.wait(), timeout)
        except TimeoutError:
            pass
    finally:
        await link.stop()
        await asyncio.sleep(0)
        task.cancel()
    elapsed = time.monotonic() - start
    st = link.stats.snapshot()
    rate = None
    if len(imu_times) > 1 and imu_times[-1] > imu_times[0]:
        rate = (len(imu_times) - 1) / (imu_times[-1] - imu_times[0])
    return {
        "valid": st["valid"],
        "rejected": st["rejected"],
        "bytes": st["bytes_in"],
        "imu_rate_hz": None if rate is None else round(rate, 3),
        "imu_per_wall_s": round(len(imu_times) / elapsed, 3) if elapsed > 0 else None,
        "seconds": round(elapsed, 3),
        "states": link.states,
        "robot": None if link.hello is None else link.hello._asdict(),
    }


def run(args: argparse.Namespace) -> int:
    if args.json and args.seconds is None:
        raise CliError("--json needs --seconds N")
    if args.seconds is not None and not 0 < args.seconds <= 86400:
        raise CliError("--seconds must be within 0-86400")
    try:
        summary = asyncio.run(monitor(args))
    except KeyboardInterrupt:
        return 130
    if args.json:
        print(json.dumps(summary))
    return 0
