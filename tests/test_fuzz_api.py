"""A real fuzzer against the real API: Schemathesis generates requests from the server's own
OpenAPI schema, for every operation, and sends them over real sockets to ``fintwin serve``:
inputs within the schema (positive) and outside it (negative). None may answer a 500 (or a 5xx
the operation does not document), and every answer must match the schema: its status, its
content type, its body.

To reach past the first 404 or 409, half the cases use what a real client has: an existing
session, the viewer id of a connected websocket, and the id of the client holding control."""

from __future__ import annotations

import json

import pytest

schemathesis = pytest.importorskip("schemathesis")
import httpx  # noqa: E402
import websockets.sync.client  # noqa: E402
from helpers import Serve, wait_for  # noqa: E402
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.errors import Unsatisfiable  # noqa: E402
from schemathesis import GenerationMode  # noqa: E402
from schemathesis.checks import (  # noqa: E402
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

EXAMPLES = 10  # per operation and mode: bounded, so CI stays quick


@schemathesis.check
def no_server_error(ctx, response, case):
    """Never a 500; a 5xx only where the operation documents it (502 the robot refused, 503 the
    link is down, 504 no ACK, 507 the disk is full): those are the robot's states, not faults."""
    code = response.status_code
    documented = {str(c) for c in case.operation.definition.raw.get("responses", {})}
    if code == 500 or (code >= 500 and str(code) not in documented):
        raise AssertionError(f"{code} from {case.method} {case.formatted_path}: {response.text[:300]}")


CHECKS = [no_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A server with a recorded session, a connected viewer, and control held by that viewer."""
    with Serve("--link", "sim://?seed=97", "--no-viser", data_dir=tmp_path_factory.mktemp("fuzz")) as s:
        api = httpx.Client(base_url=s.url, timeout=30)
        with websockets.sync.client.connect(s.ws_url + "?client=fuzz", max_size=None) as ws:
            hello = json.loads(ws.recv())
            me = hello["client_id"]
            hdr = {"X-Fintwin-Client": me, "X-Fintwin-Secret": hello["client_secret"]}
            assert api.post("/api/control", json={"client_id": me, "label": "fuzz"}, headers=hdr).status_code == 200
            api.put("/api/gait", json={"freq_hz": 1.0}, headers=hdr)
            sid = api.post("/api/sessions", json={"name": "fuzz"}, headers=hdr).json()["id"]
            wait_for(lambda: api.get(f"/api/sessions/{sid}").json()["duration_s"] > 1.0, 30, what="a recording")
            api.post(f"/api/sessions/{sid}/stop", headers=hdr)
            yield s, hdr, sid


def realistic(case, use, hdr, sid):
    """Give a case the values a real client has (some of the time)."""
    if not use:
        return case
    if case.path_parameters and "session_id" in case.path_parameters:
        case.path_parameters["session_id"] = sid
    case.headers = {**(case.headers or {}), **hdr}
    if isinstance(case.body, dict) and "client_id" in case.body:
        case.body["client_id"] = hdr["X-Fintwin-Client"]
    return case


def test_every_operation_answers_within_its_schema_whatever_it_is_sent(world):
    server, hdr, sid = world
    schema = schemathesis.openapi.from_url(server.url + "/openapi.json")
    ops = [result.ok() for result in schema.get_all_operations()]
    assert len(ops) > 30
    failures, calls = [], 0
    for op in ops:
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
            strategy = st.tuples(op.as_strategy(generation_mode=mode), st.booleans()).map(
                lambda pair: realistic(pair[0], pair[1], hdr, sid)
            )

            @given(case=strategy)
            @settings(
                max_examples=EXAMPLES,
                deadline=None,
                derandomize=True,
                database=None,
                suppress_health_check=list(HealthCheck),
            )
            def run(case):
                nonlocal calls
                calls += 1
                case.call_and_validate(base_url=server.url, timeout=30, checks=CHECKS)

            try:
                run()
            except Unsatisfiable:
                assert mode is GenerationMode.NEGATIVE  # nothing to get wrong: no parameters, no body
            except (Exception, BaseExceptionGroup) as exc:  # every operation's failure, reported together
                failures.append(
                    f"{op.method.upper()} {op.path} ({mode.value}): {exc!r} {getattr(exc, 'exceptions', '')}"[:2000]
                )
    assert not failures, "\n\n".join(failures)
    assert calls > 300
    assert httpx.get(server.url + "/api/health", timeout=10).status_code == 200  # still up
