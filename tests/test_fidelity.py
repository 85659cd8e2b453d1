"""The live fidelity's window: exactly the last ``window_s`` of robot time, through growth of
its ring, a slower rate and a robot that reboots (its clock goes back)."""

from __future__ import annotations

import numpy as np
import pytest

from app.fidelity import FidelityWindow, channel_metrics


def test_the_window_holds_exactly_the_last_seconds_through_growth_and_a_reboot():
    rng = np.random.default_rng(1)
    window = FidelityWindow(window_s=10.0, capacity=8)  # small: it must grow, then wrap
    held: list[tuple[float, ...]] = []  # the reference: a plain list
    t, checked = 0.0, 0
    for i in range(30_000):
        t = 0.5 if i == 15_000 else t + (0.001 if i < 20_000 else 0.01)  # a reboot, then 100 Hz
        row = (t, *rng.normal(size=6))
        if held and t < held[-1][0]:
            held = []
        held.append(row)
        while held[0][0] < t - 10.0:
            held.pop(0)
        window.add(row[0], row[1], row[3], row[5], row[2], row[4], row[6])
        if len(held) >= 2 and (i % 997 == 0 or i == 29_999):
            a = np.array(held)
            got = window.summary()
            assert got is not None
            for name, m, p in (("accel_x", 1, 2), ("accel_y", 3, 4), ("yaw_rate", 5, 6)):
                want = channel_metrics(a[:, m], a[:, p])
                have = getattr(got, name)
                assert have.n == len(held)
                assert have.rmse == pytest.approx(want.rmse, abs=1e-9)
                assert have.correlation == want.correlation
            checked += 1
    assert checked > 25


def test_an_empty_or_cleared_window_has_no_summary():
    window = FidelityWindow()
    assert window.summary() is None
    window.add(1.0, 0, 0, 0, 0, 0, 0)
    window.add(1.1, 1, 1, 1, 1, 1, 1)
    assert window.summary() is not None
    window.clear()
    assert window.summary() is None
