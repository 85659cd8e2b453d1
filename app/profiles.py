"""Profiles: the model fitted to one robot, kept by name in the data folder.

A profile is a JSON file ``DATA/profiles/NAME.json``: every parameter of the model (the full
``FishParams``), where it came from (the session it was fitted to), when, and the fit's
report. ``fintwin serve --profile NAME``, ``PUT /api/model {"profile": NAME}`` and the
dashboard's model box predict with it. A file that is not a valid profile is refused with
the field at fault named, and nothing changes.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from app.jsoncheck import problem
from model import FishParams, ParameterError
from model.calibrate import BIASES
from model.estimator import EstimatorNoise
from model.params import to_dict

FORMAT = 1
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
MAX_BYTES = 1 << 20


class ProfileError(ValueError):
    """A profile that cannot be used; ``field`` names the part at fault (its HTTP status:
    ``app/statuses.py``)."""

    def __init__(self, field: str, message: str, loc: tuple[str | int, ...] | None = None) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.loc = loc if loc is not None else tuple(field.split("."))  # where in the JSON


class ProfileNotFound(ProfileError):
    pass


class ProfileExists(ProfileError):
    pass


def check_name(name: object) -> str:
    if not isinstance(name, str) or not NAME.fullmatch(name) or name.endswith(".json"):
        raise ProfileError(
            "name",
            f"{str(name)[:64]!r} is not a profile name: 1-64 letters, digits, _ . - (starting with a letter or digit)",
        )
    return name


@dataclass(frozen=True)
class Profile:
    name: str
    params: FishParams
    created_wall: float = field(default_factory=time.time)
    source: dict[str, Any] | None = None  # {"session_id": .., "session_name": .., "link_url": ..}
    fit: dict[str, Any] | None = None  # the fit's report (fintwin sessions fit --json)
    notes: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {
            "fintwin_profile": FORMAT,
            "name": self.name,
            "created_wall": self.created_wall,
            "source": self.source,
            "notes": self.notes,
            "variant": self.params.variant_name,
            "params": to_dict(self.params),
            "fit": self.fit,
        }

    @property
    def biases(self) -> tuple[float, float, float] | None:
        """The IMU biases its fit measured (accel x, accel y: m/s^2; gyro z: rad/s), which the
        live prediction adds and the estimator starts from; None without a fit that has them."""
        fitted = (self.fit or {}).get("fitted") or {}
        try:
            values = tuple(float(fitted[name]["value"]) for name in BIASES)
        except (KeyError, TypeError, ValueError):
            return None
        return (values[0], values[1], values[2]) if all(math.isfinite(v) for v in values) else None

    @property
    def noise(self) -> EstimatorNoise | None:
        """The sensors' white noise its fit measured (``fit.noise``: each channel's noise from the
        residuals' successive differences, the quantisation step as a floor), as the estimator's
        measurement noise (the quantiser's own lsb^2 / 12 taken out: the estimator adds it back);
        None without a fit that has it. The unmodelled accelerations keep their defaults."""
        noise = (self.fit or {}).get("noise") or {}
        try:
            sensor = [float(noise[ch]["sensor_noise"]) for ch in ("accel_x", "accel_y", "yaw_rate")]
        except (KeyError, TypeError, ValueError):
            return None
        if not all(math.isfinite(v) and v > 0 for v in sensor):
            return None
        d = EstimatorNoise()

        def white(total: float, lsb: float) -> float:
            return math.sqrt(max(total**2 - lsb**2 / 12.0, (0.1 * total) ** 2))

        return dataclasses.replace(
            d,
            accel_noise_m_s2=white(0.5 * (sensor[0] + sensor[1]), d.accel_lsb_m_s2),
            gyro_noise_rad_s=white(sensor[2], d.gyro_lsb_rad_s),
        )

    def summary(self) -> dict[str, Any]:
        fitted = (self.fit or {}).get("fitted") or {}  # its shape is checked by parse()
        return {
            "name": self.name,
            "created_wall": self.created_wall,
            "source": self.source,
            "variant": self.params.variant_name,
            "notes": self.notes,
            "fitted": {k: v.get("value") for k, v in fitted.items() if isinstance(v, dict)},
        }


def parse(data: bytes | str | dict[str, Any], name: str | None = None) -> Profile:
    """A profile from its JSON (a file's bytes, or parsed); ProfileError naming the field at fault."""
    if isinstance(data, bytes | str):
        if len(data) > MAX_BYTES:
            raise ProfileError("file", f"is over {MAX_BYTES} bytes: not a profile")
        try:
            data = json.loads(data)
        except (ValueError, UnicodeDecodeError) as exc:
            raise ProfileError("file", f"is not JSON ({exc})") from None
        except RecursionError:
            raise ProfileError("file", "is nested too deeply: not a profile") from None
    if not isinstance(data, dict):
        raise ProfileError("file", "must hold a JSON object")
    found = problem(data)
    if found is not None:  # NaN, infinity, a 401-digit integer, a lone surrogate: at any depth
        loc, msg, _ = found
        where = ".".join(str(x) for x in loc).encode("utf-8", "backslashreplace").decode("utf-8")
        raise ProfileError(where or "file", msg, loc)
    if data.get("fintwin_profile") != FORMAT:
        raise ProfileError("fintwin_profile", f"must be {FORMAT} (is this a fintwin profile?)")
    unknown = sorted(
        set(data) - {"fintwin_profile", "name", "created_wall", "source", "notes", "variant", "params", "fit"}
    )
    if unknown:
        raise ProfileError(unknown[0], "is not a field of a profile")
    prof_name = check_name(name if name is not None else data.get("name"))
    try:
        params = FishParams.from_dict(data.get("params"))  # type: ignore[arg-type]
    except ParameterError as exc:
        where = exc.field.removeprefix("FishParams").lstrip(".")
        raise ProfileError(
            f"params.{where}" if where else "params", f"{exc.allowed}" + (f" ({exc.detail})" if exc.detail else "")
        ) from None
    created = data.get("created_wall", time.time())
    if isinstance(created, bool) or not isinstance(created, int | float) or not 0 <= created < 1e11:
        raise ProfileError("created_wall", "must be a Unix time in seconds")
    for key in ("source", "fit"):
        if data.get(key) is not None and not isinstance(data[key], dict):
            raise ProfileError(key, "must be an object or null")
    fitted = (data.get("fit") or {}).get("fitted")
    if fitted is not None:
        if not isinstance(fitted, dict):
            raise ProfileError("fit.fitted", "must be an object: each fitted parameter's value and ci95")
        for key, item in fitted.items():
            value = item.get("value") if isinstance(item, dict) else item
            if not isinstance(item, dict) or isinstance(value, bool) or not isinstance(value, int | float | None):
                raise ProfileError(
                    f"fit.fitted.{key}",
                    'must be an object {"value": a number or null, "ci95": ...}',
                    ("fit", "fitted", key),
                )
    notes = data.get("notes", "")
    if not isinstance(notes, str) or len(notes) > 10_000:
        raise ProfileError("notes", "must be text of at most 10,000 characters")
    return Profile(prof_name, params, float(created), data.get("source"), data.get("fit"), notes)


class Profiles:
    """The profiles of one data folder."""

    def __init__(self, data_dir: Path) -> None:
        self.dir = Path(data_dir) / "profiles"

    def _path(self, name: str) -> Path:
        return self.dir / f"{check_name(name)}.json"

    def names(self) -> list[str]:
        if not self.dir.is_dir():
            return []
        return sorted(p.stem for p in self.dir.glob("*.json") if NAME.fullmatch(p.stem))

    def list(self) -> list[dict[str, Any]]:
        """Every profile's summary; one that no longer loads as ``{"name", "broken": reason}``."""
        out = []
        for n in self.names():
            try:
                out.append(self.get(n).summary())
            except ProfileError as exc:
                out.append({"name": n, "broken": str(exc)})
            except Exception as exc:  # whatever a file holds, the list answers  # noqa: BLE001
                out.append({"name": n, "broken": f"cannot be read ({type(exc).__name__}: {str(exc)[:200]})"})
        return out

    def get(self, name: str) -> Profile:
        path = self._path(name)
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise ProfileNotFound(
                "name", f"no profile {name!r} (profiles: {', '.join(self.names()) or 'none'})"
            ) from None
        except OSError as exc:
            raise ProfileError("file", f"{path}: {exc.strerror or exc}") from None
        return parse(data, name)

    def save(self, profile: Profile, overwrite: bool = False) -> Path:
        """Write atomically (a temporary file renamed into place)."""
        path = self._path(profile.name)
        if path.exists() and not overwrite:
            raise ProfileExists("name", f"a profile {profile.name!r} exists: delete it first, or choose another name")
        self.dir.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.dir, prefix=".tmp-", suffix=".json")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                json.dump(profile.to_dict(), fh, indent=2, allow_nan=False)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return path

    def delete(self, name: str) -> None:
        path = self._path(name)
        try:
            path.unlink()
        except FileNotFoundError:
            raise ProfileNotFound("name", f"no profile {name!r}") from None
