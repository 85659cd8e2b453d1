"""The session store, the recorder, exports, video tracks and the comparison."""

import csv
import io
import json
import sqlite3

import numpy as np
import pytest
from sessions_fixture import GAIT, meas_ax, pred_ax, record, sample

from app.hub import Hub, Message
from app.session import compare as cmp
from app.session import export, tracker
from app.session.faults import BadInput, Conflict, NotFound, StoreOpenError
from app.session.recorder import Recorder
from app.session.schema import VERSION
from app.session.store import Store


@pytest.fixture
def store(tmp_path):
    return Store.open(tmp_path)


def test_every_kind_is_written_and_read_back(store):
    sid = record(store, 5.0)
    info = store.get(sid)
    assert info["state"] == "done" and info["samples"] == 500 and info["fins"] == 50 and info["events"] == 1
    assert info["duration_s"] == pytest.approx(4.99) and info["gaits"] == [GAIT]
    assert info["hello"]["firmware"] == "x" and info["model"]["variant"] == "paper"
    a = store.array(sid, ("t_s", "sess_s", "phase", "ax", "p_ax", "p_speed"))
    np.testing.assert_allclose(a[:, 0], 100 + np.arange(500) / 100)
    np.testing.assert_allclose(a[:, 1], np.arange(500) / 100, atol=1e-9)
    np.testing.assert_allclose(a[:, 3], meas_ax(a[:, 1]), atol=1e-12)
    np.testing.assert_allclose(a[:, 4], pred_ax(a[:, 1]), atol=1e-12)
    fins = store.fins(sid)
    assert len(fins) == 50 and fins[1][3:6] == pytest.approx((0.0, 45 * np.sin(0.1), -90.0))
    ev = store.events(sid)
    assert ev[0]["kind"] == "ack" and ev[0]["gait"] == GAIT
    # replayed messages are not recorded: exactly the live 500 samples
    assert len(a) == 500


def test_the_database_is_wal_versioned_and_migrates(tmp_path):
    store = Store.open(tmp_path)
    with store.connect() as db:
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert db.execute("PRAGMA user_version").fetchone()[0] == VERSION
    # a database at version 0 (empty) is brought up to date; a newer one is refused untouched
    other = tmp_path / "old"
    other.mkdir()
    sqlite3.connect(other / "fintwin.sqlite").close()
    Store.open(other)
    newer = tmp_path / "newer"
    newer.mkdir()
    db = sqlite3.connect(newer / "fintwin.sqlite")
    db.execute(f"PRAGMA user_version = {VERSION + 1}")
    db.close()
    with pytest.raises(StoreOpenError, match="newer fintwin"):
        Store.open(newer)


def test_a_session_left_recording_is_marked_interrupted_on_open(tmp_path):
    store = Store.open(tmp_path)
    sid = store.create("crashed", "", "sim://", None, {"variant": "paper"})
    assert store.get(sid)["state"] == "recording"
    assert Store.open(tmp_path).get(sid)["state"] == "interrupted"


def test_windows_are_decimated_and_keep_peaks(store):
    sid = record(store, 60.0, peak_at=31.37)
    full = store.window(sid, max_points=200)
    assert len(full["t_s"]) <= 100 and full["resolution"].startswith("summary")
    assert max(full["channels"]["ax"]["max"]) == pytest.approx(7.5)  # the spike survives
    assert min(full["channels"]["ax"]["min"]) == pytest.approx(-0.5, abs=1e-3)
    raw = store.window(sid, 31.0, 32.0, max_points=2000)
    assert raw["resolution"] == "raw" and len(raw["t_s"]) == 101
    assert max(raw["channels"]["ax"]["max"]) == pytest.approx(7.5)
    with pytest.raises(BadInput):
        store.window(sid, 10, 5)
    with pytest.raises(NotFound):
        store.window(9999)


