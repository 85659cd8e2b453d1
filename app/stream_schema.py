"""The live stream's JSON Schema and the dashboard's JSDoc typedefs, made from its messages
(``app.stream``): each message's fields, types, units and its own docstring. ``python -m
app.stream_schema --write`` writes ``docs/stream.schema.json`` and ``static/js/stream-types.js``;
``--check`` exits 1 when either is stale (tests/test_repo.py checks the same). The MCAP export
takes each channel's schema from here (``message_schema``, ``events_schema``)."""

from __future__ import annotations

import dataclasses
import json
import sys
import types
import typing
from pathlib import Path
from typing import Any, Literal

from app.stream import EVENT_KINDS, REGISTRY, STREAM_VERSION, Event, Status, Wire

_PRIMITIVE = {float: "number", int: "integer", str: "string", bool: "boolean", type(None): "null"}
_JS = {float: "number", int: "number", str: "string", bool: "boolean", type(None): "null"}


def _schema_of(hint: Any, defs: dict[str, Any]) -> dict[str, Any]:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint in _PRIMITIVE:
        return {"type": _PRIMITIVE[hint]}
    if hint is Any:
        return {}
    if origin in (typing.Union, types.UnionType):
        return {"anyOf": [_schema_of(a, defs) for a in args]}
    if origin is Literal:
        return {"enum": list(args)}
    if origin is tuple:
        return {"type": "array", "items": _schema_of(args[0], defs), "minItems": len(args), "maxItems": len(args)}
    if origin is list:
        return {"type": "array", "items": _schema_of(args[0], defs)}
    if origin is dict:
        return {"type": "object", "additionalProperties": _schema_of(args[1], defs)}
    if isinstance(hint, type) and issubclass(hint, Wire):
        defs.setdefault(hint.__name__, None)
        if defs[hint.__name__] is None:
            defs[hint.__name__] = _object_schema(hint, defs)
        return {"$ref": f"#/$defs/{hint.__name__}"}
    raise TypeError(f"no schema for {hint!r}")


def _object_schema(cls: type[Wire], defs: dict[str, Any]) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    props: dict[str, Any] = {}
    if cls.TYPE:
        props["type"] = {"const": cls.TYPE}
    if getattr(cls, "EVENT_KIND", None):
        props["kind"] = {"const": cls.EVENT_KIND}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        s = _schema_of(hints[f.name], defs)
        text = f.metadata.get("doc", "")
        if f.metadata.get("unit"):
            text += f" [{f.metadata['unit']}]"
        props[f.name] = {**s, "description": text} if text else s
    out: dict[str, Any] = {
        "title": cls.__name__,
        "type": "object",
        "properties": props,
        "required": list(props),
        "additionalProperties": cls is Status,
    }
    out["description"] = cls.DOC
    return out


def events_schema() -> dict[str, Any]:
    """The JSON Schema of any event (one of the kinds)."""
    defs: dict[str, Any] = {}
    kinds = [_schema_of(cls, defs) for cls in EVENT_KINDS.values()]
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "Event",
        "anyOf": kinds,
        "$defs": dict(sorted(defs.items())),
    }


def message_schema(cls: type[Wire]) -> dict[str, Any]:
    """The JSON Schema (2020-12) of one message, self-contained (its parts in ``$defs``)."""
    defs: dict[str, Any] = {}
    top = _object_schema(cls, defs)
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        **top,
        **({"$defs": {k: v for k, v in sorted(defs.items())}} if defs else {}),
    }


def stream_schema() -> dict[str, Any]:
    """Every message of the stream, as one JSON Schema document."""
    defs: dict[str, Any] = {}
    for cls in REGISTRY:
        defs.setdefault(cls.__name__, None)
        defs[cls.__name__] = _object_schema(cls, defs)
    tops = [c for c in REGISTRY if c.TYPE and c is not Event]
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": "fintwin-stream",
        "title": f"fintwin live stream, version {STREAM_VERSION}",
        "description": "A message of /ws/live (a frame holds one, or an array of them).",
        "anyOf": [{"$ref": f"#/$defs/{c.__name__}"} for c in tops],
        "$defs": dict(sorted(defs.items())),
    }


def _js_type(hint: Any) -> str:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint in _JS:
        return _JS[hint]
    if hint is Any:
        return "*"
    if origin in (typing.Union, types.UnionType):
        return "(" + "|".join(_js_type(a) for a in args) + ")"
    if origin is Literal:
        return "(" + "|".join(json.dumps(a) for a in args) + ")"
    if origin in (tuple, list):
        return f"Array<{_js_type(args[0])}>"
    if origin is dict:
        return f"Object<string, {_js_type(args[1])}>"
    if isinstance(hint, type) and issubclass(hint, Wire):
        return hint.__name__
    raise TypeError(f"no JS type for {hint!r}")


def jsdoc() -> str:
    """JSDoc typedefs of every message, for the dashboard's editor, reviewers and tsc (``// @ts-check``
    first, as in every module of static/js: tests/test_repo.py)."""
    lines = [
        "// @ts-check",
        "// Generated by `python -m app.stream_schema --write` from app/stream.py: do not edit.",
        f"// The messages of /ws/live, stream version {STREAM_VERSION}.",
        "",
        f"export const STREAM_VERSION = {STREAM_VERSION};",
        "",
    ]
    for cls in REGISTRY:
        hints = typing.get_type_hints(cls)
        lines.append("/**")
        lines.append(f" * {cls.DOC}")
        lines.append(f" * @typedef {{Object}} {cls.__name__}")
        if cls.TYPE:
            lines.append(f" * @property {{{json.dumps(cls.TYPE)}}} type")
        if getattr(cls, "EVENT_KIND", None):
            lines.append(f" * @property {{{json.dumps(cls.EVENT_KIND)}}} kind")
        for f in dataclasses.fields(cls):  # type: ignore[arg-type]
            unit = f" [{f.metadata['unit']}]" if f.metadata.get("unit") else ""
            lines.append(f" * @property {{{_js_type(hints[f.name])}}} {f.name} - {f.metadata.get('doc', '')}{unit}")
        lines.append(" */")
        lines.append("")
    return "\n".join(lines)


ROOT = Path(__file__).resolve().parents[1]
GENERATED = {
    "docs/stream.schema.json": lambda: json.dumps(stream_schema(), indent=2) + "\n",
    "static/js/stream-types.js": jsdoc,
}


def main(argv: list[str]) -> int:
    """``python -m app.stream_schema --write``: regenerate the schema and the typedefs; ``--check``:
    exit 1 if they are stale."""
    stale = []
    for rel, make in GENERATED.items():
        path = ROOT / rel
        text = make()
        if "--write" in argv:
            path.write_text(text, encoding="utf-8")
        elif not path.is_file() or path.read_text(encoding="utf-8") != text:
            stale.append(rel)
    for rel in stale:
        print(f"{rel} is stale: run python -m app.stream_schema --write", file=sys.stderr)
    return 1 if stale else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
