"""Parameters of the fish model: frozen dataclasses in SI units (docs/model.md, "Variants,
options and parameters").

Every value has the default and source of docs/model.md's table; every default marked "assumed"
there is a field here that a user can change. Invalid values raise
:class:`model.errors.ParameterError` naming ``Class.field`` and the allowed range.

The variant (``paper`` or ``extended``) is an :class:`Options` value: one flag per extension,
so that each can be switched on alone; :attr:`Options.name` says which named variant a set of
flags is, or ``custom``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Literal, TypeVar, cast

from model.errors import ParameterError, check_bool, check_range

DEG = math.pi / 180.0


@dataclass(frozen=True)
class Fluid:
    """The water. rho: the paper (it prints kg/cm^3, a typo); nu: water at 20 C (assumed)."""

    density_kg_m3: float = 1000.0
    kinematic_viscosity_m2_s: float = 1.0e-6
    gravity_m_s2: float = 9.81

    def __post_init__(self) -> None:
        check_range("Fluid.density_kg_m3", self.density_kg_m3, 0, 5000, lo_open=True)
        check_range("Fluid.kinematic_viscosity_m2_s", self.kinematic_viscosity_m2_s, 0, 1e-2, lo_open=True)
        check_range("Fluid.gravity_m_s2", self.gravity_m_s2, 0, 100)


@dataclass(frozen=True)
class Body:
    """The rigid hull, an ellipsoid of revolution (eqs 5-7).

    ``mass_kg`` and ``yaw_inertia_kg_m2`` left as None mean "a neutrally buoyant solid
    ellipsoid of this size" (docs/model.md: assumed); ``nose_x_m``/``tail_x_m`` (the paper's x_1,
    x_2) left as None mean +/- length/2. The drag coefficients are used only when
    :attr:`Options.body_drag` is on (the paper has no body drag).
    """

    length_m: float = 0.245
    diameter_m: float = 0.096
    mass_kg: float | None = None
    yaw_inertia_kg_m2: float | None = None
    nose_x_m: float | None = None
    tail_x_m: float | None = None
    imu_position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    drag_coefficient: float = 0.5
    lateral_drag_coefficient: float = 1.0

    def __post_init__(self) -> None:
        check_range("Body.length_m", self.length_m, 0, 10, lo_open=True)
        check_range("Body.diameter_m", self.diameter_m, 0, self.length_m, lo_open=True, unit=" m (no wider than long)")
        if self.mass_kg is not None:
            check_range("Body.mass_kg", self.mass_kg, 0, 1000, lo_open=True)
        if self.yaw_inertia_kg_m2 is not None:
            check_range("Body.yaw_inertia_kg_m2", self.yaw_inertia_kg_m2, 0, 1000, lo_open=True)
        if self.nose_x_m is not None:
            check_range("Body.nose_x_m", self.nose_x_m, 0, 10, lo_open=True)
        if self.tail_x_m is not None:
            check_range("Body.tail_x_m", self.tail_x_m, -10, 0, hi_open=True)
        if len(self.imu_position_m) != 3:
            raise ParameterError("Body.imu_position_m", self.imu_position_m, "must be three numbers (x, y, z)")
        for i, x in enumerate(self.imu_position_m):
            check_range(f"Body.imu_position_m[{i}]", x, -self.length_m, self.length_m)
        check_range("Body.drag_coefficient", self.drag_coefficient, 0, 10)
        check_range("Body.lateral_drag_coefficient", self.lateral_drag_coefficient, 0, 10)

    @property
    def x1_m(self) -> float:
        """Nose position from the CG (the paper's x_1)."""
        return self.length_m / 2 if self.nose_x_m is None else self.nose_x_m

    @property
    def x2_m(self) -> float:
        """Tail position from the CG (the paper's x_2, negative)."""
        return -self.length_m / 2 if self.tail_x_m is None else self.tail_x_m


@dataclass(frozen=True)
class Fin:
    """One rectangular fin; the other is its mirror image (docs/model.md "Frames, signs, units").

    ``pivot_to_tip_m`` is L, ``span_m`` S; the plate covers s_bar in [L - S, L].
    ``force_scale`` multiplies the fin's hydrodynamic force: 1 in the model, below 1 for a
    "truth" fish whose fins push less than the blade elements say (thrust efficiency).
    """

    span_m: float = 0.09
    chord_m: float = 0.05
    pivot_to_tip_m: float = 0.10
    pivot_lateral_m: float = 0.048
    pivot_x_m: float = 0.0
    force_scale: float = 1.0

    def __post_init__(self) -> None:
        check_range("Fin.span_m", self.span_m, 0, 1, lo_open=True)
        check_range("Fin.chord_m", self.chord_m, 0, 1, lo_open=True)
        check_range("Fin.pivot_to_tip_m", self.pivot_to_tip_m, self.span_m, 2, unit=" m (at least the span)")
        check_range("Fin.pivot_lateral_m", self.pivot_lateral_m, 0, 1)
        check_range("Fin.pivot_x_m", self.pivot_x_m, -1, 1)
        check_range("Fin.force_scale", self.force_scale, 0, 10)

    @property
    def root_m(self) -> float:
        """s_bar at the fin's root, L - S."""
        return self.pivot_to_tip_m - self.span_m


@dataclass(frozen=True)
class Servo:
    """Calibration of one hobby servo: pulse = neutral + direction * us_per_deg * angle.

    ``angle`` is the joint angle of docs/model.md's [Ry Rz Ry] decomposition, in degrees.
    Angles outside [min_deg, max_deg] are refused before they reach the robot; so is a gait
    that would turn the servo faster than ``max_speed_deg_s``.
    """

    neutral_us: float = 1500.0
    direction: int = 1
    us_per_deg: float = 500.0 / 90.0
    min_deg: float = -90.0
    max_deg: float = 90.0
    max_speed_deg_s: float = 600.0

    def __post_init__(self) -> None:
        check_range("Servo.neutral_us", self.neutral_us, 500, 2500)
        if self.direction not in (1, -1):
            raise ParameterError("Servo.direction", self.direction, "must be 1 or -1")
        check_range("Servo.us_per_deg", self.us_per_deg, 0, 50, lo_open=True)
        check_range("Servo.min_deg", self.min_deg, -180, 180)
        check_range("Servo.max_deg", self.max_deg, self.min_deg, 180, lo_open=True, unit=" deg (above min_deg)")
        for name in ("min_deg", "max_deg"):
            pulse = self.pulse_us(getattr(self, name))
            if not 500.0 <= pulse <= 2500.0:
                raise ParameterError(
                    f"Servo.{name}",
                    getattr(self, name),
                    "must map to a pulse within 500-2500 us",
                    f"it maps to {pulse:.0f} us",
                )
        check_range("Servo.max_speed_deg_s", self.max_speed_deg_s, 0, 10000, lo_open=True)

    def pulse_us(self, angle_deg: float) -> float:
        return self.neutral_us + self.direction * self.us_per_deg * angle_deg

    def angle_deg(self, pulse_us: float) -> float:
        return (pulse_us - self.neutral_us) / (self.direction * self.us_per_deg)


def _three_servos() -> tuple[Servo, Servo, Servo]:
    return (Servo(), Servo(), Servo())


@dataclass(frozen=True)
class Servos:
    """The six servos: ``left[k]`` and ``right[k]`` drive joint angle theta_(k+1) of that fin.

    ``lag_s`` is the servos' response as the model knows it: the fins follow their commanded
    angles this much later (a pure delay; 0 by default). A calibration fits it to the robot.
    """

    left: tuple[Servo, Servo, Servo] = field(default_factory=_three_servos)
    right: tuple[Servo, Servo, Servo] = field(default_factory=_three_servos)
    lag_s: float = 0.0

    def __post_init__(self) -> None:
        for side in ("left", "right"):
            servos = getattr(self, side)
            if len(servos) != 3 or not all(isinstance(s, Servo) for s in servos):
                raise ParameterError(f"Servos.{side}", servos, "must be three Servo calibrations")
        check_range("Servos.lag_s", self.lag_s, 0.0, 1.0, unit=" s")

    def all(self) -> tuple[Servo, ...]:
        """The six in protocol order: L1 L2 L3 R1 R2 R3."""
        return (*self.left, *self.right)


@dataclass(frozen=True)
class GaitField:
    """One field of the gait: its rule, written once for the model, the API, the CLI and the
    dashboard. ``name`` is the Gait's own (SI) field, ``user_name`` the one people type (degrees
    for angles: ``gamma1_deg``), ``factor`` turns the user's value into SI."""

    name: str
    user_name: str
    label: str
    doc: str
    lo: float
    hi: float
    lo_open: bool = False
    hi_open: bool = False
    unit: str = ""
    factor: float = 1.0
    step: float = 0.01

    def allowed(self) -> str:
        """The range in words, in the user's units: "> 0 Hz and <= 5 Hz", "within +/- 90 deg"."""
        unit = f" {self.unit}" if self.unit else ""
        if self.lo == -self.hi and not (self.lo_open or self.hi_open):
            return f"within +/- {self.hi:g}{unit}"
        lo = ">" if self.lo_open else ">="
        hi = "<" if self.hi_open else "<="
        return f"{lo} {self.lo:g}{unit} and {hi} {self.hi:g}{unit}"

    def check(self, value: float) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParameterError(f"Gait.{self.name}", value, "must be a number")
        if not math.isfinite(value):
            raise ParameterError(f"Gait.{self.name}", value, f"must be finite, {self.allowed()}")
        x = float(value) / self.factor
        lo_bad = x < self.lo or (self.lo_open and x == self.lo)
        hi_bad = x > self.hi or (self.hi_open and x == self.hi)
        if lo_bad or hi_bad:
            raise ParameterError(f"Gait.{self.name}", value, f"must be {self.allowed()}")
        return float(value)

    def to_user(self, value: float) -> float:
        return value / self.factor


GAIT_FIELDS: tuple[GaitField, ...] = (
    GaitField("freq_hz", "freq_hz", "frequency", "fin beat frequency", 0.0, 5.0, lo_open=True, unit="Hz"),
    GaitField("tr_pwr", "tr_pwr", "power stroke", "power stroke's share of the cycle", 0.0, 1.0, True, True),
    GaitField(
        "tr_rec",
        "tr_rec",
        "recovery stroke",
        "recovery stroke's share of the cycle (tr_pwr + tr_rec <= 1)",
        0.0,
        1.0,
        True,
        True,
    ),
    GaitField(
        "gamma0_rad",
        "gamma0_deg",
        "sweep start",
        "sweep at the power stroke's start (+ toward the tail)",
        -90.0,
        90.0,
        unit="deg",
        factor=DEG,
        step=1.0,
    ),
    GaitField(
        "gamma1_rad",
        "gamma1_deg",
        "sweep end",
        "sweep at the power stroke's end",
        -90.0,
        90.0,
        unit="deg",
        factor=DEG,
        step=1.0,
    ),
    GaitField(
        "beta_pwr_rad",
        "beta_pwr_deg",
        "feather, power",
        "feathering in the power stroke (90: plate faces the stroke)",
        -90.0,
        90.0,
        unit="deg",
        factor=DEG,
        step=1.0,
    ),
    GaitField(
        "beta_rec_rad",
        "beta_rec_deg",
        "feather, recovery",
        "feathering in the recovery (0: plate edge-on)",
        -90.0,
        90.0,
        unit="deg",
        factor=DEG,
        step=1.0,
    ),
    GaitField(
        "scale_left", "scale_left", "left amplitude", "left fin's sweep scale about the sweep start (turning)", 0.0, 2.0
    ),
    GaitField("scale_right", "scale_right", "right amplitude", "right fin's sweep scale (turning)", 0.0, 2.0),
    GaitField(
        "stroke_plane_rad",
        "stroke_plane_deg",
        "stroke plane",
        "0 rows (horizontal strokes), 90 flaps",
        -90.0,
        90.0,
        unit="deg",
        factor=DEG,
        step=1.0,
    ),
)
GAIT_FIELD = {f.name: f for f in GAIT_FIELDS}
GAIT_USER_FIELD = {f.user_name: f for f in GAIT_FIELDS}


@dataclass(frozen=True)
class Gait:
    """The rowing (or flapping) gait of eq 27, the fields of the protocol's ``$GAIT``.

    Fractions of the cycle: power ``tr_pwr``, idle, recovery ``tr_rec``, idle; each idle is
    (1 - tr_pwr - tr_rec) / 2 of the cycle (docs/model.md: the fraction form). ``scale_left`` and
    ``scale_right`` scale each fin's sweep about gamma_0 (turning). ``stroke_plane_rad`` is
    theta_1: 0 rows (horizontal strokes), pi/2 flaps. Each field's range is in ``GAIT_FIELDS``.
    """

    freq_hz: float = 1.0
    tr_pwr: float = 0.3
    tr_rec: float = 0.5
    gamma0_rad: float = 0.0
    gamma1_rad: float = 90.0 * DEG
    beta_pwr_rad: float = 90.0 * DEG
    beta_rec_rad: float = 0.0
    scale_left: float = 1.0
    scale_right: float = 1.0
    stroke_plane_rad: float = 0.0

    def __post_init__(self) -> None:
        """Every field against its range; the error names the first field at fault and lists
        the others (``ParameterError.also``), so that one answer can name them all."""
        errors = []
        for f in GAIT_FIELDS:
            value = getattr(self, f.name)
            if (
                f.factor != 1.0
                and isinstance(value, int | float)
                and not isinstance(value, bool)
                and math.isfinite(value)
            ):
                # compare in the user's units with a hair of slack, so that 90 deg passes exactly
                value = round(value / f.factor, 9) * f.factor
            try:
                f.check(value)
            except ParameterError as exc:
                exc.value = getattr(self, f.name)
                errors.append(exc)
        if not errors and self.tr_pwr + self.tr_rec > 1.0 + 1e-12:
            errors.append(
                ParameterError("Gait.tr_rec", self.tr_rec, f"tr_pwr + tr_rec must be <= 1 (tr_pwr is {self.tr_pwr:g})")
            )
        if errors:
            first = errors[0]
            raise ParameterError(first.field, first.value, first.allowed, first.detail, also=errors[1:])

    @property
    def tr_idle(self) -> float:
        """Each idle's fraction of the cycle."""
        return max(0.0, (1.0 - self.tr_pwr - self.tr_rec) / 2.0)

    @property
    def period_s(self) -> float:
        return 1.0 / self.freq_hz

    def boundaries(self) -> tuple[float, float, float]:
        """Phases (cycle fractions) where idle 1, recovery and idle 2 begin."""
        b1 = self.tr_pwr
        b2 = b1 + self.tr_idle
        b3 = min(1.0, b2 + self.tr_rec)
        return b1, b2, b3

    @classmethod
    def from_degrees(cls, **kw: float) -> Gait:
        """Build from the user's names (``GaitField.user_name``: ``freq_hz=1, gamma1_deg=90``)."""
        args: dict[str, float] = {}
        for key, value in kw.items():
            f = GAIT_USER_FIELD.get(key)
            if f is None:
                raise ParameterError(
                    f"Gait.{key}", value, f"is not a gait field (fields: {', '.join(GAIT_USER_FIELD)})"
                )
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ParameterError(f"Gait.{f.name}", value, "must be a number")
            args[f.name] = value * f.factor
        return cls(**args)

    def to_degrees(self) -> dict[str, float]:
        """The gait in the user's names and units (degrees for angles)."""
        return {f.user_name: round(f.to_user(getattr(self, f.name)), 9) for f in GAIT_FIELDS}

    def with_user(self, **kw: float) -> Gait:
        """This gait with some fields changed, in the user's names and units."""
        return Gait.from_degrees(**{**self.to_degrees(), **kw})


def gait_error_in_user_terms(exc: ParameterError) -> tuple[str, object]:
    """(user field name, value in the user's units) for a ParameterError on a gait field."""
    name = exc.field.removeprefix("Gait.")
    f = GAIT_FIELD.get(name)
    if f is None:
        return name, exc.value
    value = exc.value
    if isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value):
        value = round(f.to_user(value), 6)
    return f.user_name, value


