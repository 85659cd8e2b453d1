"""Bad values at every depth of every JSON body, beside the Schemathesis fuzzer (which sends
what the schema describes, and leaves free-form parts such as model parameters and profiles
shallow).

Every JSON request body of the OpenAPI schema is built valid-ish from the schema (the model's
real parameters where a body takes ``params``, a real profile for ``POST /api/profiles``); then
one node at a time, at every depth, is replaced by a value Python's json reads but no JSON
should carry -- NaN, infinity, a number that overflows to infinity, a 401-digit integer, a lone
surrogate -- or a field with such a value or name is added. The bytes are sent raw. No answer
may be a 5xx but those the operation documents; nothing may be changed or saved.
"""

from __future__ import annotations

import copy
import json
from typing import Any

import pytest
from fastapi.testclient import TestClient
from helpers import wait_for
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.config import Settings
from app.server import create_app

BAD = [
    "NaN",
    "Infinity",
    "-Infinity",
    "1e400",
    "-1e999",
    "9" * 401,
    "-" + "9" * 401,
    str(1 << 53),
    '"\\ud800"',
    '"fin \\udfff"',
    "[NaN]",
    '{"x": [Infinity]}',
    '{"\\ud83d": 1}',
]
HOLE, KEY = "@@fuzz-hole@@", "@@fuzz-key@@"
PATH_VALUES = {"session_id": "1", "suggestion_id": "1", "name": "fuzz"}


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    settings_ = Settings(
        link_url="sim://?seed=183&noise=0&truth=model",
        data_dir=tmp_path_factory.mktemp("nested"),
        viser=False,
        allowed_hosts=["testserver"],
    )
    with TestClient(create_app(settings_), raise_server_exceptions=False) as c:
        wait_for(lambda: c.get("/api/link").json()["state"] == "up", what="the link")
        yield c, bodies(c)


# --- valid-ish bodies from the schema ------------------------------------------------------------
def resolve(spec: dict, schema: dict) -> dict:
    while "$ref" in schema:
        schema = spec["components"]["schemas"][schema["$ref"].rsplit("/", 1)[1]]
    return schema


def sample(spec: dict, schema: dict, params: dict) -> Any:
    schema = resolve(spec, schema)
    if "example" in schema:
        out = copy.deepcopy(schema["example"])
        if isinstance(out, dict) and "params" in schema.get("properties", {}):
            out["params"] = copy.deepcopy(params)  # an example's params are shallow: all of them
        return out
    if "default" in schema and schema["default"] is not None:
        return copy.deepcopy(schema["default"])
    for key in ("anyOf", "oneOf"):
        if key in schema:
            options = [o for o in schema[key] if resolve(spec, o).get("type") != "null"]
            return sample(spec, options[0], params) if options else None
    kind = schema.get("type")
    if kind == "object":
        out = {}
        for name, sub in schema.get("properties", {}).items():
            out[name] = copy.deepcopy(params) if name == "params" else sample(spec, sub, params)
        return out
    if kind == "array":
        return [sample(spec, schema.get("items", {}), params) for _ in range(max(1, schema.get("minItems", 1)))]
    if kind in ("number", "integer"):
        lo = schema.get("minimum", schema.get("exclusiveMinimum", 0))
        hi = schema.get("maximum", schema.get("exclusiveMaximum", lo + 2))
        return (lo + hi) / 2 if kind == "number" else int(lo) + 1
    if kind == "boolean":
        return False
    if kind == "string":
        return schema["enum"][0] if "enum" in schema else "fuzz"
    return {}


def bodies(client: TestClient) -> list[tuple[str, str, Any, set[int]]]:
    """(method, path, a valid-ish body, the 5xx statuses it documents) for every JSON body."""
    spec = client.get("/openapi.json").json()
    params = {k: v for k, v in client.get("/api/model").json()["params"].items()}
    profile = {
        "fintwin_profile": 1,
        "name": "fuzz-profile",
        "notes": "tank 2",
        "params": params,
        "source": {"session_id": 1, "session_name": "run", "link_url": "sim://"},
        "fit": {"fitted": {"fin.force_scale": {"value": 0.8, "ci95": [0.7, 0.9]}}, "warnings": ["w"]},
    }
    out = []
    for path, ops in spec["paths"].items():
        for method, op in ops.items():
            content = op.get("requestBody", {}).get("content", {})
            if "application/json" not in content:
                continue
            body = profile if path == "/api/profiles" else sample(spec, content["application/json"]["schema"], params)
            for name, value in PATH_VALUES.items():
                path = path.replace("{%s}" % name, value)  # noqa: UP031 (braces of a path template)
            documented = {int(c) for c in op.get("responses", {}) if c.isdigit() and int(c) >= 500}
            out.append((method.upper(), path, body, documented))
    return out


