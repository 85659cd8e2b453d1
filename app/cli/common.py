"""What the subcommands share: one-line errors, the gait options, parameter overrides."""

from __future__ import annotations

import argparse
import sys
from typing import Any, NoReturn

from model import FishParams, Gait, ParameterError
from model.params import BUILT_IN_VARIANTS, DEFAULT_VARIANT, GAIT_FIELDS, GaitField, parse_assignments


class CliError(Exception):
    """An error to print as one line, exiting with ``code``."""

    def __init__(self, message: str, code: int = 2) -> None:
        super().__init__(message)
        self.code = code


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a bad option is one line on stderr (no usage block) and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def gait_option(field: GaitField) -> str:
    """The command line's option for a gait field: its user name with dashes (``--gamma1-deg``)."""
    return "--" + field.user_name.replace("_", "-")


# Gait options, made from the gait's fields (model.params.GAIT_FIELDS): (option, Gait field,
# to_field), degrees on the command line, radians inside.
GAIT_OPTIONS = tuple((gait_option(f), f.name, f.factor) for f in GAIT_FIELDS)
_OPTION_OF_FIELD = {f"Gait.{field}": (opt, factor) for opt, field, factor in GAIT_OPTIONS}


def add_gait_options(parser: argparse.ArgumentParser) -> None:
    defaults = Gait()
    group = parser.add_argument_group("gait (eq 27)")
    for f in GAIT_FIELDS:
        default = f.to_user(getattr(defaults, f.name))
        group.add_argument(
            gait_option(f),
            type=float,
            default=default,
            metavar="X",
            help=f"{f.doc}: {f.allowed()} (default {default:g})".replace("%", "%%"),
        )


def add_model_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--variant",
        choices=BUILT_IN_VARIANTS,
        default=DEFAULT_VARIANT,
        help=f"the paper's model, or every extension of docs/model.md (default {DEFAULT_VARIANT})",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="change one model parameter, e.g. fin.pivot_to_tip_m=0.12 or options.body_drag=true (repeatable)",
    )


def gait_from_args(args: argparse.Namespace) -> Gait:
    values = {field: getattr(args, opt[2:].replace("-", "_")) * factor for opt, field, factor in GAIT_OPTIONS}
    return Gait(**values)


def overrides_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The ``--set SECTION.FIELD=VALUE`` options as nested overrides (CliError if one is bad)."""
    pairs = []
    for item in args.set:
        key, sep, raw = item.partition("=")
        if not sep:
            raise CliError(f"--set {item!r}: write SECTION.FIELD=VALUE, e.g. fin.force_scale=0.8")
        pairs.append((key, raw))
    try:
        return parse_assignments(pairs)
    except ParameterError as exc:
        raise CliError(f"--set {exc.field}={exc.value}: {exc.allowed}") from None


def params_from_args(args: argparse.Namespace, **numerics: Any) -> FishParams:
    overrides = overrides_from_args(args)
    overrides.setdefault("numerics", {}).update({k: v for k, v in numerics.items() if v is not None})
    return FishParams.variant_with(args.variant, overrides)


def explain(exc: ParameterError) -> str:
    """The error in the command line's own terms (option names, degrees)."""
    if exc.field in _OPTION_OF_FIELD:
        opt, factor = _OPTION_OF_FIELD[exc.field]
        value = exc.value
        if factor != 1.0 and isinstance(value, int | float):
            value = round(value / factor, 6)
        text = f"{opt} {value}: {exc.allowed}"
        return text + (f" ({exc.detail})" if exc.detail else "")
    detail = f" ({exc.detail})" if exc.detail else ""
    if exc.field in ("Numerics.dt_s", "FishParams.numerics.dt_s"):
        return f"--dt-s {exc.value}: {exc.allowed}{detail}"
    if exc.field == "duration_s":
        return f"--duration-s {exc.value}: {exc.allowed}{detail}"
    if exc.field.startswith("FishParams."):
        return f"--set {exc.field.split('.', 1)[1]}={exc.value}: {exc.allowed}{detail}"
    return str(exc)


class Progress:
    """A one-line progress bar on stderr, drawn only when stderr is a terminal."""

    def __init__(self, label: str, enabled: bool | None = None) -> None:
        self.label = label
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self._last = -1

    def __call__(self, fraction: float) -> None:
        if not self.enabled:
            return
        pct = int(fraction * 100)
        if pct == self._last:
            return
        self._last = pct
        bar = "#" * (pct // 4)
        sys.stderr.write(f"\r{self.label} [{bar:<25}] {pct:3d}%")
        if fraction >= 1.0:
            sys.stderr.write("\n")
        sys.stderr.flush()