def test_csv_export_reads_back_with_a_csv_reader(store):
    sid = record(store, 3.0)
    text = b"".join(export.csv_chunks(store, sid)).decode()
    rows = list(csv.DictReader(io.StringIO(text)))
    assert len(rows) == 300
    assert "meas_ax_m_s2" in rows[0] and "pred_thrust_N" in rows[0] and "fin_l2_deg" in rows[0]
    assert float(rows[25]["meas_ax_m_s2"]) == pytest.approx(meas_ax(0.25), abs=1e-9)
    assert float(rows[25]["session_s"]) == pytest.approx(0.25)
    assert float(rows[25]["fin_l2_deg"]) == pytest.approx(45 * np.sin(0.2), abs=1e-6)  # the last FIN before it
    # the gait in effect, in the API's names and units, on every row after it took effect
    assert {float(r["gait_freq_hz"]) for r in rows} == {1.0} and float(rows[5]["gait_gamma1_deg"]) == 90.0
    assert {r["annotation"] for r in rows} == {""}


def test_csv_carries_annotations_as_text_cells_a_spreadsheet_does_not_run(store):
    sid = record(store, 3.0)
    for at, text in ((0.5, '=HYPERLINK("http://x")'), (0.5, "banana, nan"), (2.985, "the end")):
        store.add_annotation(sid, at, "Ana", text)
    text = b"".join(export.csv_chunks(store, sid)).decode()
    rows = list(csv.DictReader(io.StringIO(text)))
    noted = {float(r["session_s"]): r["annotation"] for r in rows if r["annotation"]}
    assert noted == {0.5: 'Ana: =HYPERLINK("http://x") | Ana: banana, nan', 2.99: "Ana: the end"}
    assert all(r["meas_ax_m_s2"] not in ("nan", "") for r in rows)
    with pytest.raises(BadInput, match="outside the session"):
        store.add_annotation(sid, 5.0, "Ana", "after the end")
    with pytest.raises(BadInput):
        store.add_annotation(sid, float("nan"), "Ana", "x")
    assert csv_cell_of("=1+1") == '"\'=1+1"' and csv_cell_of('say "hi"') == '"say ""hi"""'


def csv_cell_of(text):
    return export.csv_cell(text)


class JsonDecoders:
    """The JSON channels' messages as they are (the mcap reader's decoder factory protocol)."""

    def decoder_for(self, message_encoding, schema):
        return (lambda data: data) if message_encoding == "json" else None


def test_mcap_export_reads_back_with_the_mcap_reader(store):
    """Each JSON channel carries the stream's own messages, valid against the schema it declares;
    the fish's pose, scene and the annotations are in Foxglove's own schemas (protobuf), so its
    3D panel shows the fish moving."""
    import jsonschema
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    from model.servos import orientation

    sid = record(store, 2.0)
    store.add_annotation(sid, 1.5, "Ana", "a note")
    data = export.mcap_bytes(store, sid, {"overall": {"rmse": 0.1}, "segments": []})
    reader = make_reader(io.BytesIO(data), decoder_factories=[DecoderFactory(), JsonDecoders()])
    topics, schemas, names, decoded = {}, {}, {}, {}
    for schema, channel, message, proto in reader.iter_decoded_messages():
        names[channel.topic] = (schema.name, schema.encoding, channel.message_encoding)
        if channel.message_encoding == "json":
            topics.setdefault(channel.topic, []).append(json.loads(message.data))
            schemas[channel.topic] = json.loads(schema.data)
            assert schema.encoding == "jsonschema"
        else:
            decoded.setdefault(channel.topic, []).append((message.log_time, proto))
    assert names["/tf"] == ("foxglove.FrameTransform", "protobuf", "protobuf")
    assert names["/pose"][0] == "foxglove.PoseInFrame" and names["/scene"][0] == "foxglove.SceneUpdate"
    assert names["/annotations"][0] == "foxglove.Log"
    assert len(topics["/sample"]) == 200 and len(topics["/fins"]) == 20
    assert topics["/event"][0]["kind"] == "ack" and topics["/event"][0]["gait"]["freq_hz"] == 1.0
    assert topics["/comparison"][0]["overall"]["rmse"] == 0.1
    s25 = topics["/sample"][25]
    assert s25["meas"]["accel_m_s2"][0] == pytest.approx(meas_ax(0.25)) and s25["session_s"] == pytest.approx(0.25)
    assert s25["t_s"] == pytest.approx(100.25) and s25["source"] == "replay"
    for topic in ("/sample", "/fins", "/event"):
        for msg in topics[topic][:30]:
            jsonschema.validate(msg, schemas[topic])
    # the body moves as predicted (x = 0.1 t, heading 0), at 25 Hz of session time
    tf = decoded["/tf"]
    assert len(tf) == 50 and tf[0][1].parent_frame_id == "world" and tf[0][1].child_frame_id == "fish"
    t_first = tf[0][0]
    for ns, m in tf[::10]:
        t = (ns - t_first) / 1e9
        assert m.translation.x == pytest.approx(0.1 * t, abs=1e-6) and m.rotation.w == pytest.approx(1.0)
        assert m.timestamp.seconds * 1_000_000_000 + m.timestamp.nanos == ns
    pose = decoded["/pose"][25][1]
    assert pose.frame_id == "world" and pose.pose.position.x == pytest.approx(0.1, abs=1e-6)
    # the scene: an ellipsoid body and a nose, and each fin's plate turned by its joint angles
    scene = decoded["/scene"][0][1]
    (fish,) = scene.entities
    assert fish.frame_id == "fish" and fish.frame_locked and len(fish.spheres) == 2 and len(fish.cubes) == 2
    R = orientation(0.0, np.radians(45.0), np.radians(-90.0))
    q = fish.cubes[0].pose.orientation
    assert abs(abs(np.dot([q.x, q.y, q.z, q.w], R.as_quat())) - 1) < 1e-6
    (note,) = decoded["/annotations"]
    assert note[1].message == "a note" and note[1].name == "Ana" and note[0] == t_first + 1_500_000_000


