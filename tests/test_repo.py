"""The repository keeps its promises: the README's commands, CI, no third-party assets, docs
that stand on their own, generated files that are fresh."""

import json
import re
import subprocess

from helpers import ROOT


def readme_commands():
    text = (ROOT / "README.md").read_text()
    return [line.strip() for line in text.splitlines() if line.startswith("    python3 -m venv")]


def test_ci_runs_the_readmes_test_command():
    install_and_run, test = readme_commands()
    assert "pytest" in test and "fintwin serve" in install_and_run
    ci = (ROOT / ".ci" / "run").read_text().strip().splitlines()
    assert ci[-1].strip() == test


def test_no_third_party_or_minified_assets_in_static():
    files = subprocess.run(["git", "ls-files", "static"], cwd=ROOT, capture_output=True, text=True).stdout.split()
    for f in files or [p.relative_to(ROOT).as_posix() for p in (ROOT / "static").rglob("*") if p.is_file()]:
        path = ROOT / f
        assert path.stat().st_size < 150_000, f
        assert not re.search(r"\.min\.(js|css)$", f), f


def test_the_wheel_carries_the_dashboard(tmp_path):
    """A non-editable install (the Docker image) serves static/ from the package."""
    import sys
    import zipfile

    # Build as the Dockerfile does: pip fetches the build backend named in pyproject.toml.
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path), str(ROOT)],
        check=True,
        capture_output=True,
        timeout=300,
    )
    (wheel,) = tmp_path.glob("fintwin-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for f in (
        "static/index.html",
        "static/style.css",
        "static/js/main.js",
        "static/js/sessions.js",
        "model/_kernels_physics.py",
        "model/_kernel_env.py",
        "app/link/sim/protocol_sim.py",
    ):
        assert f in names, f


def test_the_streams_schema_and_typedefs_are_generated_from_its_one_definition():
    """docs/stream.schema.json and static/js/stream-types.js come from app/stream.py:
    `python -m app.stream_schema --write` after changing a message."""
    from app import stream_schema

    for rel, make in stream_schema.GENERATED.items():
        stale = f"{rel} is stale: python -m app.stream_schema --write"
        assert (ROOT / rel).read_text(encoding="utf-8") == make(), stale


def test_every_dashboard_module_is_type_checked():
    """Every module of static/js/ starts with `// @ts-check` (the generated stream-types.js too:
    app/stream_schema.py writes it), so a new module cannot skip tsc's check in .ci/run, which
    runs it with static/jsconfig.json."""
    modules = sorted((ROOT / "static" / "js").glob("*.js"))
    assert len(modules) > 30
    unchecked = [p.name for p in modules if not p.read_text(encoding="utf-8").startswith("// @ts-check\n")]
    assert not unchecked, f"start these with // @ts-check: {unchecked}"
    ci = (ROOT / ".ci" / "run").read_text()
    assert ci.index(".venv/bin/mypy") < ci.index("npx tsc -p static/jsconfig.json") < ci.index("-m pytest")


def test_a_stream_message_without_its_own_docstring_is_refused():
    """Its description in the schema and the typedefs is its own docstring, never dataclass's
    signature text (``Holder(*, client_id: 'str', ...)``, issue 22)."""
    import pytest

    from app import stream

    with pytest.raises(TypeError, match="Nameless has no docstring"):

        @stream.wire
        class Nameless(stream.Wire):
            x: float = stream.doc("a value")

    n = len(stream.REGISTRY)
    generated = (ROOT / "static/js/stream-types.js").read_text(encoding="utf-8")
    assert "(*," not in generated and len(stream.REGISTRY) == n
    assert all(cls.DOC and not cls.DOC.startswith(cls.__name__ + "(") for cls in stream.REGISTRY)


def test_every_stream_message_is_valid_against_its_own_schema():
    import jsonschema

    from app import stream, stream_schema
    from app.testing import synthetic_sample

    schema = stream_schema.stream_schema()
    msgs = [
        synthetic_sample(1.0, 0.1, 0.2),
        stream.Pong(),
        stream.AckEvent(source="live", wall_s=1.0, command="GAIT", seq=1, t_effective_s=2.0, gait={"freq_hz": 1.0}),
        stream.Replay(state="playing", session_id=3, name="x", position_s=1.0, first_s=0.0, last_s=9.0),
    ]
    for m in msgs:
        jsonschema.validate(json.loads(m.to_json()), schema)
    bad = json.loads(synthetic_sample(1.0, 0.1, 0.2).to_json())
    bad["t_s"] = "soon"
    import pytest

    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema)


