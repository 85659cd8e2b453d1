"""The kernels against an independent, plain-Python port of docs/model.md (bench/naive.py)."""

import pytest

from bench.naive import simulate_naive
from model import FishParams, Gait, simulate


@pytest.mark.parametrize("gait", [Gait(), Gait(scale_right=0.6, freq_hz=0.8), Gait(tr_pwr=0.5, tr_rec=0.5)])
def test_kernels_match_a_plain_port_of_the_equations(gait):
    p = FishParams()
    ref = simulate_naive(gait, p, 1.5)
    traj = simulate(gait, p, 1.5)
    for key in ("u_m_s", "v_m_s", "x_m", "psi_rad"):
        assert traj[key][-1] == pytest.approx(ref[key], rel=1e-9, abs=1e-13)
    assert traj.summary.peak_thrust_N == pytest.approx(ref["peak_thrust_N"], rel=1e-12)
