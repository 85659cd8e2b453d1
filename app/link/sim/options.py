"""Options of the simulated robot, read from its URL: ``sim://?seed=3&corrupt=0.01&realtime=0``.

| option | meaning | default |
| --- | --- | --- |
| seed | random seed of noise, bias, corruption | 0 |
| imu, fin, sta | line rates, Hz | 100, 10, 1 |
| baud | the UART's baud rate (bytes are paced at baud/10 per second) | 57600 |
| noise | 1: sensor noise, bias and quantisation; 0: exact values | 1 |
| truth | default: a fish that differs from the model (thrust efficiency 0.75, servo lag 40 ms, body drag); model: the default model itself | default |
| corrupt | probability that a line the robot sends is corrupted on the way | 0 |
| dropout | drop-out windows start:duration (seconds of robot time), comma-separated | none |
| realtime | 1: robot time is wall time; 0: as fast as the host reads | 1 |
"""

from __future__ import annotations

import urllib.parse
from dataclasses import dataclass


class SimOptionError(ValueError):
    pass


@dataclass(frozen=True)
class SimOptions:
    seed: int = 0
    imu_hz: float = 100.0
    fin_hz: float = 10.0
    sta_hz: float = 1.0
    baud: int = 57600
    noise: bool = True
    truth: str = "default"
    corrupt: float = 0.0
    dropouts: tuple[tuple[float, float], ...] = ()
    realtime: bool = True

    @classmethod
    def from_url(cls, url: str) -> SimOptions:
        parts = urllib.parse.urlsplit(url)
        try:
            q = dict(urllib.parse.parse_qsl(parts.query, keep_blank_values=True, strict_parsing=bool(parts.query)))
        except ValueError:
            raise SimOptionError(f"the options of {url!r} are not key=value pairs") from None
        known = {"seed", "imu", "fin", "sta", "baud", "noise", "truth", "corrupt", "dropout", "realtime"}
        unknown = sorted(set(q) - known)
        if unknown:
            raise SimOptionError(f"sim:// has no option {unknown[0]!r} (options: {', '.join(sorted(known))})")

        def number(key: str, default: float, lo: float, hi: float) -> float:
            try:
                x = float(q.get(key, default))
            except ValueError:
                raise SimOptionError(f"sim:// option {key}={q[key]!r} must be a number") from None
            if not lo <= x <= hi:
                raise SimOptionError(f"sim:// option {key}={x:g} must be within {lo:g}-{hi:g}")
            return x

        def flag(key: str, default: bool) -> bool:
            v = q.get(key, "1" if default else "0").lower()
            if v not in ("0", "1", "true", "false", "on", "off"):
                raise SimOptionError(f"sim:// option {key}={v!r} must be 0 or 1")
            return v in ("1", "true", "on")

        truth = q.get("truth", "default")
        if truth not in ("default", "model"):
            raise SimOptionError("sim:// option truth must be 'default' or 'model'")
        windows = []
        for item in filter(None, q.get("dropout", "").split(",")):
            try:
                start, dur = (float(x) for x in item.split(":"))
            except ValueError:
                raise SimOptionError(f"sim:// dropout {item!r}: write start:duration in seconds") from None
            if start < 0 or not 0 < dur <= 3600:
                raise SimOptionError(f"sim:// dropout {item!r}: start >= 0 and 0 < duration <= 3600 s")
            windows.append((start, dur))
        return cls(seed=int(number("seed", 0, 0, 2**32 - 1)), imu_hz=number("imu", 100, 1, 1000),
                   fin_hz=number("fin", 10, 0.1, 100), sta_hz=number("sta", 1, 0.1, 10),
                   baud=int(number("baud", 57600, 1200, 1_000_000)), noise=flag("noise", True), truth=truth,
                   corrupt=number("corrupt", 0.0, 0.0, 1.0), dropouts=tuple(sorted(windows)),
                   realtime=flag("realtime", True))

    def in_dropout(self, t_s: float) -> tuple[float, float] | None:
        for start, dur in self.dropouts:
            if start <= t_s < start + dur:
                return start, dur
        return None
