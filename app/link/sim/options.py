"""Options of the simulated robot, read from its URL: ``sim://?seed=3&corrupt=0.01&realtime=0``.

- ``seed``: random seed of noise, bias, corruption (0)
- ``imu``, ``fin``, ``sta``: line rates, Hz (100, 10, 1)
- ``baud``: the UART's baud rate; bytes are paced at baud/10 per second (57600)
- ``noise``: 1 sensor noise, bias and quantisation; 0 exact values (1)
- ``truth``: what the robot's body is:

  - ``mujoco`` (the default; ``default`` says the same): a fish in MuJoCo with physics of its
    own, six degrees of freedom, SG90-class servos and a MuJoCo IMU (``mujoco_truth.py``,
    docs/simulator.md);
  - ``parametric``: the model's own kernels with other parameters (thrust efficiency 0.75, servo
    lag 40 ms, body drag, the IMU off the centroid) plus second-order servos and a misaligned
    IMU (``truth.py``): the truth of tests that need exact recovery of parameters;
  - ``model``: the default model itself.
- ``truth.SECTION.FIELD``: any model parameter of the truth, as ``--set`` names it:
  ``truth.fin.force_scale=0.6`` (with ``mujoco`` the MJCF is made from them: the hull's size and
  mass, the fins' span, chord and pivots, the water; ``fin.force_scale`` scales the fins' fluid
  coefficients, ``servos.lag_s`` delays the commands)
- ``imu_mount``: 1 the IMU is mounted slightly misaligned (roll 1.5, pitch -2, yaw 2.5 deg),
  which the model cannot represent (1 with ``mujoco`` and ``parametric``, 0 with ``model``)
- with ``parametric`` or ``model`` only: ``servo_response`` 1 the servos follow their commands
  as second-order systems with a speed limit (1 with ``parametric``, 0 with ``model``), and
  ``servo_hz``, ``servo_zeta``, ``servo_rate_dps`` their natural frequency, damping and speed
  limit (6, 0.8, 450)
- with ``mujoco`` only, what a lab meets (none by default):

  - ``fin_flex``: a passive hinge about each fin's chord at its root, of this stiffness
    (N m/rad, 0.001-100): the fin bends under load;
  - ``asym``: the left fin's chord (and area) this fraction smaller, -0.5-0.5 (negative: the
    right fin's);
  - ``tether``: a linear drag on the hull's translation, N s/m (0-100);
  - ``wall``: a square tank: four plane walls this far from the start, m (0.1-100, and clear of
    the fish: more than its reach, 0.148 m by default, and 1 cm);
  - ``fault=T:SIDE:FACTOR``: from robot time T s the fin on SIDE (left, right) has FACTOR
    (0-1) of its force (its fluid coefficients scaled), comma-separated for several;
  - ``push=T:DV``: at robot time T s a 50 ms shove changes the surge by about DV m/s (-1-1),
    comma-separated for several
- ``corrupt``: probability that a line the robot sends is corrupted on the way (0)
- ``dropout``: drop-out windows start:duration (seconds of robot time), comma-separated (none)
- ``realtime``: 1 robot time is wall time; 0 as fast as the host reads (1)
"""

from __future__ import annotations

import math
import urllib.parse
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from app.link.sim import mujoco_truth
from app.link.sim.mujoco_truth import Knobs
from app.link.sim.truth import ServoResponse, base_params
from model import FishParams, ParameterError
from model.params import parse_assignments


class SimOptionError(ValueError):
    pass


TRUTHS = ("mujoco", "parametric", "model")
MUJOCO_KNOBS = ("fin_flex", "asym", "tether", "wall", "fault", "push")
SERVO_OPTIONS = ("servo_response", "servo_hz", "servo_zeta", "servo_rate_dps")


