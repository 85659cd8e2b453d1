"""Opening a link URL as a pyserial port, and finding ports (``serial.tools.list_ports``)."""

from __future__ import annotations

import serial
from serial.tools import list_ports

from app.link.url import LinkUrl

SIM_PACKAGE = "app.link.sim"
READ_TIMEOUT_S = 0.05


def register_sim() -> None:
    """Let ``serial.serial_for_url`` open ``sim://`` (pyserial imports app.link.sim.protocol_sim).

    The handler is imported here first: pyserial would report an ImportError inside it only
    as "protocol 'sim' not known".
    """
    import app.link.sim.protocol_sim  # noqa: F401

    if SIM_PACKAGE not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append(SIM_PACKAGE)


def open_port(url: LinkUrl) -> serial.SerialBase:
    """Open the port behind ``url``; raises serial.SerialException (or OSError) if it cannot."""
    register_sim()
    return serial.serial_for_url(url.target, baudrate=url.baud, timeout=READ_TIMEOUT_S,
                                 write_timeout=1.0, exclusive=True if url.kind == "serial" else None)


def list_serial_ports() -> list[dict[str, str]]:
    """Serial ports this machine has, with the URL to use for each (HC-05s show as rfcomm or
    as "Standard Serial over Bluetooth link" COM ports)."""
    ports = []
    for p in sorted(list_ports.comports(), key=lambda p: p.device):
        ports.append({"device": p.device, "description": p.description or "", "hwid": p.hwid or "",
                      "url": f"serial://{p.device}?baud=57600" if p.device.startswith("/")
                      else f"serial://{p.device}?baud=57600"})
    return ports
