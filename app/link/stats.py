"""Link statistics: lines per second by type, bytes per second and share of the baud,
rejected lines by reason, round trip from PING/ACK, states and the last error."""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass, field

RATE_WINDOW_S = 2.0


@dataclass
class _Snapshot:
    t: float
    bytes_in: int
    valid: dict[str, int]


@dataclass
class LinkStats:
    baud: int
    valid: dict[str, int] = field(default_factory=dict)
    rejected: dict[str, int] = field(default_factory=dict)
    bytes_in: int = 0
    bytes_out: int = 0
    lines_out: int = 0
    sent: dict[str, int] = field(default_factory=dict)  # lines written, by command (GAIT, PING, ...)
    rtt_last_ms: float | None = None
    rtt_ewma_ms: float | None = None
    rtt_max_ms: float | None = None
    acks_timed_out: int = 0
    reconnects: int = 0
    consumer_lag: int = 0
    last_error: str = ""
    last_line_wall: float | None = None
    _snaps: deque[_Snapshot] = field(default_factory=lambda: deque(maxlen=64))
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def count_in(self, bytes_in: int, valid: dict[str, int], rejected: dict[str, int], got_lines: bool) -> None:
        """Called by the reader with the decoder's cumulative counters after each chunk."""
        now = time.monotonic()
        with self._lock:
            self.bytes_in = bytes_in
            self.valid = dict(valid)
            self.rejected = dict(rejected)
            if got_lines:
                self.last_line_wall = now
            if not self._snaps or now - self._snaps[-1].t >= 0.25:
                self._snaps.append(_Snapshot(now, self.bytes_in, dict(self.valid)))

    def count_out(self, line: bytes) -> None:
        kind = line[1:].split(b",", 1)[0].split(b"*", 1)[0].decode("ascii", "replace")
        with self._lock:
            self.bytes_out += len(line)
            self.lines_out += 1
            self.sent[kind] = self.sent.get(kind, 0) + 1

    def round_trip(self, seconds: float) -> None:
        ms = seconds * 1000.0
        with self._lock:
            self.rtt_last_ms = ms
            self.rtt_ewma_ms = ms if self.rtt_ewma_ms is None else 0.8 * self.rtt_ewma_ms + 0.2 * ms
            self.rtt_max_ms = ms if self.rtt_max_ms is None else max(self.rtt_max_ms, ms)

    def rates(self) -> tuple[dict[str, float], float]:
        """(lines per second by type, bytes per second) over the last RATE_WINDOW_S."""
        now = time.monotonic()
        with self._lock:
            snaps = [s for s in self._snaps if now - s.t <= RATE_WINDOW_S + 0.3]
            current = _Snapshot(now, self.bytes_in, dict(self.valid))
        if not snaps:
            return {}, 0.0
        first = snaps[0]
        span = current.t - first.t
        if span < 0.2:
            return {}, 0.0
        lines = {k: (v - first.valid.get(k, 0)) / span for k, v in current.valid.items()}
        return {k: round(v, 2) for k, v in lines.items()}, (current.bytes_in - first.bytes_in) / span

    def snapshot(self) -> dict[str, object]:
        lines, bps = self.rates()
        with self._lock:
            return {
                "lines_per_s": lines,
                "bytes_per_s": round(bps, 1),
                "baud_share": round(bps * 10 / self.baud, 4) if self.baud else None,
                "valid": dict(self.valid),
                "rejected": dict(self.rejected),
                "bytes_in": self.bytes_in,
                "bytes_out": self.bytes_out,
                "lines_out": self.lines_out,
                "sent": dict(self.sent),
                "rtt_ms": None if self.rtt_last_ms is None else round(self.rtt_last_ms, 2),
                "rtt_ewma_ms": None if self.rtt_ewma_ms is None else round(self.rtt_ewma_ms, 2),
                "rtt_max_ms": None if self.rtt_max_ms is None else round(self.rtt_max_ms, 2),
                "acks_timed_out": self.acks_timed_out,
                "reconnects": self.reconnects,
                "consumer_lag": self.consumer_lag,
                "last_error": self.last_error,
                "silent_s": None if self.last_line_wall is None else round(time.monotonic() - self.last_line_wall, 2),
            }