def truth_of(kind: str, overrides: dict[str, Any]) -> FishParams:
    try:
        return (mujoco_truth.base_params() if kind == "mujoco" else base_params(kind)).with_overrides(overrides)
    except ParameterError as exc:
        where = exc.field.removeprefix("FishParams.")
        raise SimOptionError(
            f"sim:// option truth.{where}={exc.value!r}: {exc.allowed}" + (f" ({exc.detail})" if exc.detail else "")
        ) from None


@dataclass(frozen=True)
class SimOptions:
    seed: int = 0
    imu_hz: float = 100.0
    fin_hz: float = 10.0
    sta_hz: float = 1.0
    baud: int = 57600
    noise: bool = True
    truth: str = "mujoco"
    corrupt: float = 0.0
    dropouts: tuple[tuple[float, float], ...] = ()
    realtime: bool = True
    truth_params: FishParams = field(default_factory=FishParams)
    servo: ServoResponse | None = None
    misaligned: bool = False
    knobs: Knobs | None = None  # the MuJoCo truth's (None with the others)

    @classmethod
    def from_url(cls, url: str) -> SimOptions:
        parts = urllib.parse.urlsplit(url)
        try:
            q = dict(urllib.parse.parse_qsl(parts.query, keep_blank_values=True, strict_parsing=bool(parts.query)))
        except ValueError:
            raise SimOptionError(f"the options of {url!r} are not key=value pairs") from None
        known = {
            "seed",
            "imu",
            "fin",
            "sta",
            "baud",
            "noise",
            "truth",
            "corrupt",
            "dropout",
            "realtime",
            "imu_mount",
            *SERVO_OPTIONS,
            *MUJOCO_KNOBS,
        }
        unknown = sorted(k for k in set(q) - known if not k.startswith("truth."))
        if unknown:
            raise SimOptionError(f"sim:// has no option {unknown[0]!r} (options: {', '.join(sorted(known))})")

        def number(key: str, default: float, lo: float, hi: float) -> float:
            try:
                x = float(q.get(key, default))
            except ValueError:
                raise SimOptionError(f"sim:// option {key}={q[key]!r} must be a number") from None
            if not lo <= x <= hi:
                raise SimOptionError(f"sim:// option {key}={x:g} must be within {lo:g}-{hi:g}")
            return x

        def flag(key: str, default: bool) -> bool:
            v = q.get(key, "1" if default else "0").lower()
            if v not in ("0", "1", "true", "false", "on", "off"):
                raise SimOptionError(f"sim:// option {key}={v!r} must be 0 or 1")
            return v in ("1", "true", "on")

        truth = q.get("truth", "mujoco")
        truth = "mujoco" if truth == "default" else truth
        if truth not in TRUTHS:
            raise SimOptionError(
                f"sim:// option truth={truth!r} must be one of {', '.join(TRUTHS)} (or default: mujoco)"
            )
        wrong = [k for k in (SERVO_OPTIONS if truth == "mujoco" else MUJOCO_KNOBS) if k in q]
        if wrong:
            where = (
                "truth=parametric or truth=model: the MuJoCo truth's servos are its actuators"
                if truth == "mujoco"
                else "truth=mujoco only"
            )
            raise SimOptionError(f"sim:// option {wrong[0]} applies to {where}")
        windows = []
        for item in filter(None, q.get("dropout", "").split(",")):
            try:
                start, dur = (float(x) for x in item.split(":"))
            except ValueError:
                raise SimOptionError(f"sim:// dropout {item!r}: write start:duration in seconds") from None
            if start < 0 or not 0 < dur <= 3600:
                raise SimOptionError(f"sim:// dropout {item!r}: start >= 0 and 0 < duration <= 3600 s")
            windows.append((start, dur))
        try:
            overrides = parse_assignments(
                [(k.removeprefix("truth."), v) for k, v in q.items() if k.startswith("truth.")]
            )
        except ParameterError as exc:
            raise SimOptionError(f"sim:// option truth.{exc.field}: {exc.allowed}") from None
        params = truth_of(truth, overrides)
        default = truth == "parametric"
        servo = None
        knobs = _knobs(q, number) if truth == "mujoco" else None
        if truth != "mujoco" and flag("servo_response", default):
            servo = ServoResponse(
                hz=number("servo_hz", 6.0, 0.5, 100.0),
                zeta=number("servo_zeta", 0.8, 0.05, 5.0),
                rate_dps=number("servo_rate_dps", 450.0, 10.0, 5000.0),
            )
        misaligned = flag("imu_mount", truth != "model")
        if knobs is not None and knobs.wall_m is not None:
            reach = max(
                params.body.length_m / 2 + abs(params.fin.pivot_x_m),
                params.fin.pivot_lateral_m + params.fin.pivot_to_tip_m,
            )
            if knobs.wall_m <= reach + 0.01:
                raise SimOptionError(
                    f"sim:// option wall={knobs.wall_m:g} must clear the fish at its start: "
                    f"more than {reach + 0.01:.3g} m (its reach, and 1 cm)"
                )
        if knobs is not None:
            try:
                mujoco_truth.compile_model(params, knobs, misaligned)
            except ValueError as exc:
                raise SimOptionError(
                    f"sim:// the MuJoCo truth cannot be made of these parameters: {str(exc).splitlines()[0]}"
                ) from None
        return cls(
            seed=int(number("seed", 0, 0, 2**32 - 1)),
            imu_hz=number("imu", 100, 1, 1000),
            fin_hz=number("fin", 10, 0.1, 100),
            sta_hz=number("sta", 1, 0.1, 10),
            baud=int(number("baud", 57600, 1200, 1_000_000)),
            noise=flag("noise", True),
            truth=truth,
            corrupt=number("corrupt", 0.0, 0.0, 1.0),
            dropouts=tuple(sorted(windows)),
            realtime=flag("realtime", True),
            truth_params=params,
            servo=servo,
            misaligned=misaligned,
            knobs=knobs,
        )

    def in_dropout(self, t_s: float) -> tuple[float, float] | None:
        for start, dur in self.dropouts:
            if start <= t_s < start + dur:
                return start, dur
        return None


