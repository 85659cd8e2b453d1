"""pyserial URL handler for ``sim://``: the simulated robot as a serial port.

pyserial finds this module because ``app.link.transport`` appends ``app.link.sim`` to
``serial.protocol_handler_packages``; ``serial.serial_for_url("sim://?seed=1")`` then opens
it. One robot lives per URL for the life of the process, as a real robot stays powered when
the Bluetooth link drops: closing and reopening the port reconnects to the same robot, which
kept swimming (or went to FAILSAFE) meanwhile.

Time: with ``realtime=1`` robot time is wall time since the robot was made and bytes become
readable at the baud rate's pace; with ``realtime=0`` robot time moves only as the host
reads (50 ms of robot time per read that finds nothing waiting), as fast as the host allows.
"""

from __future__ import annotations

import threading
import time

from serial.serialutil import PortNotOpenError, SerialBase, SerialException

from app.link.sim.options import SimOptionError, SimOptions
from app.link.sim.robot import SimRobot, make_truth

FAST_STEP_S = 0.05


class _Host:
    """A robot and its clock, shared by the ports opened on one URL."""

    def __init__(self, opts: SimOptions) -> None:
        self.opts = opts
        warm_up(opts)
        self.robot = SimRobot(opts)
        self.lock = threading.Lock()
        self.t0 = time.monotonic()
        self.attached = False
        self.opened_before = False

    def now(self) -> float:
        return time.monotonic() - self.t0 if self.opts.realtime else self.robot.t


def warm_up(opts: SimOptions) -> None:
    """Sense once with a throwaway truth of the same kind, so that its compiled code is built
    (a fresh install: about 25 s for ``parametric``) or loaded from numba's cache before the
    robot says HELLO (the MuJoCo truth compiles its MJCF in milliseconds). A robot that compiled
    on its first lines would leave the host's first command unanswered while the link said up;
    this way the link says connecting until the robot can answer."""
    make_truth(opts, noise=False).sense(0.02)


_hosts: dict[str, _Host] = {}
_hosts_lock = threading.Lock()


def robot_for(url: str) -> SimRobot | None:
    """The robot behind ``url`` if one was opened (for tests and benches). Its port's reader
    thread steps it: to read its truth from another thread use :func:`truth_state`."""
    host = _hosts.get(url)
    return None if host is None else host.robot


def truth_state(url: str) -> dict[str, float] | None:
    """The truth's own state (:meth:`SimRobot.truth_state`) of the robot behind ``url``, read
    under the lock its port steps it with (safe from any thread: tests and benches only)."""
    host = _hosts.get(url)
    if host is None:
        return None
    with host.lock:
        return host.robot.truth_state()


class Serial(SerialBase):  # type: ignore[misc]  # pyserial has no type stubs
    """The simulated robot behind the pyserial API (read, write, in_waiting, timeouts)."""

    def open(self) -> None:
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        if self.is_open:  # type: ignore[has-type]
            raise SerialException("Port is already open.")
        url = str(self._port)
        try:
            opts = SimOptions.from_url(url)
        except SimOptionError as exc:
            raise SerialException(str(exc)) from None
        with _hosts_lock:
            host = _hosts.get(url)
            if host is None:
                host = _hosts[url] = _Host(opts)
        with host.lock:
            if host.attached:
                raise SerialException(f"{url} is already open (one host at a time)")
            t = host.now()
            window = opts.in_dropout(t)
            if window is not None:
                if opts.realtime:
                    raise SerialException(
                        f"could not open {url}: the robot is out of reach "
                        f"(drop-out {window[0]:g}-{window[0] + window[1]:g} s)"
                    )
                t = window[0] + window[1]  # simulated time: the drop-out passes at once
            if host.opened_before:
                host.robot.catch_up(t)  # the robot went on while no host listened
            host.attached = True
            host.opened_before = True
        self._host = host
        self._failed = False
        self.is_open = True

    def _reconfigure_port(self) -> None:
        pass

    def close(self) -> None:
        host = getattr(self, "_host", None)
        if self.is_open and host is not None:
            with host.lock:
                host.attached = False
        self.is_open = False

    # --- helpers --------------------------------------------------------------------------
    def _check(self, host: _Host, t: float) -> None:
        window = host.opts.in_dropout(t)
        if window is not None:
            self._failed = True
            raise SerialException(f"the Bluetooth link dropped (drop-out at {window[0]:g} s for {window[1]:g} s)")

    def _advance(self, host: _Host) -> int:
        """Run the robot to now; return the bytes waiting. Call with the lock held."""
        robot = host.robot
        if host.opts.realtime:
            t = host.now()
            self._check(host, t)
            robot.advance(t)
            return robot.uart.ready(t)
        waiting = robot.uart.ready(robot.t)
        if waiting == 0:
            target = robot.t + FAST_STEP_S
            window = next((w for w in host.opts.dropouts if robot.t < w[0] <= target), None)
            if window is not None:
                robot.advance(window[0])
                self._check(host, window[0])
            robot.advance(target)
            waiting = robot.uart.ready(robot.t)
        return waiting

    @property
    def in_waiting(self) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        host = self._host
        with host.lock:
            return self._advance(host)

    def read(self, size: int = 1) -> bytes:
        if not self.is_open:
            raise PortNotOpenError()
        if self._failed:
            raise SerialException("the Bluetooth link dropped")
        host = self._host
        out = bytearray()
        deadline = None if self._timeout is None else time.monotonic() + self._timeout
        while len(out) < size:
            with host.lock:
                self._advance(host)
                robot = host.robot
                out += robot.uart.pop(robot.t if not host.opts.realtime else host.now(), size - len(out))
                if len(out) >= size or not host.opts.realtime:
                    break
                next_line = robot.uart.next_line_time()
                wake = robot.next_event() if next_line is None else next_line
                wait = max(0.0, wake - host.now())
            if deadline is not None:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                wait = min(wait, left)
            time.sleep(min(wait, 0.05) + 1e-4)
        return bytes(out)

    def write(self, data: bytes) -> int:
        if not self.is_open:
            raise PortNotOpenError()
        host = self._host
        data = bytes(data)
        with host.lock:
            t = host.now()
            if host.opts.realtime:
                self._check(host, t)
            host.robot.advance(t)
            host.robot.receive(data, t)
        return len(data)

    def reset_input_buffer(self) -> None:
        if not self.is_open:
            raise PortNotOpenError()
        host = self._host
        with host.lock:
            self._advance(host)
            robot = host.robot
            robot.uart.pop(robot.t, 1 << 30)

    def reset_output_buffer(self) -> None:
        pass

    def flush(self) -> None:
        pass

    @property
    def out_waiting(self) -> int:
        return 0
