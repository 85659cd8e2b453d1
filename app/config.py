"""The server's settings: one class, one place for every default.

``Settings()`` reads ``FINTWIN_*`` environment variables (``uvicorn app.main:app`` uses exactly
that); ``fintwin serve`` passes the options given on its command line as keyword arguments,
which override the environment. The rules that keep the server safe live here too, so every
way of starting the app enforces them: bound beyond loopback, a token is required.
"""

from __future__ import annotations

import ipaddress
from pathlib import Path
from typing import Annotated, Any

import platformdirs
from pydantic import AliasChoices, BeforeValidator, Field, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from model.params import DEFAULT_VARIANT, BuiltInVariant

LOOPBACK_NAMES = frozenset({"localhost", "127.0.0.1", "::1", "[::1]"})
WILDCARD_HOSTS = frozenset({"0.0.0.0", "::", "[::]", ""})  # noqa: S104 - names to recognise, not to bind


def default_data_dir() -> Path:
    return Path(platformdirs.user_data_dir("fintwin", appauthor=False))


def is_loopback(host: str) -> bool:
    """``localhost`` or an address in 127.0.0.0/8 or ::1."""
    host = host.strip().lower()
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def _names(value: Any) -> Any:
    """A list of names from the environment: comma-separated (``a.example,b.example``)."""
    if isinstance(value, str):
        return [v.strip() for v in value.split(",") if v.strip()]
    return value


Names = Annotated[list[str], NoDecode, BeforeValidator(_names)]


class Settings(BaseSettings):
    """Every setting of ``fintwin serve``; ``FINTWIN_<NAME>`` in the environment sets each.

    Each field is the whole rule of its setting: ``fintwin serve`` makes its option from the
    field's name, type, description and default (``app/cli/serve.py``), so a new setting is one
    field here."""

    model_config = SettingsConfigDict(env_prefix="FINTWIN_", frozen=True, extra="forbid", populate_by_name=True)

    link_url: str = Field(
        "sim://",
        validation_alias=AliasChoices("link_url", "FINTWIN_LINK"),
        description="the robot link URL: sim:// (the simulated robot), serial:///dev/rfcomm0?"
        "baud=57600, COM5 (Windows), socket://host:port (any scheme: the operator "
        "is trusted)",
    )
    host: str = Field(
        "127.0.0.1", description="address to bind (127.0.0.1: this machine only); beyond loopback a token is required"
    )
    port: int = Field(8000, ge=0, le=65535, description="dashboard and API port (0: any free port)")
    viser_port: int = Field(8080, ge=0, le=65535, description="3D view port (the next free one if taken)")
    viser: bool = Field(True, description="serve the 3D view")
    data_dir: Path = Field(
        default_factory=default_data_dir,
        validation_alias=AliasChoices("data_dir", "FINTWIN_DATA"),
        description="where sessions and profiles are kept",
    )
    token: str | None = Field(
        None,
        min_length=8,
        max_length=256,
        description="required on every API call and websocket when set; needed with a non-loopback host",
    )
    variant: BuiltInVariant = Field(DEFAULT_VARIANT, description="the prediction's model")
    profile: str | None = Field(None, description="a calibrated profile to predict with (overrides variant)")
    record: bool = Field(False, description="record a session every time the robot connects")
    status_hz: float = Field(2.0, gt=0, le=50, description="status messages per second")
    estimator: bool = Field(
        True,
        description="run the state estimator on every IMU sample (the open-loop prediction runs either way; "
        "off for a slow host at a high IMU rate)",
    )
    refit_s: float = Field(
        10.0,
        ge=0,
        le=3600,
        description="refit the model to the last minute at most this often "
        "while the robot swims, and offer the result (0: never)",
    )
    allowed_hosts: Names = Field(
        default_factory=list, description="another name the server answers to (its Host header), e.g. fish.lab.example"
    )
    link_hosts: Names = Field(
        default_factory=list,
        description="a host that socket:// and rfc2217:// links set from the dashboard may reach (loopback always)",
    )
    max_body_bytes: int = Field(1 << 20, ge=1024, le=1 << 30, description="largest JSON request body")
    max_upload_bytes: int = Field(20 << 20, ge=1024, le=1 << 31, description="largest uploaded file")

    @model_validator(mode="after")
    def _token_beyond_loopback(self) -> Settings:
        if self.needs_token and not self.token:
            raise ValueError(
                f"host {self.host} is reachable from other machines: set a token "
                "(--token or FINTWIN_TOKEN), which every command and websocket will then need"
            )
        return self

    @property
    def needs_token(self) -> bool:
        return not is_loopback(self.host)

    @property
    def wildcard(self) -> bool:
        """Bound to every address of the machine (0.0.0.0 or ::)."""
        return self.host.strip().lower() in WILDCARD_HOSTS