# The built-in variants: the one home of their names (the paper's model first). Everything that
# lets a user choose one (the CLI, the API's schemas, the settings, the dashboard through
# GET /api/profiles) takes them from here; ``custom`` is any other set of flags.
BuiltInVariant = Literal["paper", "extended"]
BUILT_IN_VARIANTS: tuple[BuiltInVariant, ...] = typing.get_args(BuiltInVariant)
DEFAULT_VARIANT: BuiltInVariant = "paper"
VariantName = Literal[BuiltInVariant, "custom"]


@dataclass(frozen=True)
class Options:
    """Which extensions of the paper's model are on (docs/model.md, "Variants, options and
    parameters").

    ``Options()`` is the ``paper`` variant: eqs 5-7 added mass, no body drag, no fin added
    mass, friction on one face with s_bar, no Munk moment, constant-rate strokes with instant
    feathering, zero fin force in the idles, the paper's Cn law (eq 18).
    """

    lamb_added_mass: bool = False
    body_drag: bool = False
    fin_added_mass: bool = False
    chord_friction: bool = False
    munk_moment: bool = False
    smooth_stroke: bool = False
    idle_blade_elements: bool = False
    smooth_cn: bool = False

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            check_bool(f"Options.{f.name}", getattr(self, f.name))

    @classmethod
    def paper(cls) -> Options:
        return cls()

    @classmethod
    def extended(cls) -> Options:
        """Every extension docs/model.md lists for ``extended``; the smooth Cn law stays off."""
        return cls(
            lamb_added_mass=True,
            body_drag=True,
            fin_added_mass=True,
            chord_friction=True,
            munk_moment=True,
            smooth_stroke=True,
            idle_blade_elements=True,
        )

    @classmethod
    def named(cls, name: str) -> Options:
        if name == "paper":
            return cls.paper()
        if name == "extended":
            return cls.extended()
        raise ParameterError("Options.variant", name, f"must be {' or '.join(map(repr, BUILT_IN_VARIANTS))}")

    @property
    def name(self) -> VariantName:
        if self == Options.paper():
            return "paper"
        if self == Options.extended():
            return "extended"
        return "custom"

    def flags(self) -> dict[str, bool]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Numerics:
    """Integration and quadrature settings. The defaults match a converged run within 1% on
    mean speed and peak thrust (docs/benchmarks.md shows the check)."""

    dt_s: float = 2.5e-3
    n_elements: int = 8
    quadrature: Literal["gauss", "midpoint"] = "gauss"
    method: Literal["rk2", "rk4", "euler"] = "rk2"

    def __post_init__(self) -> None:
        check_range("Numerics.dt_s", self.dt_s, 1e-6, 0.05, unit=" s")
        if not isinstance(self.n_elements, int) or isinstance(self.n_elements, bool) or not 1 <= self.n_elements <= 256:
            raise ParameterError("Numerics.n_elements", self.n_elements, "must be an integer in 1..256")
        if self.quadrature not in ("gauss", "midpoint"):
            raise ParameterError("Numerics.quadrature", self.quadrature, "must be 'gauss' or 'midpoint'")
        if self.method not in ("rk2", "rk4", "euler"):
            raise ParameterError("Numerics.method", self.method, "must be 'rk2', 'rk4' or 'euler'")


