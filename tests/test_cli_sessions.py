"""``fintwin sessions`` on a store with a recorded session."""

import csv
import json

import numpy as np
import pytest
from helpers import fintwin
from sessions_fixture import record

from app.session import tracker
from app.session.store import Store


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = tmp_path_factory.mktemp("data")
    sid = record(Store.open(d), 6.0, name="cli run")
    return d, sid


def test_list(data):
    d, sid = data
    out = fintwin("sessions", "--data", str(d), "list", check=True).stdout
    assert "cli run" in out and "done" in out
    js = json.loads(fintwin("sessions", "--data", str(d), "list", "--json", check=True).stdout)
    assert js[0]["id"] == sid and js[0]["samples"] == 600


def test_export_csv_and_mcap(data, tmp_path):
    d, sid = data
    out = tmp_path / "s.csv"
    fintwin("sessions", "--data", str(d), "export", str(sid), "--format", "csv", "--out", str(out), check=True)
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 600 and "pred_ax_m_s2" in rows[0]
    m = tmp_path / "s.mcap"
    fintwin("sessions", "--data", str(d), "export", str(sid), "--format", "mcap", "--out", str(m), check=True)
    assert m.read_bytes()[:8] == b"\x89MCAP0\r\n"
    c = tmp_path / "c.csv"
    fintwin("sessions", "--data", str(d), "export", str(sid), "--table", "comparison", "--out", str(c), check=True)
    assert c.read_text().startswith("segment,")


def test_import_tracker_and_compare(data, tmp_path):
    d, sid = data
    t = np.arange(0, 4, 1 / 25)
    f = tmp_path / "run.csv"
    f.write_text(tracker.synthetic_csv(t, 0.2 * t, 0 * t))
    out = fintwin("sessions", "--data", str(d), "import-tracker", str(sid), str(f), "--offset-s", "1.0", check=True)
    assert "offset 1.000 s (given)" in out.stdout
    js = json.loads(fintwin("sessions", "--data", str(d), "compare", str(sid), "--json", check=True).stdout)
    assert js["overall"]["correlation"] == pytest.approx(1.0, abs=1e-3) and len(js["segments"]) == 1  # levelled
    assert "mean_0" in js["folding"]
    text = fintwin("sessions", "--data", str(d), "compare", str(sid), check=True).stdout
    assert "rmse" in text and "gait 0" in text


def test_what_if_from_the_command_line(data):
    d, sid = data
    js = json.loads(
        fintwin("sessions", "--data", str(d), "compare", str(sid), "--json", "--variant", "extended", check=True).stdout
    )
    assert js["model"]["what_if"] is True and js["model"]["variant"] == "extended"


@pytest.mark.parametrize(
    "args, says",
    [
        (["export", "999", "--out", "/tmp/x.csv"], "no session 999"),
        (["compare", "999"], "no session 999"),
        (["import-tracker", "1", "/nonexistent.csv"], "No such file"),
    ],
)
def test_errors_are_one_line(data, args, says):
    d, _ = data
    out = fintwin("sessions", "--data", str(d), *args)
    assert out.returncode == 1 and says in out.stderr and len(out.stderr.strip().splitlines()) == 1


def test_smooth_writes_the_path_with_its_spread(data, tmp_path):
    d, sid = data
    out = tmp_path / "path.csv"
    r = fintwin("sessions", "--data", str(d), "smooth", str(sid), "--out", str(out), "--json", check=True)
    js = json.loads(r.stdout)
    assert js["samples"] > 300 and js["points"] == str(out)
    rows = list(csv.DictReader(out.open()))
    assert {"t_s", "x_m", "x_std_m", "speed_m_s", "speed_std_m_s", "heading_rad"} <= set(rows[0])
    assert all(float(row["speed_std_m_s"]) > 0 for row in rows)
    bad = fintwin("sessions", "--data", str(d), "smooth", str(sid), "--track", "99")
    assert bad.returncode == 1 and "no track 99" in bad.stderr
