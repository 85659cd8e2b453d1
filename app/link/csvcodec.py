"""Plain comma-separated numbers from a robot with its own firmware (read-only links).

The URL names the columns and the units, e.g.
``serial:///dev/ttyUSB0?format=csv&cols=t_ms,ax,ay,az,gx,gy,gz&accel=g&gyro=dps``. Columns:
``t_ms``, ``t_s`` or ``t_us`` (the robot's clock; without one, samples are spaced at
``rate`` Hz), ``ax ay az`` (accelerometer), ``gx gy gz`` (gyro), ``phase`` (per mille, -1 for
none) and ``_`` (ignored). Missing sensor columns read 0. Lines that are not numbers (a
header, a debug print) count as ``unknown_type``; a wrong column count or a non-number as
``bad_field``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from app.link.codec import REASONS
from app.link.messages import Imu

KNOWN_COLUMNS = ("t_ms", "t_s", "t_us", "ax", "ay", "az", "gx", "gy", "gz", "phase", "_")
ACCEL_UNITS = {"m/s2": 1.0, "ms2": 1.0, "mm/s2": 1e-3, "mms2": 1e-3, "g": 9.80665, "mg": 9.80665e-3}
GYRO_UNITS = {
    "rad/s": 1.0,
    "rads": 1.0,
    "dps": math.pi / 180.0,
    "deg/s": math.pi / 180.0,
    "mdps": math.pi / 180e3,
    "mrad/s": 1e-3,
}
MAX_CSV_LINE = 256


class CsvFormatError(ValueError):
    pass


@dataclass(frozen=True)
class CsvFormat:
    columns: tuple[str, ...]
    accel: str = "m/s2"
    gyro: str = "rad/s"
    rate_hz: float = 100.0
    sep: str = ","

    def __post_init__(self) -> None:
        bad = [c for c in self.columns if c not in KNOWN_COLUMNS]
        if bad:
            raise CsvFormatError(f"unknown column {bad[0]!r} in cols: use {', '.join(KNOWN_COLUMNS)}")
        if not any(c in self.columns for c in ("ax", "ay", "az", "gx", "gy", "gz")):
            raise CsvFormatError("cols must name at least one sensor column (ax ay az gx gy gz)")
        if sum(c in self.columns for c in ("t_ms", "t_s", "t_us")) > 1:
            raise CsvFormatError("cols may name one time column (t_ms, t_s or t_us)")
        if self.accel not in ACCEL_UNITS:
            raise CsvFormatError(f"accel={self.accel!r}: use one of {', '.join(ACCEL_UNITS)}")
        if self.gyro not in GYRO_UNITS:
            raise CsvFormatError(f"gyro={self.gyro!r}: use one of {', '.join(GYRO_UNITS)}")
        if not 0 < self.rate_hz <= 10000:
            raise CsvFormatError("rate must be within 0-10000 Hz")

    @classmethod
    def from_query(cls, q: dict[str, str]) -> CsvFormat:
        cols = q.get("cols")
        if not cols:
            raise CsvFormatError("format=csv needs cols=..., e.g. cols=t_ms,ax,ay,az,gx,gy,gz")
        sep = {"comma": ",", "semicolon": ";", "tab": "\t", "space": " "}.get(q.get("sep", "comma"))
        if sep is None:
            raise CsvFormatError("sep must be comma, semicolon, tab or space")
        try:
            rate = float(q.get("rate", 100))
        except ValueError:
            raise CsvFormatError("rate must be a number of Hz") from None
        return cls(tuple(c.strip() for c in cols.split(",")), q.get("accel", "m/s2"), q.get("gyro", "rad/s"), rate, sep)


class CsvDecoder:
    """Bytes in, :class:`Imu` out, with the same counters as the protocol's Decoder."""

    def __init__(self, fmt: CsvFormat) -> None:
        self.fmt = fmt
        self.valid: dict[str, int] = {}
        self.rejected: dict[str, int] = dict.fromkeys(REASONS, 0)
        self.bytes_in = 0
        self._buf = b""
        self._n = 0
        self._index = {c: i for i, c in enumerate(fmt.columns) if c != "_"}
        self._ka = ACCEL_UNITS[fmt.accel]
        self._kg = GYRO_UNITS[fmt.gyro]
        self._sep = fmt.sep.encode()
        self._t0: float | None = None

    def feed(self, data: bytes) -> list[Imu]:
        self.bytes_in += len(data)
        buf = self._buf + data
        *lines, self._buf = buf.split(b"\n")
        if len(self._buf) > MAX_CSV_LINE:
            self.rejected["too_long"] += 1
            self._buf = b""
        out = []
        for raw in lines:
            m = self._line(raw.strip())
            if m is not None:
                out.append(m)
        return out

    def _line(self, raw: bytes) -> Imu | None:
        if not raw:
            return None
        if len(raw) > MAX_CSV_LINE:
            self.rejected["too_long"] += 1
            return None
        parts = raw.split(self._sep) if self._sep != b" " else raw.split()
        try:
            values = [float(p) for p in parts]
        except ValueError:
            # a header or a debug print: not a data line at all
            key = "bad_field" if any(_is_number(p) for p in parts) else "unknown_type"
            self.rejected[key] += 1
            return None
        if len(values) != len(self.fmt.columns) or not all(math.isfinite(v) for v in values):
            self.rejected["bad_field"] += 1
            return None
        ix = self._index

        def get(name: str) -> float:
            return values[ix[name]] if name in ix else 0.0

        if "t_ms" in ix:
            t_s = values[ix["t_ms"]] * 1e-3
        elif "t_us" in ix:
            t_s = values[ix["t_us"]] * 1e-6
        elif "t_s" in ix:
            t_s = values[ix["t_s"]]
        else:
            t_s = self._n / self.fmt.rate_hz
        self._n += 1
        phase = None
        if "phase" in ix and values[ix["phase"]] >= 0:
            phase = min(values[ix["phase"]], 999) * 1e-3
        self.valid["IMU"] = self.valid.get("IMU", 0) + 1
        ka, kg = self._ka, self._kg
        return Imu(
            int(round(t_s * 1000)) % (1 << 32),
            t_s,
            phase,
            get("ax") * ka,
            get("ay") * ka,
            get("az") * ka,
            get("gx") * kg,
            get("gy") * kg,
            get("gz") * kg,
        )

    def reset(self) -> None:
        self._buf = b""


def _is_number(text: bytes) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True
