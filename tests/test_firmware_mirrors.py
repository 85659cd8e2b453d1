"""The firmware's constants (``firmware/fintwin/config.h``, ``servos.cpp``) and their Python
mirrors: one test ties each pair, so that a change on either side that forgets the other fails
here (issue 22: "a test that parses config.h and checks every Python mirror")."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from app.link import messages
from app.link.sim import firmware as sim_firmware
from app.link.sim.options import SimOptions
from app.link.url import DEFAULT_BAUD
from model.estimator import ACCEL_LSB_M_S2, GYRO_LSB_RAD_S
from model.params import Servo

FIRMWARE = Path(__file__).resolve().parents[1] / "firmware" / "fintwin"
DEFINE = re.compile(r"^\s*#define\s+([A-Z0-9_]+)\s+(\"[^\"]*\"|-?\d+)(UL|L)?\b", re.M)


def defines() -> dict[str, int | str]:
    out: dict[str, int | str] = {}
    for name, value, _ in DEFINE.findall((FIRMWARE / "config.h").read_text()):
        out[name] = value.strip('"') if value.startswith('"') else int(value)
    return out


@pytest.fixture(scope="module")
def h() -> dict[str, int | str]:
    d = defines()
    assert len(d) > 20, "config.h's #defines were not found"
    return d


def test_timing_mirrors(h):
    sim = SimOptions.from_url("sim://")
    assert h["FAILSAFE_MS"] == messages.FAILSAFE_MS
    assert h["BAUD"] == DEFAULT_BAUD
    assert 1000 / h["IMU_PERIOD_MS"] == sim.imu_hz
    assert 1000 / h["FIN_PERIOD_MS"] == sim.fin_hz
    assert 1000 / h["STA_PERIOD_MS"] == sim.sta_hz
    assert h["PROTOCOL_VERSION"] == sim_firmware.PROTOCOL_VERSION


def test_fault_bits_mirror(h):
    bits = {v: k for k, v in h.items() if k.startswith("FAULT_")}
    assert set(bits) == set(messages.FAULTS), (bits, messages.FAULTS)
    words = {"FAULT_GYRO": "gyro", "FAULT_ACCEL": "accelerometer"}
    for bit, name in bits.items():
        assert words[name] in messages.FAULTS[bit]


def test_servo_mirrors(h):
    servo = Servo()
    assert h["SERVO_MAX_SPEED_DPS"] == servo.max_speed_deg_s
    assert (h["PULSE_MIN_US"], h["PULSE_MAX_US"]) == (500, 2500)  # model.params.Servo's pulse bounds
    rows = re.findall(
        r"\{\s*(-?\d+),\s*(-?\d+),\s*(-?\d+),\s*(-?\d+),\s*(-?\d+)\s*\}", (FIRMWARE / "servos.cpp").read_text()
    )
    assert len(rows) == h["SERVO_COUNT"] == 6
    for neutral, direction, per90, lo, hi in (tuple(map(int, r)) for r in rows):
        assert neutral == servo.neutral_us and direction == 1
        assert math.isclose(per90 / 90.0, servo.us_per_deg)
        assert (lo / 10, hi / 10) == (servo.min_deg, servo.max_deg)


def test_sensor_scale_mirrors(h):
    # the ADXL335 on a 10-bit ADC: mm/s^2 per count x100; the estimator's quantisation step
    assert math.isclose(h["ACCEL_MM_S2_PER_COUNT_X100"] / 100 / 1000, ACCEL_LSB_M_S2, rel_tol=1e-3)
    assert math.isclose(h["AREF_MV"] / 1023 / 330 * 9.80665, ACCEL_LSB_M_S2, rel_tol=1e-9)
    # the L3G4200D at 8.75 mdps per count, carried in 1e-4 rad/s
    assert math.isclose(h["GYRO_UNITS_PER_COUNT_X10000"] / 10000 * 1e-4, GYRO_LSB_RAD_S, rel_tol=1e-4)


def test_the_parser_sees_a_change():
    """The test above fails on a second home: a config.h whose failsafe differs is caught."""
    text = (FIRMWARE / "config.h").read_text().replace("#define FAILSAFE_MS 1500", "#define FAILSAFE_MS 2000")
    found = {n: int(v) for n, v, _ in DEFINE.findall(text) if not v.startswith('"')}
    assert found["FAILSAFE_MS"] != messages.FAILSAFE_MS