def test_phase_folding_of_a_synthetic_signal():
    rng = np.random.default_rng(1)
    phase = rng.uniform(0, 1, 20000)
    signal = np.sin(2 * np.pi * phase) + rng.normal(0, 0.1, phase.size)
    f = cmp.fold(phase, signal, bins=20)
    centers = np.array(f["phase"])
    np.testing.assert_allclose(f["mean_0"], np.sin(2 * np.pi * centers), atol=0.05)
    assert all(0.08 < s < 0.2 for s in f["std_0"])  # the noise, plus the bin's own slope
    assert sum(f["count"]) == 20000


def test_comparison_per_session_and_gait_segment(store):
    sid = record(store, 6.0)
    c = cmp.compare(store, sid)
    o = c["overall"]
    assert o["n"] == 600 and o["correlation"] == pytest.approx(1.0, abs=1e-3)  # levelled: see below
    # 0.1 sin: rms 0.1/sqrt2, but compared levelled (app.session.compare.measured): with no gyro
    # to say otherwise, the attitude filter takes a little of a 1 Hz forward beat for a tilt
    # (its response passes the prediction too), which leaves 2.4% less of the residual
    assert o["rmse"] == pytest.approx(0.1 / np.sqrt(2), rel=0.04)
    assert o["peak_ratio"] == pytest.approx(0.8, abs=0.01) and o["trough_ratio"] == pytest.approx(0.8, abs=0.01)
    assert len(c["segments"]) == 1 and c["segments"][0]["gait"] == GAIT
    f = c["folding"]
    np.testing.assert_allclose(f["mean_0"], meas_ax(np.array(f["phase"])), atol=0.03)
    np.testing.assert_allclose(f["mean_1"], pred_ax(np.array(f["phase"])), atol=0.03)


