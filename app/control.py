"""Who may change shared state: one client at a time, by a name the user chose. STOP is never
gated, and viewing, exporting and replaying for oneself need no control.

When nobody holds control, anyone may (a script with curl); once a client holds it, the others
are refused (409, naming the holder) until it releases, disconnects, or is taken over with
``force`` (the dashboard asks first, and the previous holder is told at once).
"""

from __future__ import annotations

import time

from app.stream import ControlState, Holder


class ControlHeld(Exception):
    def __init__(self, holder: Holder) -> None:
        super().__init__(f"control is held by {holder.label}: ask them, or take it over")
        self.holder = holder


class LimitsWidened(Exception):
    """A model or profile change over the network that would let the servos go further or
    faster than the operator's configuration allows (403): the limits the host enforces only
    narrow at run time."""

    def __init__(self, widened: list[str]) -> None:
        super().__init__(
            "the servos' safety limits come from the operator's configuration (fintwin serve "
            "--set/--profile) and cannot be widened over the network: " + "; ".join(widened[:6])
        )
        self.widened = widened


class Control:
    def __init__(self) -> None:
        self.holder: Holder | None = None

    def take(self, client_id: str, label: str = "", force: bool = False) -> tuple[Holder, Holder | None]:
        """Take control; refused while another client holds it, unless ``force``. Returns the
        new holder and the one it replaced (None if it was free or the same client)."""
        previous = self.holder
        if previous is not None and previous.client_id != client_id and not force:
            raise ControlHeld(previous)
        self.holder = Holder(client_id=client_id, label=label or client_id, since_wall_s=round(time.time(), 3))
        return self.holder, (previous if previous is not None and previous.client_id != client_id else None)

    def release(self, client_id: str) -> Holder | None:
        """Release, if ``client_id`` holds control; returns the holder released."""
        if self.holder is not None and self.holder.client_id == client_id:
            holder, self.holder = self.holder, None
            return holder
        return None

    def check(self, client_id: str | None) -> None:
        """Changes to shared state need control, or nobody holding it."""
        if self.holder is not None and self.holder.client_id != client_id:
            raise ControlHeld(self.holder)

    def state(self) -> ControlState:
        return ControlState(holder=self.holder)
