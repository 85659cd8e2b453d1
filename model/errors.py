"""The one error the model raises for a bad value, and the checks that raise it."""

from __future__ import annotations

import math


class ParameterError(ValueError):
    """A parameter is outside its allowed range.

    ``field`` names it as ``Class.attribute`` (for example ``Fin.span_m``) so that a CLI
    option, an HTTP field or a protocol field can be mapped back to it; ``allowed`` says the
    range in words.
    """

    def __init__(
        self, field: str, value: object, allowed: str, detail: str = "", also: list[ParameterError] | None = None
    ) -> None:
        self.field = field
        self.value = value
        self.allowed = allowed
        self.detail = detail
        self.also = also or []  # more fields at fault in the same value (a gait's other fields)
        text = f"{field} = {value!r} is not allowed: {allowed}"
        if detail:
            text += f" ({detail})"
        super().__init__(text)


def check_range(
    field: str,
    value: float,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    unit: str = "",
    describe: str | None = None,
) -> float:
    """Return ``value`` as a float if it is finite and within [lo, hi] (open ends on request).

    ``describe`` replaces the generated words for the range (for example "within +/- 90 deg"
    for a value held in radians).
    """
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ParameterError(field, value, "must be a number") from None
    lo_txt = "" if lo is None else f"{'>' if lo_open else '>='} {lo:g}{unit}"
    hi_txt = "" if hi is None else f"{'<' if hi_open else '<='} {hi:g}{unit}"
    allowed = describe or " and ".join(t for t in (lo_txt, hi_txt) if t) or "any finite number"
    if not math.isfinite(x):
        raise ParameterError(field, value, f"must be finite, {allowed}")
    if lo is not None and (x < lo or (lo_open and x == lo)):
        raise ParameterError(field, value, f"must be {allowed}")
    if hi is not None and (x > hi or (hi_open and x == hi)):
        raise ParameterError(field, value, f"must be {allowed}")
    return x


def check_bool(field: str, value: object) -> bool:
    if not isinstance(value, bool):
        raise ParameterError(field, value, "must be true or false")
    return value
