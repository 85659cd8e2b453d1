"""Who may command the robot: one client at a time. STOP is never gated."""

from __future__ import annotations

import time
from dataclasses import dataclass


@dataclass(frozen=True)
class Holder:
    client_id: str
    label: str
    since_wall_s: float

    def as_dict(self) -> dict[str, object]:
        return {"client_id": self.client_id, "label": self.label, "since_wall_s": self.since_wall_s}


class ControlHeld(Exception):
    def __init__(self, holder: Holder) -> None:
        super().__init__(f"control is held by {holder.label or holder.client_id}: take control first")
        self.holder = holder


class Control:
    def __init__(self) -> None:
        self.holder: Holder | None = None

    def take(self, client_id: str, label: str = "", force: bool = False) -> Holder:
        """Take control; refused while another client holds it, unless ``force``."""
        if self.holder is not None and self.holder.client_id != client_id and not force:
            raise ControlHeld(self.holder)
        self.holder = Holder(client_id, label or client_id[:8], time.time())
        return self.holder

    def release(self, client_id: str) -> bool:
        if self.holder is not None and self.holder.client_id == client_id:
            self.holder = None
            return True
        return False

    def check(self, client_id: str | None) -> None:
        """Commands need control, or nobody holding it (a script with curl)."""
        if self.holder is not None and self.holder.client_id != client_id:
            raise ControlHeld(self.holder)

    def as_dict(self) -> dict[str, object]:
        return {"holder": None if self.holder is None else self.holder.as_dict()}
