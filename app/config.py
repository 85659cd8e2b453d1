"""The server's settings: one frozen value, made by the CLI (or from the environment for
``uvicorn app.main:app``)."""

from __future__ import annotations

import ipaddress
import os
from dataclasses import dataclass
from pathlib import Path

import platformdirs

LOOPBACK_NAMES = {"localhost", "127.0.0.1", "::1"}


def default_data_dir() -> Path:
    return Path(platformdirs.user_data_dir("fintwin", appauthor=False))


def is_loopback(host: str) -> bool:
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class Settings:
    link_url: str = "sim://"
    host: str = "127.0.0.1"
    port: int = 8000
    viser_port: int = 8080
    data_dir: Path = default_data_dir()
    token: str | None = None
    variant: str = "paper"
    record: bool = False
    viser: bool = True
    status_hz: float = 2.0

    @property
    def needs_token(self) -> bool:
        return not is_loopback(self.host)

    @classmethod
    def from_env(cls) -> Settings:
        env = os.environ
        return cls(
            link_url=env.get("FINTWIN_LINK", "sim://"),
            host=env.get("FINTWIN_HOST", "127.0.0.1"),
            port=int(env.get("FINTWIN_PORT", "8000")),
            viser_port=int(env.get("FINTWIN_VISER_PORT", "8080")),
            data_dir=Path(env["FINTWIN_DATA"]) if env.get("FINTWIN_DATA") else default_data_dir(),
            token=env.get("FINTWIN_TOKEN") or None,
            variant=env.get("FINTWIN_VARIANT", "paper"),
            record=env.get("FINTWIN_RECORD", "0") in ("1", "true", "yes"),
            viser=env.get("FINTWIN_VISER", "1") not in ("0", "false", "no"),
        )
