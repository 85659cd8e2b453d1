"""Plain JSON, checked at every depth: what a body's free-form parts (model parameters, a
profile's source, fit report and notes) and a profile file on disk may hold.

Python's ``json`` reads ``NaN``, ``Infinity``, integers of any length and lone surrogates
(``"\\ud800"``); none of them survives the way back out (``allow_nan=False``, UTF-8), and a
401-digit integer overflows a float. :func:`problem` finds the first such value and says where.
"""

from __future__ import annotations

import math
from typing import Any

MAX_INT = 1 << 53  # a JSON number a float holds exactly (and JavaScript's safe integers)
MAX_DEPTH = 32
MAX_STRING = 100_000


def _text_problem(text: str) -> str | None:
    if len(text) > MAX_STRING:
        return f"must be text of at most {MAX_STRING:,} characters"
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return "must be valid Unicode (it holds a lone surrogate)"
    return None


def problem(value: Any, loc: tuple[str | int, ...] = ()) -> tuple[tuple[str | int, ...], str, Any] | None:
    """``(loc, message, value)`` of the first value in ``value`` that is not plain JSON: a number
    that is not finite, an integer of magnitude 2**53 or more, text with a lone surrogate, a key
    that is not text, nesting deeper than 32; None when every value at every depth is plain."""
    if len(loc) > MAX_DEPTH:
        return loc, f"is nested deeper than {MAX_DEPTH} levels", None
    if value is None or isinstance(value, bool):
        return None
    if isinstance(value, int):
        return None if -MAX_INT < value < MAX_INT else (loc, "must be an integer of magnitude below 2**53", value)
    if isinstance(value, float):
        return None if math.isfinite(value) else (loc, "must be a finite number (not NaN or infinity)", value)
    if isinstance(value, str):
        msg = _text_problem(value)
        return None if msg is None else (loc, msg, value)
    if isinstance(value, dict):
        for key, item in value.items():
            if not isinstance(key, str):
                return loc, "must have text keys", key
            msg = _text_problem(key)
            if msg is not None:
                return (*loc, key), f"(its name) {msg}", key
            found = problem(item, (*loc, key))
            if found is not None:
                return found
        return None
    if isinstance(value, list | tuple):
        for i, item in enumerate(value):
            found = problem(item, (*loc, i))
            if found is not None:
                return found
        return None
    return loc, f"must be JSON (not {type(value).__name__})", None
