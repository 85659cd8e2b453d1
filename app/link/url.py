"""Link URLs (DESIGN.md "Link URLs"): what to open, at which baud, speaking which format.

- ``sim://`` (the default): the simulated robot; its options follow ``?`` (see
  ``app.link.sim.options``).
- ``serial:///dev/rfcomm0?baud=57600``, ``serial://COM5``, or a bare device path or COM name.
- any other pyserial URL: ``socket://host:port``, ``rfc2217://host:port``, ``loop://``, ...

Options fintwin reads itself, on any URL: ``baud`` (default 57600), ``format`` (``nmea``, the
protocol, or ``csv`` with ``cols``, ``accel``, ``gyro``, ``rate``, ``sep``: a read-only link).
"""

from __future__ import annotations

import re
import urllib.parse
from dataclasses import dataclass

from app.link.csvcodec import CsvFormat, CsvFormatError

DEFAULT_URL = "sim://"
DEFAULT_BAUD = 57600
OUR_KEYS = {"baud", "format", "cols", "accel", "gyro", "rate", "sep"}
BAUDS = (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600, 1000000)


class LinkUrlError(ValueError):
    """A link URL that cannot be used; the message says why and what to write instead."""


@dataclass(frozen=True)
class LinkUrl:
    raw: str
    kind: str              # "sim", "serial" or "pyserial"
    target: str            # what serial.serial_for_url opens
    baud: int
    csv: CsvFormat | None  # set when format=csv: the link is read-only

    @property
    def read_only(self) -> bool:
        return self.csv is not None


def parse(url: str | None) -> LinkUrl:
    raw = (url or DEFAULT_URL).strip()
    if not raw or len(raw) > 2000 or any(ord(ch) < 32 for ch in raw):
        raise LinkUrlError("the link URL is empty, too long or holds control characters")
    scheme, sep, rest = raw.partition("://")
    if not sep:
        if re.fullmatch(r"(?i)COM\d+|/dev/[\w./-]+|/[\w./-]+", raw.split("?")[0]):
            scheme, rest = "serial", raw
        else:
            raise LinkUrlError(f"{raw!r} is not a link URL: use sim://, serial:///dev/rfcomm0?baud=57600, "
                               "a device path, or a pyserial URL such as socket://host:port")
    scheme = scheme.lower()
    base, _, query = rest.partition("?")
    try:
        pairs = urllib.parse.parse_qsl(query, keep_blank_values=True, strict_parsing=bool(query))
    except ValueError:
        raise LinkUrlError(f"the options of {raw!r} are not of the form key=value&key=value") from None
    ours = {k: v for k, v in pairs if k in OUR_KEYS}
    theirs = [(k, v) for k, v in pairs if k not in OUR_KEYS]
    baud = _baud(ours.get("baud", str(DEFAULT_BAUD)))
    fmt = ours.get("format", "nmea")
    csv = None
    if fmt == "csv":
        try:
            csv = CsvFormat.from_query(ours)
        except CsvFormatError as exc:
            raise LinkUrlError(str(exc)) from None
    elif fmt != "nmea":
        raise LinkUrlError(f"format={fmt!r}: use nmea (the fintwin protocol) or csv")
    if scheme == "sim":
        target = "sim://" + base + ("?" + urllib.parse.urlencode(theirs + [("baud", baud)]))
        return LinkUrl(raw, "sim", target, baud, csv)
    if scheme == "serial":
        device = base
        if re.fullmatch(r"/?COM\d+", device, re.IGNORECASE):
            device = device.lstrip("/")
        elif not re.fullmatch(r"/[\w./-]+", device):
            raise LinkUrlError(f"serial://{base}: name a device, e.g. serial:///dev/rfcomm0 or serial://COM5")
        if theirs:
            raise LinkUrlError(f"serial:// does not take the option {theirs[0][0]!r}")
        return LinkUrl(raw, "serial", device, baud, csv)
    if not re.fullmatch(r"[a-z][a-z0-9+]*", scheme):
        raise LinkUrlError(f"{scheme!r} is not a URL scheme")
    target = f"{scheme}://{base}" + ("?" + urllib.parse.urlencode(theirs) if theirs else "")
    return LinkUrl(raw, "pyserial", target, baud, csv)


def _baud(text: str) -> int:
    try:
        baud = int(text)
    except ValueError:
        raise LinkUrlError(f"baud={text!r}: use a number, e.g. baud=57600") from None
    if baud not in BAUDS:
        raise LinkUrlError(f"baud={baud}: use one of {', '.join(map(str, BAUDS))}")
    return baud