def nodes(value: Any, at: tuple = ()) -> list[tuple]:
    """The path of every node below the root, at every depth."""
    out = []
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for key, item in items:
        out.append((*at, key))
        out += nodes(item, (*at, key))
    return out


def objects(value: Any, at: tuple = ()) -> list[tuple]:
    """The path of every object, the root's included (where a field can be added)."""
    out = [at] if isinstance(value, dict) else []
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for key, item in items:
        out += objects(item, (*at, key))
    return out


def mutated(body: Any, path: tuple, bad: str, add: bool) -> bytes:
    """``body`` as raw JSON bytes with ``bad`` (a raw JSON token) at ``path``, or added there as a
    field (a new name, or, for a surrogate token, that text as the name)."""
    body = copy.deepcopy(body)
    node = body
    for key in path[:-1] if not add else path:
        node = node[key]
    if add:
        node[KEY] = HOLE
    else:
        node[path[-1]] = HOLE
    raw = json.dumps(body)
    key = bad if bad.startswith('"') else '"fuzz_extra"'
    return raw.replace(f'"{KEY}"', key).replace(f'"{HOLE}"', bad).encode()


def send(client: TestClient, method: str, path: str, raw: bytes, documented: set[int]) -> int:
    r = client.request(method, path, content=raw, headers={"content-type": "application/json"})
    assert r.status_code < 500 or (r.status_code in documented and r.status_code != 500), (
        f"{r.status_code} from {method} {path} {raw[:300]!r}: {r.text[:300]}"
    )
    return r.status_code


def unchanged(client: TestClient, before: dict) -> None:
    assert client.get("/api/model").json() == before
    assert client.get("/api/profiles").json()["profiles"] == []  # no profile saved


def test_every_body_at_every_depth_refuses_each_bad_value(world):
    """Every node of every body, each with the next bad value in turn: deterministic, complete."""
    client, cases = world
    before = client.get("/api/model").json()
    assert len(cases) >= 15 and any(len(nodes(b)) > 50 for _, _, b, _ in cases)
    seen: dict[int, int] = {}
    deepest = 0
    k = 0
    for method, path, body, documented in cases:
        for where in nodes(body):
            code = send(client, method, path, mutated(body, where, BAD[k % len(BAD)], add=False), documented)
            seen[code] = seen.get(code, 0) + 1
            deepest = max(deepest, len(where))
            k += 1
        for where in objects(body):
            code = send(client, method, path, mutated(body, where, BAD[k % len(BAD)], add=True), documented)
            seen[code] = seen.get(code, 0) + 1
            k += 1
    assert deepest >= 4  # params.servos.left[0].direction
    assert seen.get(422, 0) > 0.9 * k, seen  # the bodies were reached, and refused
    unchanged(client, before)


def bad_values() -> st.SearchStrategy[str]:
    """Raw JSON tokens no body may carry: the fixed list, integers beyond 2**53, text with lone
    surrogates (as JSON escapes), and each of them inside a list or an object."""
    huge = st.integers(min_value=1 << 53, max_value=10**450) | st.integers(min_value=-(10**450), max_value=-(1 << 53))
    lone = st.text(st.characters(categories=["Cs"]), min_size=1, max_size=3)
    surrogate = st.tuples(st.text(max_size=5), lone, st.text(max_size=5)).map(lambda t: json.dumps("".join(t)))
    one = st.sampled_from(BAD) | huge.map(str) | surrogate
    return one | one.map(lambda t: f"[1, {t}]") | one.map(lambda t: '{"a": {"b": %s}}' % t)  # noqa: UP031


def test_random_bad_values_anywhere_in_any_body(world):
    """Hypothesis picks a node (so deep bodies are picked by their size), a bad value, and whether
    to put it there or add it as a field."""
    client, cases = world
    before = client.get("/api/model").json()
    spots = [(case, where, False) for case in cases for where in nodes(case[2])]
    spots += [(case, where, True) for case in cases for where in objects(case[2])]

    @given(spot=st.sampled_from(spots), bad=bad_values())
    @settings(max_examples=200, deadline=None, derandomize=True, database=None, suppress_health_check=list(HealthCheck))
    def run(spot, bad):
        (method, path, body, documented), where, add = spot
        send(client, method, path, mutated(body, where, bad, add), documented)

    run()
    unchanged(client, before)
