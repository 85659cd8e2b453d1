"""One home per rule (docs/architecture.md, "Where each rule lives"): each test fails when a
second home appears, a list typed again where it should be made from its home."""

import argparse
import re
import typing
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app import lab, statuses
from app.api import errors
from app.api.schemas import ModelIn, ReplayIn, SpeedIn, WhatIfIn
from app.cli import build_parser, serve
from app.cli.common import GAIT_OPTIONS
from app.config import Settings
from app.profiles import ProfileError
from app.server import create_app
from app.session import replay
from app.session.faults import StoreError
from app.session.tracker import TrackError
from model.params import BUILT_IN_VARIANTS, DEFAULT_VARIANT, GAIT_FIELDS, BuiltInVariant, VariantName
from model.servos import SERVO_NAMES

ROOT = Path(__file__).resolve().parents[1]


def sources(*suffixes: str) -> dict[str, str]:
    """The text of every source file under app/, model/ and static/ (relative path -> text)."""
    out = {}
    for folder in ("app", "model", "static"):
        for p in (ROOT / folder).rglob("*"):
            if p.suffix in suffixes and "__pycache__" not in p.parts and p.name != "stream-types.js":
                out[str(p.relative_to(ROOT))] = p.read_text(encoding="utf-8")
    return out


def subparsers() -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def options(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {opt: a for a in parser._actions for opt in a.option_strings}


# --- the variants -------------------------------------------------------------------------------
def test_the_variants_names_are_typed_only_in_their_home():
    found = [
        f"{path}:{n + 1}"
        for path, text in sources(".py", ".js", ".html").items()
        if path != "model/params.py"
        for n, line in enumerate(text.splitlines())
        if re.search(r"""["'](extended|paper)["']""", line) and not re.search(r"""[xy]ref: ["']paper["']""", line)
    ]  # plotly's own "paper" coordinates
    assert not found, f"a variant's name typed outside model/params.py: {found}"


def test_every_choice_of_a_variant_is_made_from_its_home():
    assert BUILT_IN_VARIANTS == typing.get_args(BuiltInVariant) and DEFAULT_VARIANT in BUILT_IN_VARIANTS
    assert typing.get_args(VariantName) == (*BUILT_IN_VARIANTS, "custom")
    assert typing.get_args(Settings.model_fields["variant"].annotation) == BUILT_IN_VARIANTS
    assert Settings.model_fields["variant"].default == DEFAULT_VARIANT
    with_variant = {name: options(p)["--variant"] for name, p in subparsers().items() if "--variant" in options(p)}
    assert {"serve", "simulate", "sweep", "optimize"} <= set(with_variant)
    for name, action in with_variant.items():
        assert tuple(action.choices or ()) == BUILT_IN_VARIANTS, name
    for schema in (ModelIn, WhatIfIn):
        assert all(re.fullmatch(schema.model_fields["variant"].metadata[0].pattern, v) for v in BUILT_IN_VARIANTS)
        assert not re.fullmatch(schema.model_fields["variant"].metadata[0].pattern, "custom")


# --- the CLI's options: from GAIT_FIELDS and Settings ---------------------------------------------
def test_the_clis_gait_options_are_the_gaits_fields():
    assert GAIT_OPTIONS == tuple(("--" + f.user_name.replace("_", "-"), f.name, f.factor) for f in GAIT_FIELDS)
    simulate = options(subparsers()["simulate"])
    for f in GAIT_FIELDS:
        action = simulate["--" + f.user_name.replace("_", "-")]
        assert f.doc in (action.help or "") and f.allowed() in (action.help or "")
    # the names people type today
    assert {"--freq-hz", "--gamma1-deg", "--beta-pwr-deg", "--stroke-plane-deg"} <= set(simulate)


def test_serves_options_are_the_settings_fields():
    opts = options(subparsers()["serve"])
    dests = {a.dest for a in opts.values()} - {"help", "open"}
    assert dests == set(Settings.model_fields)
    for name, field in Settings.model_fields.items():
        action = opts[serve.option_of(name)]
        assert field.description and field.description in (action.help or ""), name
    assert set(serve.SPELLING) | set(serve.METAVAR) <= set(Settings.model_fields)
    # the names people type today
    assert {
        "--link",
        "--host",
        "--port",
        "--viser-port",
        "--data",
        "--token",
        "--variant",
        "--profile",
        "--record",
        "--no-viser",
        "--refit-s",
        "--allow-host",
        "--link-host",
        "--open",
    } <= set(opts)
    # no setting's default or bound typed again in serve.py
    text = (ROOT / "app" / "cli" / "serve.py").read_text(encoding="utf-8")
    assert "Field(" not in text and "default 8000" not in text and "default 10" not in text


def test_serve_takes_each_option_as_its_setting(tmp_path):
    args = build_parser().parse_args(
        [
            "serve",
            "--link",
            "sim://?seed=3",
            "--data",
            str(tmp_path),
            "--no-viser",
            "--allow-host",
            "a.example",
            "--allow-host",
            "b.example",
            "--port",
            "0",
            "--record",
            "--variant",
            BUILT_IN_VARIANTS[-1],
            "--refit-s",
            "0",
        ]
    )
    s = serve.settings_from(args)
    assert (s.link_url, s.data_dir, s.viser, s.allowed_hosts, s.port, s.record, s.variant, s.refit_s) == (
        "sim://?seed=3",
        tmp_path,
        False,
        ["a.example", "b.example"],
        0,
        True,
        BUILT_IN_VARIANTS[-1],
        0.0,
    )
    assert serve.settings_from(build_parser().parse_args(["serve"])).port == Settings.model_fields["port"].default


# --- joints, objectives, replay speeds: served, not typed in the page ----------------------------------
def test_the_page_types_no_joint_objective_or_speed_list():
    page = sources(".js", ".html")
    for path, text in page.items():
        assert not re.search(r"""["']L1["']""", text), f"{path} names the joints: GET /api/gait/fields has them"
        assert not re.search(r"min: -90|max: 90", text), f"{path} types the servos' limits"
        for objective in lab.OBJECTIVES:
            assert objective not in text, f"{path} names the objective {objective}: GET /api/lab/metrics has them"
        assert not re.search(r"SPEEDS\s*=\s*\[", text), f"{path} types the replay's speeds: GET /api/replay/speeds"
    html = page["static/index.html"]
    assert re.search(r'<select id="opt-objective"[^>]*></select>', html), "the objectives come from the API"


def test_the_api_takes_the_rules_from_their_homes():
    assert errors._POSE_INDEX == {n: i for i, n in enumerate(SERVO_NAMES)}
    assert lab.OBJECTIVES == typing.get_args(lab.ObjectiveName) == tuple(lab.OBJECTIVE_LABELS)
    assert set(lab.TARGET_UNITS) <= set(lab.OBJECTIVES)
    for schema in (ReplayIn, SpeedIn):
        bounds = {type(m).__name__: m for m in schema.model_fields["speed"].metadata}
        assert (bounds["Ge"].ge, bounds["Le"].le) == (replay.MIN_SPEED, replay.MAX_SPEED)
    assert ReplayIn.model_fields["speed"].default == replay.DEFAULT_SPEED
    assert replay.SPEED_CHOICES[0] == replay.MIN_SPEED and replay.SPEED_CHOICES[-1] == replay.MAX_SPEED
    assert replay.DEFAULT_SPEED in replay.SPEED_CHOICES and list(replay.SPEED_CHOICES) == sorted(replay.SPEED_CHOICES)


def test_the_api_serves_the_rules_the_page_takes(tmp_path):
    settings = Settings(
        link_url="sim://?seed=7&noise=0&truth=model", data_dir=tmp_path, viser=False, allowed_hosts=["testserver"]
    )
    with TestClient(create_app(settings)) as client:
        assert client.get("/api/profiles").json()["variants"] == list(BUILT_IN_VARIANTS)
        joints = client.get("/api/gait/fields").json()["joints"]
        assert [j["name"] for j in joints] == list(SERVO_NAMES)
        servos = client.app.state.twin.params.servos.all()
        assert [(j["min"], j["max"]) for j in joints] == [(s.min_deg, s.max_deg) for s in servos]
        metrics = client.get("/api/lab/metrics").json()
        assert [o["name"] for o in metrics["objective_choices"]] == metrics["objectives"] == list(lab.OBJECTIVES)
        assert {o["name"]: o["target"] for o in metrics["objective_choices"] if o["target"]} == lab.TARGET_UNITS
        speeds = client.get("/api/replay/speeds").json()
        assert speeds == {
            "min": replay.MIN_SPEED,
            "max": replay.MAX_SPEED,
            "default": replay.DEFAULT_SPEED,
            "choices": list(replay.SPEED_CHOICES),
        }


# --- an error's HTTP status: decided in app/statuses.py -------------------------------------------------
def test_no_error_class_carries_its_own_http_status():
    found = [
        f"{path}:{n + 1}"
        for path, text in sources(".py").items()
        if path != "app/statuses.py"
        for n, line in enumerate(text.splitlines())
        if re.match(r"\s+status(: int)? = \d{3}\b", line)
    ]
    assert not found, f"an HTTP status decided outside app/statuses.py: {found}"


def all_subclasses(cls: type) -> set[type]:
    out = set()
    for sub in cls.__subclasses__():
        out |= {sub, *all_subclasses(sub)}
    return out


@pytest.mark.parametrize("base", [StoreError, ProfileError, TrackError])
def test_every_error_of_ours_has_its_status_in_the_one_table(base):
    for cls in {base, *all_subclasses(base)}:
        assert statuses.status_of(cls.__new__(cls)) is not None, cls