def test_a_synthetic_tracker_file_with_a_known_acceleration_comes_back_right(store):
    sid = record(store, 10.0)
    t = np.arange(0, 8, 1 / 30)  # 30 frames a second
    x = 0.05 * t + 0.005 * np.sin(2 * np.pi * t)  # a fin-beat surge on a steady swim
    a_true = -0.005 * (2 * np.pi) ** 2 * np.sin(2 * np.pi * t)
    text = tracker.synthetic_csv(t, x, np.zeros_like(t))
    track = tracker.parse(text.encode(), "run.csv")
    assert track.name == "mass A" and track.dt_s == pytest.approx(1 / 30, rel=1e-4)
    p = tracker.derive(track)
    inner = slice(10, -10)
    np.testing.assert_allclose(p[inner, 3], 0.05 + 0.005 * 2 * np.pi * np.cos(2 * np.pi * t[inner]), atol=0.002)
    np.testing.assert_allclose(p[inner, 5], a_true[inner], atol=0.02)
    np.testing.assert_allclose(p[inner, 7], a_true[inner], atol=0.02)  # forward = along x here
    # aligned by cross-correlation with the IMU: this track starts 1.5 s into the session
    t_a = np.arange(0, 6, 1 / 30)
    x_a = 0.5 / (2 * np.pi) ** 2 * -np.sin(2 * np.pi * (t_a + 1.5)) + 0.15 * t_a  # a = meas_ax(t + 1.5)
    out = tracker.import_into(store, sid, tracker.synthetic_csv(t_a, x_a, 0 * t_a).encode(), "b.csv")
    assert out["aligned_by"] == "cross-correlation" and out["score"] > 0.9
    assert (out["offset_s"] - 1.5) % 1.0 == pytest.approx(0.0, abs=0.03) or (
        out["offset_s"] - 1.5
    ) % 1.0 == pytest.approx(1.0, abs=0.03)  # a periodic signal: a whole cycle
    assert store.get(sid)["tracks"][0]["aligned_by"] == "cross-correlation"


