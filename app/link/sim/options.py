"""Options of the simulated robot, read from its URL: ``sim://?seed=3&corrupt=0.01&realtime=0``.

- ``seed``: random seed of noise, bias, corruption (0)
- ``imu``, ``fin``, ``sta``: line rates, Hz (100, 10, 1)
- ``baud``: the UART's baud rate; bytes are paced at baud/10 per second (57600)
- ``noise``: 1 sensor noise, bias and quantisation; 0 exact values (1)
- ``truth``: ``default`` (the default), a fish that differs from the model (thrust efficiency
  0.75, servo lag 40 ms, body drag, the IMU off the centroid; see ``truth.py``), or ``model``,
  the default model itself
- ``truth.SECTION.FIELD``: any model parameter of the truth, as ``--set`` names it:
  ``truth.fin.force_scale=0.6``
- ``servo_response``: 1 the servos follow their commands as second-order systems with a speed
  limit, which the model cannot represent (1 with the default truth, 0 with ``model``)
- ``servo_hz``, ``servo_zeta``, ``servo_rate_dps``: the servos' natural frequency, damping and
  speed limit (6, 0.8, 450)
- ``imu_mount``: 1 the IMU is mounted slightly misaligned (roll 1.5, pitch -2, yaw 2.5 deg),
  which the model cannot represent (1 with the default truth, 0 with ``model``)
- ``corrupt``: probability that a line the robot sends is corrupted on the way (0)
- ``dropout``: drop-out windows start:duration (seconds of robot time), comma-separated (none)
- ``realtime``: 1 robot time is wall time; 0 as fast as the host reads (1)
"""

from __future__ import annotations

import urllib.parse
from dataclasses import dataclass, field

from app.link.sim.truth import ServoResponse, base_params
from model import FishParams, ParameterError
from model.params import parse_assignments


class SimOptionError(ValueError):
    pass


def truth_of(kind: str, overrides: dict) -> FishParams:
    try:
        return base_params(kind).with_overrides(overrides)
    except ParameterError as exc:
        where = exc.field.removeprefix("FishParams.")
        raise SimOptionError(f"sim:// option truth.{where}={exc.value!r}: {exc.allowed}"
                             + (f" ({exc.detail})" if exc.detail else "")) from None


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
    truth_params: FishParams = field(default_factory=FishParams)
    servo: ServoResponse | None = None
    misaligned: bool = False

    @classmethod
    def from_url(cls, url: str) -> SimOptions:
        parts = urllib.parse.urlsplit(url)
        try:
            q = dict(urllib.parse.parse_qsl(parts.query, keep_blank_values=True, strict_parsing=bool(parts.query)))
        except ValueError:
            raise SimOptionError(f"the options of {url!r} are not key=value pairs") from None
        known = {"seed", "imu", "fin", "sta", "baud", "noise", "truth", "corrupt", "dropout", "realtime",
                 "servo_response", "servo_hz", "servo_zeta", "servo_rate_dps", "imu_mount"}
        unknown = sorted(k for k in set(q) - known if not k.startswith("truth."))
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
        try:
            overrides = parse_assignments([(k.removeprefix("truth."), v) for k, v in q.items()
                                           if k.startswith("truth.")])
        except ParameterError as exc:
            raise SimOptionError(f"sim:// option truth.{exc.field}: {exc.allowed}") from None
        params = truth_of(truth, overrides)
        default = truth == "default"
        servo = None
        if flag("servo_response", default):
            servo = ServoResponse(hz=number("servo_hz", 6.0, 0.5, 100.0), zeta=number("servo_zeta", 0.8, 0.05, 5.0),
                                  rate_dps=number("servo_rate_dps", 450.0, 10.0, 5000.0))
        return cls(seed=int(number("seed", 0, 0, 2**32 - 1)), imu_hz=number("imu", 100, 1, 1000),
                   fin_hz=number("fin", 10, 0.1, 100), sta_hz=number("sta", 1, 0.1, 10),
                   baud=int(number("baud", 57600, 1200, 1_000_000)), noise=flag("noise", True), truth=truth,
                   corrupt=number("corrupt", 0.0, 0.0, 1.0), dropouts=tuple(sorted(windows)),
                   realtime=flag("realtime", True), truth_params=params, servo=servo,
                   misaligned=flag("imu_mount", default))

    def in_dropout(self, t_s: float) -> tuple[float, float] | None:
        for start, dur in self.dropouts:
            if start <= t_s < start + dur:
                return start, dur
        return None