def _knobs(q: dict[str, str], number: Callable[[str, float, float, float], float]) -> Knobs:
    """The MuJoCo truth's knobs from the URL's options (the module docstring)."""
    flex = number("fin_flex", 1.0, 1e-3, 100.0) if "fin_flex" in q else None
    wall = number("wall", 1.0, 0.1, 100.0) if "wall" in q else None
    faults, pushes = [], []
    for item in filter(None, q.get("fault", "").split(",")):
        parts = item.split(":")
        try:
            t, side, factor = float(parts[0]), parts[1], float(parts[2])
            if len(parts) != 3:
                raise ValueError
        except (ValueError, IndexError):
            raise SimOptionError(
                f"sim:// fault {item!r}: write T:SIDE:FACTOR (seconds, left or right, 0-1), e.g. fault=20:left:0.5"
            ) from None
        if not (math.isfinite(t) and t >= 0) or side not in ("left", "right") or not 0.0 <= factor <= 1.0:
            raise SimOptionError(f"sim:// fault {item!r}: T >= 0 s, SIDE left or right, 0 <= FACTOR <= 1")
        faults.append((t, side, factor))
    for item in filter(None, q.get("push", "").split(",")):
        try:
            t, dv = (float(x) for x in item.split(":"))
        except ValueError:
            raise SimOptionError(f"sim:// push {item!r}: write T:DV (seconds, m/s), e.g. push=10:0.1") from None
        if not (math.isfinite(t) and t >= 0) or not -1.0 <= dv <= 1.0:
            raise SimOptionError(f"sim:// push {item!r}: T >= 0 s and -1 <= DV <= 1 m/s")
        pushes.append((t, dv))
    return Knobs(
        fin_flex_nm_rad=flex,
        asym=number("asym", 0.0, -0.5, 0.5),
        tether_ns_m=number("tether", 0.0, 0.0, 100.0),
        wall_m=wall,
        faults=tuple(sorted(faults)),
        pushes=tuple(sorted(pushes)),
    )
