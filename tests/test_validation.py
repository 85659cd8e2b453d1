"""Nested bad input, from outside: NaN, infinity, 401-digit integers and lone surrogates at any
depth of a body are a 422 naming the value, change nothing and save nothing; a stored profile
that no longer loads is listed as broken, never a 500 (issue 18, item 6).

The bodies are sent as raw bytes: Python's json writes NaN, a browser or curl sends anything."""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient
from helpers import wait_for

from app.config import Settings
from app.server import create_app

BIG = "9" * 401


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    settings = Settings(
        link_url="sim://?seed=181&noise=0&truth=model",
        data_dir=tmp_path_factory.mktemp("valid"),
        viser=False,
        allowed_hosts=["testserver"],
    )
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        wait_for(lambda: c.get("/api/link").json()["state"] == "up", what="the link")
        yield c


def send(client, method, path, raw: str):
    return client.request(
        method, path, content=raw.encode("utf-8", "surrogatepass"), headers={"content-type": "application/json"}
    )


PARAMS = [  # (params as raw JSON, where the fault is)
    ('{"numerics": {"n_elements": NaN}}', ["numerics", "n_elements"]),
    ('{"numerics": {"n_elements": -Infinity}}', ["numerics", "n_elements"]),
    ('{"numerics": {"dt_s": Infinity}}', ["numerics", "dt_s"]),
    ('{"servos": {"left": [{"direction": NaN}, {}, {}]}}', ["servos", "left", 0, "direction"]),
    ('{"fin": {"force_scale": ' + BIG + "}}", ["fin", "force_scale"]),
    ('{"numerics": {"n_elements": -' + BIG + "}}", ["numerics", "n_elements"]),
    ('{"body": {"imu_position_m": [' + BIG + ", 0, 0]}}", ["body", "imu_position_m", 0]),
    ('{"fin": {"force_scale": 9007199254740993}}', ["fin", "force_scale"]),
    ('{"numerics": {"quadrature": "\\ud800"}}', ["numerics", "quadrature"]),
    ('{"fin": {"\\udfff": 1}}', ["fin", "\ufffd" * 3]),  # a name is quoted back replaced
]


@pytest.mark.parametrize("params, where", PARAMS)
def test_a_bad_model_parameter_at_any_depth_is_422_and_changes_nothing(client, params, where):
    before = client.get("/api/model").json()
    r = send(client, "PUT", "/api/model", '{"variant": "extended", "params": ' + params + "}")
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == ["body", "params", *where]
    assert client.get("/api/model").json() == before


@pytest.mark.parametrize("params, where", PARAMS)
def test_a_bad_what_if_parameter_at_any_depth_is_422(client, params, where):
    r = send(client, "POST", "/api/sessions/1/whatif", '{"params": ' + params + "}")
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == ["body", "params", *where]


PROFILES = [  # (the profile's other fields as raw JSON, where the fault is)
    ('"params": {"numerics": {"n_elements": NaN}}', ["params", "numerics", "n_elements"]),
    ('"params": {"fin": {"force_scale": ' + BIG + "}}", ["params", "fin", "force_scale"]),
    (
        '"params": {"servos": {"left": [{"direction": -Infinity}, {}, {}]}}',
        ["params", "servos", "left", 0, "direction"],
    ),
    ('"params": {}, "source": {"x": NaN}', ["source", "x"]),
    ('"params": {}, "source": {"deep": [[{"x": ' + BIG + "}]]}", ["source", "deep", 0, 0, "x"]),
    ('"params": {}, "fit": {"x": Infinity}', ["fit", "x"]),
    ('"params": {}, "fit": {"fitted": "abc"}', ["fit", "fitted"]),
    ('"params": {}, "fit": {"fitted": {"fin.force_scale": "abc"}}', ["fit", "fitted", "fin.force_scale"]),
    ('"params": {}, "fit": {"fitted": {"fin.force_scale": {"value": "abc"}}}', ["fit", "fitted", "fin.force_scale"]),
    ('"params": {}, "notes": "\\ud800"', ["notes"]),
    ('"params": {}, "created_wall": ' + BIG, ["created_wall"]),
]


@pytest.mark.parametrize("fields, where", PROFILES)
def test_a_profile_that_does_not_validate_is_refused_and_never_saved(client, fields, where):
    r = send(client, "POST", "/api/profiles", '{"fintwin_profile": 1, "name": "bad-one", ' + fields + "}")
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"] == ["body", *where], r.text
    listed = client.get("/api/profiles")
    assert listed.status_code == 200 and listed.json()["profiles"] == []
    assert client.get("/api/profiles/bad-one").status_code == 404


def test_a_stored_profile_that_no_longer_loads_is_listed_as_broken(client):
    folder = client.app.state.settings.data_dir / "profiles"
    good = {"fintwin_profile": 1, "name": "good", "params": {}}
    assert client.post("/api/profiles", json=good).status_code == 201
    files = {  # what a hand edit, another version or a half-written disk leaves behind
        "nan": '{"fintwin_profile": 1, "name": "nan", "params": {"fin": {"force_scale": NaN}}}',
        "fitted": '{"fintwin_profile": 1, "name": "fitted", "params": {}, "fit": {"fitted": "abc"}}',
        "notes": '{"fintwin_profile": 1, "name": "notes", "params": {}, "notes": "\\ud800"}',
        "huge": '{"fintwin_profile": 1, "name": "huge", "params": {"numerics": {"n_elements": ' + BIG + "}}}",
        "cut": '{"fintwin_profile": 1, "name": "cut", "par',
        "deep": '{"fintwin_profile": 1, "name": "deep", "params": {}, "source": ' + "[" * 5000 + "]" * 5000 + "}",
        "list": "[1, 2]",
        "binary": "\x00\xff\xfe",
    }
    try:
        for name, text in files.items():
            (folder / f"{name}.json").write_bytes(text.encode("latin-1"))
        r = client.get("/api/profiles")
        assert r.status_code == 200, r.text
        listed = {p["name"]: p for p in r.json()["profiles"]}
        assert set(listed) == {"good", *files}
        assert "broken" not in listed["good"]
        for name in files:
            assert listed[name]["broken"], name
            assert client.get(f"/api/profiles/{name}").status_code < 500
            json.dumps(listed[name], allow_nan=False).encode("utf-8")
        # a broken profile cannot be predicted with either, and the model stays as it was
        before = client.get("/api/model").json()
        assert client.put("/api/model", json={"profile": "nan"}).status_code == 422
        assert client.get("/api/model").json() == before
    finally:
        for name in files:
            (folder / f"{name}.json").unlink()
        client.delete("/api/profiles/good")