@dataclass(frozen=True)
class FishParams:
    """Everything the model needs but the gait."""

    fluid: Fluid = field(default_factory=Fluid)
    body: Body = field(default_factory=Body)
    fin: Fin = field(default_factory=Fin)
    servos: Servos = field(default_factory=Servos)
    options: Options = field(default_factory=Options)
    numerics: Numerics = field(default_factory=Numerics)

    @classmethod
    def variant(cls, name: str, **kw: Any) -> FishParams:
        return cls(options=Options.named(name), **kw)

    @classmethod
    def variant_with(cls, name: str, overrides: dict[str, Any]) -> FishParams:
        """The variant ``name`` with some fields changed, ``{"fin": {"pivot_to_tip_m": 0.12}}``;
        ParameterError names the dotted path of a bad section or field."""
        return cls.variant(name).with_overrides(overrides)

    def with_overrides(self, overrides: dict[str, Any]) -> FishParams:
        """These parameters with some fields changed (nested as :meth:`to_dict` shows them)."""
        data = to_dict(self)
        for section, values in overrides.items():
            if section not in data or not isinstance(values, dict):
                raise ParameterError(f"FishParams.{section}", values, f"must be one of {', '.join(data)} with fields")
            data[section].update(values)
        return from_dict(FishParams, data)

    def value(self, dotted: str) -> Any:
        """One parameter by its dotted name (``fin.force_scale``); ParameterError if none."""
        obj: Any = self
        for part in dotted.split("."):
            if not dataclasses.is_dataclass(obj) or part not in {f.name for f in dataclasses.fields(obj)}:
                raise ParameterError(f"FishParams.{dotted}", None, "is not a model parameter")
            obj = getattr(obj, part)
        return obj

    @property
    def variant_name(self) -> VariantName:
        return self.options.name

    def to_dict(self) -> dict[str, Any]:
        return cast(dict[str, Any], to_dict(self))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FishParams:
        return from_dict(cls, data)


