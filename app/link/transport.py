"""Opening a link URL as a pyserial port, and finding ports (``serial.tools.list_ports``)."""

from __future__ import annotations

import serial
from serial.tools import list_ports
from serial.urlhandler import protocol_socket

from app.link.url import DEFAULT_BAUD, LinkUrl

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


class KeepingSocket(protocol_socket.Serial):  # type: ignore[misc]  # pyserial has no type stubs
    """pyserial's ``socket://``, but the bytes that arrive while it connects are kept: its
    ``open()`` ends by flushing the input, which loses a robot's first lines (its HELLO)."""

    _opening = False

    def open(self) -> None:
        self._opening = True
        try:
            super().open()
        finally:
            self._opening = False

    def reset_input_buffer(self) -> None:
        if not self._opening:
            super().reset_input_buffer()


def open_port(url: LinkUrl) -> serial.SerialBase:
    """Open the port behind ``url``; raises serial.SerialException (or OSError) if it cannot."""
    register_sim()
    options = {"baudrate": url.baud, "timeout": READ_TIMEOUT_S, "write_timeout": 1.0}
    if url.target.startswith("socket://"):
        return KeepingSocket(url.target, **options)
    return serial.serial_for_url(url.target, exclusive=True if url.kind == "serial" else None, **options)


def list_serial_ports() -> list[dict[str, str]]:
    """Serial ports this machine has, with the URL to use for each (HC-05s show as rfcomm or
    as "Standard Serial over Bluetooth link" COM ports)."""
    return [
        {
            "device": p.device,
            "description": p.description or "",
            "hwid": p.hwid or "",
            "url": f"serial://{p.device}?baud={DEFAULT_BAUD}",
        }
        for p in sorted(list_ports.comports(), key=lambda p: p.device)
    ]
