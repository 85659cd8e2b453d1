"""The gait lab (docs/gait-lab.md): steady-state metrics of a batch, sweeps from the command line
(local and Dask, resumed), the optimiser, and the map and optimiser over HTTP."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from app.testing import ROOT, Serve, fintwin, wait_for
from model import FishParams, Gait, simulate
from model.lab import Axis, Steady, cycle_steps, evaluate, evaluate_points, points
from model.params import DEG

SMALL = ["--vary", "freq_hz=0.5:2:4", "--vary", "gamma1_deg=30:90:4"]


def sweep(tmp_path, *args, name="t.csv", check=True):
    out = tmp_path / name
    r = fintwin("sweep", *args, "--out", str(out), "--json", check=check, timeout=600)
    return r, out


# --- the model ------------------------------------------------------------------------------
def test_steady_state_metrics_match_a_long_simulation():
    p = FishParams.variant("extended")
    gaits = [Gait(freq_hz=1.3, gamma1_rad=70 * DEG), Gait(freq_hz=0.8, scale_right=0.6)]
    table = evaluate(gaits, p)
    for i, g in enumerate(gaits):
        ref = simulate(g, p, 120.0, sample_dt_s=0.01).summary.mean_speed_m_s
        assert table.columns["speed_m_s"][i] == pytest.approx(ref, rel=5e-3)
    assert table.steady.all() and (table.columns["steady_after_s"] < 60).all()
    # the turning gait turns toward its weaker (right) fin with a finite radius, the straight one not
    assert table.columns["yaw_rate_rad_s"][1] < -0.01 and np.isfinite(table.columns["turn_radius_m"][1])
    assert abs(table.columns["yaw_rate_rad_s"][0]) < 1e-9 and np.isinf(table.columns["turn_radius_m"][0])
    assert (table.columns["power_W"] > 0).all() and (table.columns["cost_of_transport"] > 0).all()


def test_numba_and_numpy_agree_and_infeasible_gaits_are_marked():
    # (1.3 Hz: a step of its own, 2.497 ms, beside the others' 2.5 ms)
    gaits = [Gait(), Gait(freq_hz=4.0, gamma1_rad=90 * DEG), Gait(freq_hz=1.3, scale_right=0.7)]
    a = evaluate(gaits, None, Steady(max_cycles=12))
    b = evaluate(gaits, None, Steady(max_cycles=12), backend="numpy")
    for name in ("speed_m_s", "power_W", "yaw_rate_rad_s"):
        np.testing.assert_allclose(a.columns[name], b.columns[name], rtol=1e-9)
    assert list(a.feasible) == [True, False, True] and "servo L2" in a.why[1]
    assert a.columns["servo_speed_used"][1] > 1


def test_a_warm_started_grid_agrees_with_a_cold_one():
    pts = points([Axis("freq_hz", 0.6, 1.8, 8), Axis("gamma1_deg", 40, 90, 8)], Gait(), FishParams())
    warm = evaluate_points(pts, shape=(8, 8), warm=True)
    cold = evaluate_points(pts, shape=(8, 8), warm=False)
    np.testing.assert_allclose(warm.columns["speed_m_s"], cold.columns["speed_m_s"], rtol=0.02)
    assert warm.extra["warm"].sum() > 30 and np.nanmean(warm.columns["steady_after_s"]) < np.nanmean(
        cold.columns["steady_after_s"]
    )


# --- fintwin sweep ----------------------------------------------------------------------------
def test_a_4x4_sweep_rises_with_frequency_and_agrees_with_simulate(tmp_path):
    r, out = sweep(tmp_path, *SMALL)
    info = json.loads(r.stdout)
    assert info["rows"] == 16 and info["engine"] == "local"
    df = pd.read_csv(out)
    assert list(df.columns[:2]) == ["freq_hz", "gamma1_deg"] and len(df) == 16
    assert df["steady"].all() and df["feasible"].all()
    for _, group in df.groupby("gamma1_deg"):
        assert group.sort_values("freq_hz")["speed_m_s"].is_monotonic_increasing
    # every row against a 300 s simulation of its gait, the one `fintwin simulate` runs, in this
    # process (0.3 s of CPU a row here; the command took 3.9 s a row, nearly all of it its start),
    # and the command itself on one row, which must give that simulation's very number
    refs = [
        simulate(
            Gait(freq_hz=row.freq_hz, gamma1_rad=row.gamma1_deg * DEG), FishParams.variant("paper"), 300.0
        ).summary.mean_speed_m_s
        for row in df.itertuples()
    ]
    row = df.iloc[5]
    s = fintwin(
        "simulate",
        "--freq-hz",
        str(row.freq_hz),
        "--gamma1-deg",
        str(row.gamma1_deg),
        "--duration-s",
        "300",
        "--json",
        check=True,
    )
    assert json.loads(s.stdout)["mean_speed_m_s"] == pytest.approx(refs[5], rel=1e-9)
    for row, ref in zip(df.itertuples(), refs, strict=True):
        assert row.speed_m_s == pytest.approx(ref, rel=0.03), (row.freq_hz, row.gamma1_deg)


def test_dask_gives_the_same_table(tmp_path):
    pytest.importorskip("distributed")
    _, local = sweep(tmp_path, *SMALL, "--chunk-points", "4", name="local.csv")
    r, dask = sweep(tmp_path, *SMALL, "--chunk-points", "4", "--engine", "dask", "--workers", "2", name="dask.csv")
    assert json.loads(r.stdout)["engine"] == "dask"
    assert dask.read_text() == local.read_text()


def test_parquet_reads_back_in_pandas_with_a_fin_design_axis(tmp_path):
    pytest.importorskip("pyarrow")
    r, out = sweep(tmp_path, "--vary", "fin.span_m=0.05:0.09:3", "--vary", "freq_hz=0.8:1.6:2", name="fin.parquet")
    df = pd.read_parquet(out)
    assert list(df.columns[:2]) == ["fin.span_m", "freq_hz"] and len(df) == 6
    wider = df[df["freq_hz"] == 1.6].sort_values("fin.span_m")
    assert wider["power_W"].is_monotonic_increasing  # more blade, more power into the water
    assert wider["speed_m_s"].nunique() == 3
    assert df["steady"].dtype == bool


def test_an_interrupted_sweep_resumes_to_the_same_table(tmp_path):
    args = ["--vary", "freq_hz=0.6:1.8:6", "--vary", "gamma1_deg=40:90:6", "--chunk-points", "6"]
    _, whole = sweep(tmp_path, *args, name="whole.csv")
    out = tmp_path / "cut.csv"
    parts = tmp_path / "cut.csv.parts"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [sys.executable, "-m", "app", "sweep", *args, "--out", str(out)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_for(lambda: parts.is_dir() and any(parts.glob("part-*.csv")), 120, "the first part")
        proc.send_signal(signal.SIGINT)
        proc.wait(30)
    finally:
        proc.kill()
    done_before = len(list(parts.glob("part-*.csv")))
    assert not out.exists() and 1 <= done_before < 6
    refused = fintwin("sweep", *args, "--out", str(out), check=False)
    assert refused.returncode == 2 and "--resume" in refused.stderr
    r = fintwin("sweep", *args, "--out", str(out), "--resume", "--json")
    info = json.loads(r.stdout)
    assert info["chunks_resumed"] == done_before and info["rows"] == 36
    assert out.read_text() == whole.read_text() and not parts.exists()


@pytest.mark.parametrize(
    "args, says",
    [
        (["--vary", "warp_hz=1:2:3"], "is not a gait field"),
        (["--vary", "freq_hz=2:1:3"], "reversed range"),
        (["--vary", "freq_hz=1:2:0"], "1..256"),
        (["--vary", "freq_hz=1:2"], "LO:HI:N"),
        (["--vary", "gamma1_deg=30:120:4"], "within +/- 90"),
        (["--vary", "fin.pivot_to_tip_m=-1:0.1:3"], "fin.pivot_to_tip_m=-1"),
        (["--vary", "freq_hz=0.5:2:256", "--vary", "gamma1_deg=30:90:256"], "--yes"),
        (["--vary", "freq_hz=0.5:2:4", "--metrics", "speed,power_W"], "not a metric"),
    ],
)
def test_bad_axes_are_refused_before_any_work(tmp_path, args, says):
    r, out = sweep(tmp_path, *args, check=False)
    assert r.returncode == 2 and says in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not out.exists() and not (tmp_path / "t.csv.parts").exists()


# --- fintwin optimize -------------------------------------------------------------------------
def test_the_optimiser_beats_the_best_row_of_a_16x16_grid(tmp_path):
    space = ["--freq-hz", "1"]
    _, grid = sweep(
        tmp_path, "--vary", "gamma1_deg=30:90:16", "--vary", "tr_pwr=0.2:0.5:16", *space, "--metrics", "speed_m_s"
    )
    best = pd.read_csv(grid).query("feasible")["speed_m_s"].max()
    r = fintwin(
        "optimize",
        "--objective",
        "max-speed",
        "--fix",
        "freq_hz=1",
        "--within",
        "gamma1_deg=30:90",
        "--within",
        "tr_pwr=0.2:0.5",
        "--seed",
        "3",
        "--json",
        timeout=600,
    )
    found = json.loads(r.stdout)
    assert found["gait"]["freq_hz"] == 1.0 and 0.2 <= found["gait"]["tr_pwr"] <= 0.5
    assert found["metrics"]["speed_m_s"] >= best * (1 - 1e-9)
    assert found["metrics"]["speed_m_s"] >= found["current"]["metrics"]["speed_m_s"]
    again = fintwin(
        "optimize",
        "--objective",
        "max-speed",
        "--fix",
        "freq_hz=1",
        "--within",
        "gamma1_deg=30:90",
        "--within",
        "tr_pwr=0.2:0.5",
        "--seed",
        "3",
        "--json",
        timeout=600,
    )
    assert json.loads(again.stdout)["gait"] == found["gait"]  # deterministic for a seed


@pytest.mark.parametrize(
    "args, says",
    [
        (["--objective", "max-fun"], "must be one of"),
        (["--objective", "yaw-rate"], "yaw rate to reach"),
        (["--objective", "max-speed", "--within", "freq_hz=2:1"], "lower to a higher"),
        (["--objective", "max-speed", "--within", "gamma1_deg=0:200"], "within +/- 90"),
        (["--objective", "max-speed", "--fix", "freq_hz=1", "--within", "freq_hz=0.5:2"], "both fixed and searched"),
        (["--objective", "max-speed", "--within", "nope_deg=1:2"], "is not a gait field"),
    ],
)
def test_bad_objectives_and_bounds_are_refused(args, says):
    r = fintwin("optimize", *args, check=False)
    assert r.returncode == 2 and says in r.stderr, r.stderr


# --- over HTTP ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with Serve("--link", "sim://?seed=4", "--refit-s", "0", data_dir=tmp_path_factory.mktemp("lab")) as s:
        yield s


def identity(server, label: str) -> dict[str, str]:
    """A client of its own (POST /api/clients): the headers that prove it."""
    import httpx

    r = httpx.post(server.url + "/api/clients", json={"label": label}, timeout=30)
    assert r.status_code == 201, r.text
    return {"X-Fintwin-Client": r.json()["client_id"], "X-Fintwin-Secret": r.json()["client_secret"]}


def start(server, path: str, body: dict, headers: dict | None = None):
    """POST a lab job: the answer (202 at once, the job running, Location to poll)."""
    import httpx

    return httpx.post(server.url + path, json=body, headers=headers or {}, timeout=60)


def finish(server, job_id: str, headers: dict | None = None, limit_s: float = 600.0) -> tuple[dict, list[dict]]:
    """Poll the job until it ends (a deadline for a stuck server only); the job, and every
    progress seen on the way."""
    import httpx

    seen: list[dict] = []

    def ended():
        r = httpx.get(f"{server.url}/api/lab/jobs/{job_id}", headers=headers or {}, timeout=30)
        assert r.status_code == 200, r.text
        job = r.json()["job"]
        if job["progress"] is not None:
            seen.append(job["progress"])
        return job if job["state"] != "running" else None

    return wait_for(ended, limit_s, what=f"job {job_id}", interval=0.1), seen


MAP = {
    "x": {"field": "freq_hz", "lo": 0.5, "hi": 2.5, "n": 5},
    "y": {"field": "gamma1_deg", "lo": 40, "hi": 90, "n": 3},
}
OPTIMISE = {
    "objective": "max-speed",
    "fix": {"freq_hz": 1.0, "tr_rec": 0.5},
    "within": {"gamma1_deg": [40, 90], "tr_pwr": [0.2, 0.45]},
    "seed": 1,
}


def test_the_map_is_a_job_whose_result_is_rows_of_every_metric_with_the_model_named(server):
    import httpx

    from app import lab

    r = start(server, "/api/lab/map", MAP)
    assert r.status_code == 202, r.text
    job = r.json()["job"]
    assert job["state"] == "running" and job["result"] is None and r.headers["location"] == f"/api/lab/jobs/{job['id']}"
    assert job["progress"]["done"] == 0 and job["progress"]["of"] == 15 and job["progress"]["unit"] == "gaits"
    job, seen = finish(server, job["id"])
    assert job["state"] == "done", job
    assert job["progress"]["done"] == job["progress"]["of"] == 15 and job["progress"]["eta_s"] == 0
    assert all(p["of"] == 15 and 0 <= p["done"] <= 15 for p in seen)
    m = job["result"]
    assert m["x"]["values"] == [0.5, 1.0, 1.5, 2.0, 2.5] and len(m["y"]["values"]) == 3
    assert len(m["metrics"]["speed_m_s"]) == 3 and len(m["metrics"]["speed_m_s"][0]) == 5
    assert m["model"]["variant"] == "paper" and m["base"]["gait"]["tr_pwr"] == 0.3
    assert m["feasible"][2][4] is False and "servo" in m["why"][2][4]  # 2.5 Hz x 90 deg: too fast
    assert m["feasible"][0][0] is True and m["why"][0][0] is None
    names = {x["name"] for x in httpx.get(server.url + "/api/lab/metrics").json()["metrics"]}
    assert set(m["metrics"]) == names
    # what the synchronous route answered before: the same function, the same fields and values
    model = {"variant": "paper", "profile": None, "flags": m["model"]["flags"]}
    before = lab.gait_map(MAP["x"], MAP["y"], Gait().to_degrees(), FishParams(), model)
    assert set(m) == set(before)
    assert {k: v for k, v in m.items() if k != "elapsed_s"} == json.loads(
        json.dumps({k: v for k, v in before.items() if k != "elapsed_s"})
    )


@pytest.mark.parametrize(
    "body, loc",
    [
        (
            {"x": {"field": "freq_hz", "lo": 0.5, "hi": 2, "n": 65}, "y": {"field": "gamma1_deg", "lo": 30, "hi": 90}},
            ["body", "x", "n"],
        ),
        (
            {"x": {"field": "freq_hz", "lo": 2, "hi": 0.5}, "y": {"field": "gamma1_deg", "lo": 30, "hi": 90}},
            ["body", "x", "hi"],
        ),
        (
            {"x": {"field": "freq_hz", "lo": 0.5, "hi": 2}, "y": {"field": "freq_hz", "lo": 1, "hi": 2}},
            ["body", "y", "field"],
        ),
        (
            {"x": {"field": "warp", "lo": 0.5, "hi": 2}, "y": {"field": "gamma1_deg", "lo": 30, "hi": 90}},
            ["body", "x", "field"],
        ),
    ],
)
def test_bad_maps_are_refused_with_the_field(server, body, loc):
    import httpx

    r = httpx.post(server.url + "/api/lab/map", json=body, timeout=30)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == loc, r.text


def test_the_optimiser_is_a_job_that_proposes_and_compares(server):
    import httpx

    from app import lab

    me = identity(server, "optimiser")
    r = start(server, "/api/lab/optimize", OPTIMISE, me)
    assert r.status_code == 202, r.text
    job = r.json()["job"]
    assert job["state"] == "running" and job["progress"] == {
        **job["progress"],
        "done": 0,
        "of": 40,
        "unit": "generations",
    }
    early = httpx.get(server.url + r.headers["location"], headers=me, timeout=30).json()["job"]
    assert early["state"] == "running", "the 202 came only once the search had ended"
    job, seen = finish(server, job["id"], me)
    assert job["state"] == "done", job
    assert job["progress"]["done"] == job["progress"]["of"] == 40
    dones = [p["done"] for p in seen]
    assert dones == sorted(dones) and all(p["of"] == 40 for p in seen)
    assert any(p["eta_s"] is not None and p["done"] < 40 for p in seen) or len(seen) < 3
    out = job["result"]
    assert out["gait"]["freq_hz"] == 1.0 and out["metrics"]["speed_m_s"] >= out["grid_best"]["metrics"]["speed_m_s"]
    assert out["current"]["gait"] == Gait().to_degrees() and out["evaluations"] > 100
    assert httpx.get(server.url + "/api/gait").json()["gait"] is None  # nothing was sent
    # what the synchronous route answered before (deterministic for its seed): the same
    before = lab.optimize(
        OPTIMISE["objective"],
        OPTIMISE["fix"],
        OPTIMISE["within"],
        Gait().to_degrees(),
        FishParams(),
        OPTIMISE["seed"],
        out["model"],
    )
    assert set(out) == set(before) and out["gait"] == before["gait"] and out["evaluations"] == before["evaluations"]
    bad = httpx.post(server.url + "/api/lab/optimize", json={"objective": "yaw-rate"}, timeout=30)
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "target"]


def test_a_client_runs_one_job_at_a_time_and_another_client_still_gets_a_worker(server):
    import httpx

    a, b = identity(server, "a"), identity(server, "b")
    first = start(server, "/api/lab/optimize", OPTIMISE, a)
    assert first.status_code == 202, first.text
    try:
        again = start(server, "/api/lab/map", MAP, a)
        assert again.status_code == 429, again.text
        assert int(again.headers["retry-after"]) >= 1
        detail = again.json()["detail"]
        assert "your own job" in detail["msg"] and detail["reason"] == "yours", detail
        other = start(server, "/api/lab/map", MAP, b)  # b is not held up by a
        assert other.status_code == 202, other.text
        # a's job is a's: b can neither see it nor cancel it
        jid = first.json()["job"]["id"]
        for method in ("GET", "DELETE"):
            r = httpx.request(method, f"{server.url}/api/lab/jobs/{jid}", headers=b, timeout=30)
            assert r.status_code == 403 and "another client's" in r.json()["detail"]["msg"], r.text
        r = httpx.get(f"{server.url}/api/lab/jobs/{jid}", timeout=30)  # nor can an anonymous peer
        assert r.status_code == 403
        assert httpx.get(f"{server.url}/api/lab/jobs/map-0123456789ab", headers=a, timeout=30).status_code == 404
        done, _ = finish(server, other.json()["job"]["id"], b)
        assert done["state"] == "done"
        mine = httpx.get(server.url + "/api/lab/jobs", headers=b, timeout=30).json()["jobs"]
        assert [j["id"] for j in mine] == [done["id"]] and "result" not in mine[0]
    finally:
        httpx.delete(f"{server.url}/api/lab/jobs/{first.json()['job']['id']}", headers=a, timeout=30)


def test_a_job_can_be_cancelled_and_its_worker_is_given_back(server):
    import httpx

    me = identity(server, "canceller")
    r = start(server, "/api/lab/optimize", {**OPTIMISE, "seed": 7}, me)
    assert r.status_code == 202, r.text
    jid = r.json()["job"]["id"]
    c = httpx.delete(f"{server.url}/api/lab/jobs/{jid}", headers=me, timeout=30)
    assert c.status_code == 200 and c.json()["job"]["state"] in ("cancelled", "done"), c.text
    cancelled = c.json()["job"]["state"] == "cancelled"
    if cancelled:
        job = httpx.get(f"{server.url}/api/lab/jobs/{jid}", headers=me, timeout=30).json()["job"]
        assert job["state"] == "cancelled" and job["result"] is None
    # the slot is free again at once: the same client starts another job
    again = start(server, "/api/lab/map", MAP, me)
    assert again.status_code == 202, again.text
    assert finish(server, again.json()["job"]["id"], me)[0]["state"] == "done"
    assert cancelled, "the search ended before the cancel reached it"


def test_a_turning_fish_that_settles_slowly_is_not_called_steady_too_early():
    # the paper's fish on a turning gait: its yaw rate dies over ~100 s and its speed creeps up
    # meanwhile (two time scales); the speed alone looked settled after 6 cycles, 30% off
    p = FishParams.variant("paper")
    g = Gait.from_degrees(freq_hz=1.0, gamma1_deg=70, tr_pwr=0.3, scale_right=0.6)
    ref = simulate(g, p, 240.0, sample_dt_s=0.1).summary.mean_speed_m_s
    short = evaluate([g], p)  # 60 cycles: not enough, and says so
    assert not short.steady[0]
    # what it has is the speed still on its way up (1-9% short here, by when the run could
    # jump to the limit: that takes one rate of decay left, which the threshold judges)
    assert 0.9 * ref < short.columns["speed_m_s"][0] < ref
    long = evaluate([g], p, Steady(max_cycles=200))
    assert long.steady[0] and long.columns["speed_m_s"][0] == pytest.approx(ref, rel=0.01)


def test_every_cycle_is_swum_in_the_same_steps_so_a_coarse_step_still_settles():
    # with one 2.5 ms step for all, a 1.57 Hz cycle (254.6 steps) was cut differently each time
    # and its mean speed jittered by 6e-4 from cycle to cycle: never steady within 60 cycles
    g = Gait.from_degrees(freq_hz=0.5 + 1.5 * 5 / 7, gamma1_deg=90)
    steps = cycle_steps([g, Gait(freq_hz=1.0)], 2.5e-3)
    assert steps[1] == 2.5e-3 and steps[0] <= 2.5e-3
    assert (1 / g.freq_hz) / steps[0] == pytest.approx(round((1 / g.freq_hz) / steps[0]), abs=1e-9)
    table = evaluate([g], FishParams.variant("extended"))
    assert table.steady[0] and table.columns["cycles"][0] < 30
