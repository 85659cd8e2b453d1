"""Link URLs (docs/protocol.md, "Link URLs"): what to open, at which baud, speaking which format.

- ``sim://`` (the default): the simulated robot; its options follow ``?`` (see
  ``app.link.sim.options``).
- ``serial:///dev/rfcomm0?baud=57600``, or a bare device path; on Windows ``serial://COM5`` or
  a bare COM name (elsewhere ``COM5`` is refused: pyserial would open a file ``./COM5``).
- any other pyserial URL: ``socket://host:port``, ``rfc2217://host:port``, ``loop://``, ...

Options fintwin reads itself, on any URL: ``baud`` (default 57600), ``format`` (``nmea``, the
protocol, or ``csv`` with ``cols``, ``accel``, ``gyro``, ``rate``, ``sep``: a read-only link).
"""

from __future__ import annotations

import importlib.util
import ipaddress
import os
import re
import stat
import urllib.parse
from collections.abc import Iterable
from dataclasses import dataclass

from app.link.csvcodec import CsvFormat, CsvFormatError

DEFAULT_URL = "sim://"
DEFAULT_BAUD = 57600
OUR_KEYS = {"baud", "format", "cols", "accel", "gyro", "rate", "sep"}
WINDOWS = os.name == "nt"  # COM names are ports there only
BAUDS = (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600, 1000000)


class LinkUrlError(ValueError):
    """A link URL that cannot be used; the message says why and what to write instead."""


@dataclass(frozen=True)
class LinkUrl:
    raw: str
    kind: str  # "sim", "serial" or "pyserial"
    target: str  # what serial.serial_for_url opens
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
            raise LinkUrlError(
                f"{raw!r} is not a link URL: use sim://, serial:///dev/rfcomm0?baud=57600, "
                "a device path, or a pyserial URL such as socket://host:port"
            )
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
        from app.link.sim.options import SimOptionError, SimOptions

        try:
            SimOptions.from_url(target)  # a bad option (or truth.*) is refused here, with why
        except SimOptionError as exc:
            raise LinkUrlError(str(exc)) from None
        return LinkUrl(raw, "sim", target, baud, csv)
    if scheme == "serial":
        device = base
        if re.fullmatch(r"/?COM\d+", device, re.IGNORECASE):
            if not WINDOWS:
                raise LinkUrlError(
                    f"{device.lstrip('/')} is a Windows port name: on this machine name the device, "
                    "e.g. /dev/ttyUSB0 or /dev/rfcomm0 (GET /api/ports lists them)"
                )
            device = device.lstrip("/")
        elif not re.fullmatch(r"/[\w./-]+", device):
            raise LinkUrlError(f"serial://{base}: name a device, e.g. serial:///dev/rfcomm0 or serial://COM5")
        if theirs:
            raise LinkUrlError(f"serial:// does not take the option {theirs[0][0]!r}")
        return LinkUrl(raw, "serial", device, baud, csv)
    if not re.fullmatch(r"[a-z][a-z0-9+]*", scheme):
        raise LinkUrlError(f"{scheme!r} is not a URL scheme")
    if importlib.util.find_spec(f"serial.urlhandler.protocol_{scheme}") is None:
        raise LinkUrlError(
            f"{scheme}:// is not a link URL scheme: use sim://, serial://DEVICE, socket://HOST:PORT, "
            "rfc2217://HOST:PORT or another pyserial URL"
        )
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


# --- the rule for URLs that come from the network ----------------------------------------------
# Serial names a robot's port has: USB and on-board UARTs, Bluetooth RFCOMM, macOS call-out
# devices, Windows COM ports. Not /dev/tty (the server's own terminal), the virtual consoles
# (/dev/tty0-63) or pseudo-terminals (/dev/pts/N: someone's shell).
SERIAL_NAME = re.compile(r"/dev/tty[A-Za-z][A-Za-z0-9_]*|/dev/rfcomm\d+|/dev/cu\.[A-Za-z0-9_.-]+|COM\d+", re.I)
NETWORK_RULE = (
    "from the API and the dashboard a link is sim://, a serial port (/dev/tty*, /dev/rfcomm*, "
    "/dev/cu.*, COMn, or one GET /api/ports lists), or socket:// or rfc2217:// to this machine "
    "(or a host the server was started with --link-host); fintwin serve --link takes any URL"
)


def check_from_network(url: LinkUrl, link_hosts: Iterable[str] = (), ports: Iterable[str] = ()) -> None:
    """Refuse (LinkUrlError naming the rule) a link URL that a request may not open: anything
    but the simulated robot, a serial port, or a socket to loopback or to ``link_hosts``.
    Decided from the URL alone (and, for a serial name, whether that device is a character
    device), before anything is opened; the reason never says whether another path exists."""
    if url.kind == "sim":
        return
    if url.kind == "serial":
        device = url.target
        if not (SERIAL_NAME.fullmatch(device) or device in set(ports)):
            raise LinkUrlError(f"{device!r} is not a serial port name: {NETWORK_RULE}")
        if device.startswith("/"):
            try:
                mode = os.stat(device).st_mode
            except OSError:
                return  # a port that is not there (yet): the link says so, and retries
            if not stat.S_ISCHR(mode):
                raise LinkUrlError(f"{device} is not a serial device: {NETWORK_RULE}")
        return
    scheme, _, rest = url.target.partition("://")
    if scheme not in ("socket", "rfc2217"):
        raise LinkUrlError(f"{scheme}:// links are not allowed: {NETWORK_RULE}")
    address, _, query = rest.partition("?")
    if query:
        raise LinkUrlError(f"{scheme}:// takes no options from the network: {NETWORK_RULE}")
    parts = urllib.parse.urlsplit(f"//{address}")
    try:
        host, port = parts.hostname, parts.port
    except ValueError:
        host, port = None, None
    if not host or port is None or not 0 < port < 65536 or parts.path or parts.username or parts.password:
        raise LinkUrlError(f"{scheme}://{address}: write {scheme}://HOST:PORT")
    allowed = {h.strip().lower() for h in link_hosts}
    if not (_is_loopback_host(host) or host.lower() in allowed):
        raise LinkUrlError(f"{scheme}:// to {host} is not allowed: {NETWORK_RULE}")


def _is_loopback_host(host: str) -> bool:
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