def test_nothing_in_the_repo_points_outside_it():
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True).stdout.split()
    # the names are split so that this file does not name them itself
    outside = re.compile("|".join([r"\.\./" + "shared", "MODEL" + r"\.md", "DESIGN" + r"\.md", "FIELD" + "-NOTES"]))
    bad = [
        f
        for f in files
        if not f.endswith(".png")
        and (ROOT / f).is_file()
        and outside.search((ROOT / f).read_text(encoding="utf-8", errors="replace"))
    ]
    assert not bad, f"these files point outside the repo: {bad}"


def test_ci_checks_the_container_the_readme_documents():
    """.ci/container builds this Dockerfile on a base given as a build argument (its default
    the official Python image), and checks the image with the token the README's docker
    command uses; .ci/run starts it before anything else that takes time."""
    dockerfile = (ROOT / "Dockerfile").read_text()
    assert re.search(r"^ARG BASE_IMAGE=python:3\.\d+-slim$", dockerfile, re.M)
    assert re.search(r"^FROM \$\{BASE_IMAGE\}$", dockerfile, re.M)
    readme = (ROOT / "README.md").read_text()
    tokens = set(re.findall(r"docker run .*-e FINTWIN_TOKEN=(\S+)", readme))
    container = (ROOT / ".ci" / "container").read_text()
    assert tokens == set(re.findall(r"^TOKEN=(\S+)", container, re.M)) and len(tokens) == 1
    assert "buildah bud --quiet --isolation chroot --build-arg BASE_IMAGE=" in container
    assert "buildah run --isolation chroot" in container
    ci = (ROOT / ".ci" / "run").read_text()
    assert ci.index("$sudo .ci/container >") < ci.index("chromium gcc-avr") < ci.index("-m pytest")


def test_architecture_names_every_module():
    """docs/architecture.md's "Modules" lists every module of model/, app/ and its folders, and
    static/js/, under its folder, and nothing that is not there (a module added, moved or
    deleted must be said there)."""
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    section = text.split("\n## Modules", 1)[1].split("\n## ", 1)[0]
    listed: set[str] = set()
    folder = None
    for line in section.splitlines():
        m = re.fullmatch(r"`([a-z/_]+)/`", line.strip())
        if m:
            folder = m.group(1)
            continue
        m = re.match(r"- `([A-Za-z0-9_.-]+\.(?:py|js))`:", line)
        if m and folder:
            listed.add(f"{folder}/{m.group(1)}")
    folders = ("model", "app", "app/api", "app/cli", "app/link", "app/link/sim", "app/session", "static/js")
    present = {
        f"{d}/{p.name}"
        for d in folders
        for p in (ROOT / d).iterdir()
        if p.suffix in (".py", ".js") and p.name != "__init__.py"
    }
    assert listed == present, (sorted(present - listed), sorted(listed - present))


def test_the_buses_header_names_every_topic_the_page_uses():
    """static/js/bus.js's header lists the topics (in double quotes), and they are exactly those
    that the page's modules publish (``emit``) or subscribe to (``on``): a topic added, renamed or
    dropped must be said there. A topic published and never heard, or heard and never published,
    is a mistake too (one was: "reconnecting", which the banner reads from stream.js itself)."""
    js = ROOT / "static" / "js"
    header = []
    for line in (js / "bus.js").read_text(encoding="utf-8").splitlines()[1:]:
        if not line.startswith("//"):
            break
        header.append(line)
    listed = set(re.findall(r'"([a-z0-9-]+)"', "\n".join(header).split("Topics:", 1)[1]))
    source = "\n".join(p.read_text(encoding="utf-8") for p in sorted(js.glob("*.js")))
    emitted = set(re.findall(r'\bemit\("([a-z0-9-]+)"', source))
    heard = set(re.findall(r'\bon\("([a-z0-9-]+)"', source))
    for loop in re.findall(r"for \(const topic of \[([^\]]*)\]\) on\(topic", source):
        heard |= set(re.findall(r'"([a-z0-9-]+)"', loop))
    assert listed == emitted | heard, (sorted((emitted | heard) - listed), sorted(listed - (emitted | heard)))
    assert emitted == heard, (sorted(emitted - heard), sorted(heard - emitted))
