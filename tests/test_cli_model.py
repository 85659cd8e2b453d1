"""``fintwin simulate`` and ``fintwin study`` as a user runs them."""

import csv
import json

import pytest
from helpers import fintwin


def test_simulate_json_has_the_summary_and_names_the_variant():
    out = fintwin("simulate", "--json", "--duration-s", "4", "--variant", "extended", check=True)
    data = json.loads(out.stdout)
    for key in (
        "mean_speed_m_s",
        "final_speed_m_s",
        "peak_thrust_N",
        "peak_accel_m_s2",
        "final_x_m",
        "final_y_m",
        "final_heading_deg",
        "variant",
        "flags",
    ):
        assert key in data
    assert data["variant"] == "extended" and data["flags"]["body_drag"] is True
    assert 0.05 < data["mean_speed_m_s"] < 0.5
    assert data["final_heading_deg"] == pytest.approx(0.0, abs=1e-9)


def test_simulate_turns_with_one_fin_scaled_down():
    data = json.loads(
        fintwin(
            "simulate", "--json", "--scale-right", "0.3", "--variant", "extended", "--duration-s", "5", check=True
        ).stdout
    )
    assert data["final_heading_deg"] < -5 and data["final_y_m"] < 0


def test_simulate_writes_the_time_series(tmp_path):
    path = tmp_path / "run.csv"
    fintwin("simulate", "--duration-s", "2", "--dt-s", "0.002", "--csv", str(path), check=True)
    rows = list(csv.DictReader(path.open()))
    assert len(rows) == 1001
    for col in (
        "t_s",
        "gamma_left_deg",
        "beta_right_deg",
        "X_N",
        "du_dt_m_s2",
        "u_m_s",
        "x_m",
        "psi_deg",
        "imu_ax_m_s2",
        "imu_gz_rad_s",
        "Fn_left_N",
        "quasi_static_accel_m_s2",
    ):
        assert col in rows[0]
    assert float(rows[-1]["t_s"]) == pytest.approx(2.0)
    assert float(rows[150]["gamma_left_deg"]) == pytest.approx(90.0)  # t = 0.3 s: end of the power stroke


def test_simulate_prints_a_readable_summary():
    out = fintwin("simulate", "--duration-s", "2", check=True).stdout
    assert "variant paper" in out and "peak thrust" in out and "m/s" in out


@pytest.mark.parametrize(
    "args, says",
    [
        (["--tr-pwr", "0.6", "--tr-rec", "0.6"], "--tr-rec 0.6: tr_pwr + tr_rec must be <= 1"),
        (["--freq-hz", "0"], "--freq-hz 0.0: must be > 0"),
        (["--freq-hz", "nan"], "--freq-hz nan: must be finite"),
        (["--gamma1-deg", "100"], "--gamma1-deg 100.0: must be within +/- 90 deg"),
        (["--freq-hz", "2.5"], "above its limit 600 deg/s"),
        (["--duration-s", "-1"], "--duration-s -1.0"),
        (["--dt-s", "1"], "--dt-s 1.0"),
        (["--set", "fin.span_m=-0.1"], "--set fin.span_m=-0.1: must be > 0"),
        (["--set", "nonsense"], "--set 'nonsense'"),
        (["--variant", "fancy"], "invalid choice: 'fancy'"),
        (["--scale-left", "x"], "invalid float value: 'x'"),
    ],
)
def test_bad_options_exit_nonzero_with_one_line(args, says):
    out = fintwin("simulate", *args)
    assert out.returncode != 0
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert says in lines[0]
    assert out.stdout == ""


def test_study_writes_the_papers_tables_and_an_offline_page(tmp_path):
    out = fintwin("study", "--out", str(tmp_path), "--speeds", "0,0.1,0.2", check=True)
    assert "power.csv" in out.stdout
    for name in ("power", "recovery"):
        rows = list(csv.DictReader((tmp_path / f"{name}.csv").open()))
        assert list(rows[0]) == ["speed_m_s", "gamma_deg", "alpha_deg", "rel_speed_m_s", "Fn_N", "Fs_N", "Fc_N", "Fx_N"]
        assert len(rows) == 3 * 91
        assert {float(r["speed_m_s"]) for r in rows} == {0.0, 0.1, 0.2}
    page = (tmp_path / "index.html").read_text()
    assert "Plotly.newPlot" in page and "<script src=" not in page  # self-contained: opens offline


def test_study_refuses_bad_speeds(tmp_path):
    out = fintwin("study", "--out", str(tmp_path), "--speeds", "0,fast")
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1 and "--speeds" in out.stderr
