"""The repository keeps its promises: the README's commands, CI, no third-party assets."""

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
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q",
                    "-w", str(tmp_path), str(ROOT)], check=True, capture_output=True, timeout=300)
    (wheel,) = tmp_path.glob("fintwin-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for f in ("static/index.html", "static/style.css", "static/js/main.js", "static/js/sessions.js",
              "model/_kernels.py", "app/link/sim/protocol_sim.py"):
        assert f in names, f