T = TypeVar("T")


def to_dict(obj: Any) -> Any:
    """A dataclass as plain JSON-able data (tuples become lists)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [to_dict(x) for x in obj]  # a tuple becomes a JSON list
    return obj


def from_dict(cls: type[T], data: Any, path: str = "") -> T:
    """Build a (nested) parameter dataclass from plain data; missing keys keep defaults.

    Unknown keys and wrong shapes raise ParameterError naming the dotted path.
    """
    prefix = path or cls.__name__
    if isinstance(data, cls):
        return data
    if not isinstance(data, dict):
        raise ParameterError(prefix, data, f"must be an object with the fields of {cls.__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - names)
    if unknown:
        raise ParameterError(
            f"{prefix}.{unknown[0]}",
            data[unknown[0]],
            f"is not a field of {cls.__name__} (fields: {', '.join(sorted(names))})",
        )
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        kwargs[key] = _coerce(hints[key], value, f"{prefix}.{key}")
    try:
        return cls(**kwargs)
    except ParameterError as exc:  # "Fin.span_m" -> "FishParams.fin.span_m"
        if path and "." in exc.field:
            raise ParameterError(f"{path}.{exc.field.split('.', 1)[1]}", exc.value, exc.allowed, exc.detail) from None
        raise


def _coerce(hint: Any, value: Any, path: str) -> Any:
    origin = typing.get_origin(hint)
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return from_dict(hint, value, path)
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, list | tuple) or len(value) != len(args):
            raise ParameterError(path, value, f"must be a list of {len(args)} items")
        return tuple(_coerce(a, v, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True)))
    if origin in (typing.Union, types.UnionType):
        members = [a for a in typing.get_args(hint) if a is not type(None)]
        if value is None:
            return None
        return _coerce(members[0], value, path)
    if hint is bool:
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int | float) or int(value) != value:
            raise ParameterError(path, value, "must be an integer")
        return int(value)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParameterError(path, value, "must be a number")
        return float(value)
    return value


def parse_assignments(items: list[tuple[str, str]]) -> dict[str, dict[str, Any]]:
    """``SECTION.FIELD=VALUE`` pairs (the CLI's ``--set``, ``sim://?truth.SECTION.FIELD=VALUE``)
    as overrides for :meth:`FishParams.with_overrides`. A value is JSON (``0.6``, ``true``,
    ``[0.03, 0, 0]``) or else a string. ParameterError names the pair at fault."""
    sections = [f.name for f in dataclasses.fields(FishParams)]
    out: dict[str, dict[str, Any]] = {}
    for key, raw in items:
        parts = key.strip().split(".")
        if len(parts) != 2 or parts[0] not in sections or not parts[1]:
            raise ParameterError(key, raw, f"write SECTION.FIELD=VALUE with SECTION one of {', '.join(sections)}")
        try:
            value = json.loads(raw)
        except ValueError:
            value = raw
        out.setdefault(parts[0], {})[parts[1]] = value
    return out