@pytest.mark.parametrize(
    "data, status, says",
    [
        (b"time_of_day,position\n1,2\n", 422, "no header with a time column"),
        (b"t,y\n0,1\n0.1,2\n", 422, "no header with a time column"),
        (b"\x00\x01\x02PK binary", 415, "not a text file"),
        (b"t,x\n" + b"0,0\n" * 3, 422, "at least 7 are needed"),
        (b"t,x\n0,0\nnoon,1\n" + b"1,1\n" * 8, 422, "no number in the time column"),
        (b"t,x\n" + b"".join(b"%d,0\n" % (i // 2) for i in range(20)), 422, "repeats a value"),
    ],
)
def test_bad_tracker_files_are_refused_with_a_reason(store, data, status, says):
    sid = record(store, 2.0)
    before = store.get(sid)
    with pytest.raises(tracker.TrackError, match=says) as err:
        tracker.import_into(store, sid, data, "bad.csv")
    assert err.value.status == status
    assert store.get(sid) == before


def test_an_upload_over_20_mb_is_refused(store):
    with pytest.raises(tracker.TrackError) as err:
        tracker.parse(b"t,x\n" + b"0.000000,0.0000000\n" * 1_200_000)
    assert err.value.status == 413


def test_unknown_sessions_and_recording_sessions(store):
    with pytest.raises(NotFound):
        store.get(42)
    with pytest.raises(NotFound):
        tracker.import_into(store, 42, b"t,x\n", "x.csv")
    sid = store.create("live", "", "sim://", None, {"variant": "paper"})
    with pytest.raises(Conflict):
        store.delete(sid)


def test_stop_pressed_as_a_sample_arrives_ends_the_recording_with_every_sample(store):
    """The stop lands in the same turn as a sample's wake-up: the recording must still end
    (with asyncio.wait_for on 3.11 it never did, and the dashboard's stop did nothing) and
    every sample published before the stop is in the session."""
    import asyncio

    async def run():
        hub = Hub()
        rec = Recorder(store, hub)
        for attempt in range(3):
            model = {"variant": "paper", "flags": {}, "params": {}}
            sid = await rec.start(f"stop {attempt}", "", "sim://", None, model)
            for k in range(50):
                hub.publish(Message(sample(k / 100)))
            await asyncio.sleep(0.05)  # the collector has taken them and waits again
            hub.publish(Message(sample(0.5)))  # a sample wakes it ...
            stopping = asyncio.create_task(rec.stop())  # ... and stop runs in the same turn
            async with asyncio.timeout(20):
                await stopping
            assert store.get(sid)["samples"] == 51, attempt
            assert store.get(sid)["state"] == "done"

    asyncio.run(run())


def test_runs_overlaid_and_aligned_on_a_gait_change(store):
    """Two runs whose gait changed at different times: aligned on that change, the step is at 0
    in both and the statistics over a range of the shared axis agree; by session time they do not."""
    a = record(store, 6.0, change_at=2.0, name="early")
    b = record(store, 6.0, change_at=3.5, name="late")
    runs = [{"session_id": a, "event": "gait:1"}, {"session_id": b, "event": "gait:1"}]
    out = [cmp.run_series(store, r, "event", ["ax", "p_ax"], 0.0, 0.99, 500) for r in runs]
    for r, at in zip(out, (2.0, 3.5), strict=True):
        assert r["event"]["sess_s"] == pytest.approx(at) and "0.5 Hz" in r["event"]["label"]
        gait_marks = [m["x"] for m in r["marks"] if m["kind"] == "gait"]
        assert gait_marks == pytest.approx([-at, 0.0])
        st = r["stats"]["ax"]
        assert st["n"] == 100 and st["mean"] == pytest.approx(1.0, abs=0.01)  # a whole 1 Hz period
        assert st["rms"] == pytest.approx(np.sqrt(1 + 0.125), abs=0.01) and st["peak"] == pytest.approx(1.5, abs=0.01)
        assert r["stats"]["p_ax"]["mean"] == pytest.approx(0.0, abs=0.01)
        assert max(r["series"]["x"]) < 6.0 - at + 1e-6 and min(r["series"]["x"]) == pytest.approx(-at, abs=0.02)
        # the folded cycle over the range: the measured ax is 1 + 0.5 sin(2 pi phase)
        f = r["fold"]["channels"]["ax"]["mean"]
        assert np.nanmax(f) == pytest.approx(1.5, abs=0.05) and np.nanmin(f) == pytest.approx(0.5, abs=0.05)
    by_start = [cmp.run_series(store, {"session_id": s}, "session", ["ax"], 2.5, 3.49, 500) for s in (a, b)]
    assert by_start[0]["stats"]["ax"]["mean"] == pytest.approx(1.0, abs=0.05)
    assert by_start[1]["stats"]["ax"]["mean"] == pytest.approx(0.0, abs=0.05)
    # a manual offset moves a run on the shared axis; an unknown event is named
    moved = cmp.run_series(store, {"session_id": b, "offset_s": -1.5}, "session", ["ax"], 2.5, 3.49, 500)
    assert moved["stats"]["ax"]["mean"] == pytest.approx(1.0, abs=0.05)
    # aligned on a note of each run instead: its time is 0
    na, nb = store.add_annotation(a, 2.5, "Ana", "here"), store.add_annotation(b, 4.0, "Ana", "here")
    on_notes = [
        cmp.run_series(store, {"session_id": s, "event": f"annotation:{n['id']}"}, "event", ["ax"], -0.49, 0.5, 500)
        for s, n in ((a, na), (b, nb))
    ]
    assert [r["event"]["sess_s"] for r in on_notes] == [2.5, 4.0]
    assert all(r["stats"]["ax"]["mean"] == pytest.approx(1.0, abs=0.02) for r in on_notes)
    assert [m["x"] for m in on_notes[1]["marks"] if m["kind"] == "annotation"] == [0.0]
    with pytest.raises(cmp.RunError, match="no annotation"):
        cmp.run_series(store, {"session_id": a, "event": f"annotation:{nb['id']}"}, "event", ["ax"], None, None, 500)
    with pytest.raises(cmp.RunError, match="2 gait changes"):
        cmp.run_series(store, {"session_id": a, "event": "gait:2"}, "event", ["ax"], None, None, 500)
    text = cmp.runs_csv({"align": "event", "runs": out}).decode()
    rows = list(csv.DictReader(io.StringIO(text)))
    assert len(rows) == 4 and {r["channel"] for r in rows} == {"ax", "p_ax"}
    assert float(rows[0]["mean"]) == pytest.approx(1.0, abs=0.01) and rows[0]["aligned_by"] == "event gait:1"
