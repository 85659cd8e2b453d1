"""``fintwin monitor``: decoded lines, raw bytes, sending, and the JSON summary."""

import json

from helpers import fintwin

from app.link.codec import frame


def test_json_summary_counts_lines_by_type_and_reason():
    out = fintwin("monitor", "sim://?realtime=0&corrupt=0.05&seed=3", "--seconds", "1", "--json", check=True)
    data = json.loads(out.stdout)
    assert set(data) >= {"valid", "rejected", "bytes", "imu_rate_hz", "states"}
    assert set(data["rejected"]) == {"checksum", "too_long", "unknown_type", "bad_field", "truncated"}
    assert data["valid"]["IMU"] > 500 and data["valid"]["HELLO"] >= 1
    assert sum(data["rejected"].values()) > 0
    # valid IMU lines per second of the robot's clock: 100 Hz, less the corrupted ones
    assert 100 * (1 - 0.05) * 0.9 < data["imu_rate_hz"] <= 100.0
    assert data["states"][:2] == ["connecting", "up"] and data["states"][-1] == "stopped"
    assert data["bytes"] > 10000


def test_rate_of_a_clean_link_is_the_robots():
    data = json.loads(fintwin("monitor", "sim://?realtime=0&seed=8", "--seconds", "0.5", "--json", check=True).stdout)
    assert data["imu_rate_hz"] == 100.0 and sum(data["rejected"].values()) == 0


def test_prints_decoded_lines_and_sends_with_the_checksum_added():
    out = fintwin("monitor", "sim://?realtime=0&seed=4", "--seconds", "0.5", "--send", "$PING,9", check=True)
    assert ">> " + frame("PING,9").decode().strip() in out.stdout
    assert "HELLO fintwin-sim protocol 1" in out.stdout
    assert "ACK   seq 9 OK" in out.stdout and "IMU   t=" in out.stdout


def test_raw_prints_the_bytes():
    out = fintwin("monitor", "sim://?realtime=0&seed=5", "--seconds", "0.3", "--raw", check=True)
    assert "$HELLO,fintwin-sim,1,100*" in out.stdout and "$IMU," in out.stdout


def test_a_port_that_cannot_be_opened_exits_nonzero_with_one_line():
    out = fintwin("monitor", "serial:///dev/fintwin-no-such-port", "--seconds", "1")
    assert out.returncode == 1
    assert out.stderr.strip().splitlines() == [out.stderr.strip()]
    assert "cannot open serial:///dev/fintwin-no-such-port" in out.stderr


def test_bad_arguments_are_one_line():
    for args in (["bluetooth"], ["sim://", "--json"], ["sim://", "--send", "$"]):
        out = fintwin("monitor", *args, "--seconds", "1") if "--json" not in args else fintwin("monitor", *args)
        assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
