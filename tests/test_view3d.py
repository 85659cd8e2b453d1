"""The measured attitude filter and the 3D scene."""

import asyncio
import contextlib
import dataclasses
import math
import os

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from app import stream
from app.hub import Hub
from app.view3d import FishNodes, Scene3D, Track, ellipsoid_mesh
from model import FishParams
from model.attitude import AttitudeFilter


def test_yaw_follows_the_gyro():
    f = AttitudeFilter()
    for k in range(201):
        f.update(k * 0.01, [0.0, 0.0, 0.5], [0.0, 0.0, 9.81])
    roll, pitch, yaw = f.euler_deg
    assert yaw == pytest.approx(math.degrees(1.0), abs=0.01) and abs(roll) < 1e-6 and abs(pitch) < 1e-6


def test_the_accelerometer_pulls_a_tilt_back_and_a_gyro_bias_cannot_tilt_it():
    f = AttitudeFilter(gain_per_s=2.0)
    tilted = Rotation.from_euler("x", 10, degrees=True)  # the body rolled 10 deg
    g_body = tilted.inv().apply([0, 0, 9.81])
    for k in range(1000):
        f.update(k * 0.01, [0.0, 0.0, 0.0], g_body)
    assert f.euler_deg[0] == pytest.approx(10.0, abs=0.2)
    level = AttitudeFilter(gain_per_s=2.0)
    for k in range(3000):
        level.update(k * 0.01, [0.01, 0.0, 0.0], [0.0, 0.0, 9.81])  # 0.01 rad/s roll bias for 30 s
    assert abs(level.euler_deg[0]) < 0.5  # integrated alone: 17 deg


def test_a_gap_is_not_integrated():
    f = AttitudeFilter()
    f.update(0.0, [0, 0, 1.0], [0, 0, 9.81])
    f.update(5.0, [0, 0, 1.0], [0, 0, 9.81])  # 5 s later: a link drop, not 5 rad of yaw
    assert abs(f.euler_deg[2]) < 1e-9


def test_ellipsoid_mesh_has_the_body_size():
    v, faces = ellipsoid_mesh(0.245, 0.096)
    assert v[:, 0].max() == pytest.approx(0.1225) and v[:, 1].max() == pytest.approx(0.048, rel=0.01)
    assert faces.max() < len(v)


def pred_at(x, y, heading):
    return stream.Pred(
        accel_m_s2=(0.0, 0.0, 9.81),
        gyro_rad_s=(0.0, 0.0, 0.0),
        thrust_N=0.2,
        speed_m_s=0.1,
        u_m_s=0.1,
        v_m_s=0.0,
        r_rad_s=0.0,
        x_m=x,
        y_m=y,
        heading_rad=heading,
        phase=0.0,
        quasi_static_accel_m_s2=0.0,
        fins_deg=[0, 40, -90, 0, -40, -90],
        fin_force_N=[[0.1, 0.05], [0.1, -0.05]],
    )


def sample_at(t, x, y, heading=0.3):
    return stream.Sample(
        t_s=t,
        source="live",
        phase=0.0,
        meas=stream.Meas(accel_m_s2=(0, 0, 9.81), gyro_rad_s=(0, 0, 0)),
        pred=pred_at(x, y, heading),
    )


async def until(check, timeout_s: float = 10.0) -> None:
    """Poll ``check`` on the loop until it holds, or fail at the deadline."""
    deadline = asyncio.get_running_loop().time() + timeout_s
    while not check():
        if asyncio.get_running_loop().time() > deadline:
            pytest.fail(f"not within {timeout_s} s: {check.__doc__ or check}")
        await asyncio.sleep(0.01)


@contextlib.asynccontextmanager
async def running_scene():
    """A started 3D view on its own hub, on a free port of 127.0.0.1; stopped after."""
    hub = Hub()
    scene = Scene3D(hub, FishParams(), "127.0.0.1", 0)
    await scene.start()
    try:
        yield hub, scene
    finally:
        await scene.stop()


def test_the_scene_follows_the_prediction_and_the_servo_angles():
    async def scenario():
        async with running_scene() as (hub, scene):
            for k in range(5):
                hub.publish(sample_at(k * 0.01, 0.5, -0.2))
            await until(lambda: scene.frames and tuple(scene.shared.fish.position[:2]) == pytest.approx((0.5, -0.2)))
            return scene, scene.port

    scene, port = asyncio.run(scenario())
    assert port and scene.frames >= 1
    np.testing.assert_allclose(scene.shared.fish.position, (0.5, -0.2, 0.0))
    yaw = Rotation.from_quat(scene.shared.fish.wxyz, scalar_first=True).as_euler("zyx")[0]
    assert yaw == pytest.approx(0.3)
    left = Rotation.from_quat(scene.shared.fins["left"].wxyz, scalar_first=True)
    np.testing.assert_allclose(
        left.as_matrix(), Rotation.from_euler("YZY", [0, 40, -90], degrees=True).as_matrix(), atol=1e-6
    )


def at_x(nodes, x):
    return lambda: nodes.fish.position[0] == pytest.approx(x)


def trail_reaches(nodes, x):
    return lambda: float(np.max(nodes.trail.points[..., 0])) == pytest.approx(x)


def test_the_floor_stays_under_a_fish_that_swims_far_and_its_lines_stay_put():
    async def scenario():
        async with running_scene() as (hub, scene):
            seen = []
            for k, (x, y) in enumerate(((0.4, -0.2), (12.3, -4.6), (12.45, -4.7))):  # 12 m: off a fixed 10 m floor
                hub.publish(sample_at(k * 0.01, x, y))
                await until(lambda x=x, y=y: tuple(scene.shared.fish.position[:2]) == pytest.approx((x, y)))
                seen.append(tuple(scene.shared.floor.position))
            return seen

    near, far, nudged = asyncio.run(scenario())
    assert near == pytest.approx((0.0, 0.0, -0.3))
    assert far == pytest.approx((12.0, -5.0, -0.3))  # under the fish, on a whole section
    assert nudged == far  # a little further: the lines did not move


def test_a_replay_is_drawn_with_the_robot_silent_to_its_last_sample_and_for_a_viewer_who_comes_late():
    """A viewer replays a session while no robot streams: its own fish (real viser nodes, in a
    second viser server's scene standing for that viewer's client) follows the replay to its
    last sample, trail included; a second client of the same viewer that connects while the
    replay is paused is drawn too."""
    import viser

    async def scenario():
        async with running_scene() as (_, scene):
            other = await asyncio.to_thread(viser.ViserServer, host="127.0.0.1", port=0, verbose=False)
            try:
                await in_replay(scene, other)
            finally:
                await asyncio.to_thread(other.stop)

    async def in_replay(scene, other):
        def client_of_viewer(cid):
            nodes = FishNodes(other.scene, FishParams())
            scene._clients[cid] = {"client": None, "view": "viewer1", "follow": False, "last": None}
            scene._nodes[cid] = nodes
            return nodes

        first = client_of_viewer(1001)
        sink = scene.view_sink("viewer1")
        for k in range(3):
            sink(sample_at(k * 0.01, 0.1 * k, 0.0))
        await until(at_x(first, 0.2))
        sink(sample_at(0.03, 0.3, 0.0))  # one more, within a frame of that draw; then it pauses
        await until(at_x(first, 0.3))
        await until(trail_reaches(first, 0.3))  # its trail's last points, once quiet
        late = client_of_viewer(1002)  # connects while it is paused
        await until(at_x(late, 0.3))
        await until(trail_reaches(late, 0.3))

    asyncio.run(scenario())


def test_the_trail_breaks_at_gaps_and_never_draws_across_one():
    track = Track()
    for k in range(20):  # 0.2 s along x
        track.take(sample_at(k * 0.01, k * 0.01, 0.0))
    for k in range(20):  # 5 s later, elsewhere: a reconnect
        track.take(sample_at(5.0 + k * 0.01, 1.0, k * 0.01))
    track.take(stream.Replay(state="playing", session_id=1, gap=True))  # a seek
    for k in range(20):
        track.take(sample_at(6.0 + k * 0.01, -1.0, -k * 0.01))
    assert len([line for line in track.trail if line]) == 3
    segs = track.segments()
    lengths = np.linalg.norm(segs[:, 1, :2] - segs[:, 0, :2], axis=1)
    assert lengths.max() < 0.02  # no segment spans a gap


def listening_addresses(port):
    """The local addresses the kernel has a listening TCP socket on, for ``port`` (Linux)."""
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = open(table).read().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            addr, p = local.split(":")
            if int(p, 16) == port and state == "0A":  # 0A: LISTEN
                out.append(addr)
    return out


@pytest.mark.skipif(not os.path.exists("/proc/net/tcp"), reason="reads the kernel's socket table (Linux)")
def test_the_3d_view_binds_the_apps_host():
    async def scenario():
        async with running_scene() as (_, scene):
            return listening_addresses(scene.port)

    assert asyncio.run(scenario()) == ["0100007F"]  # 127.0.0.1, and nothing else


def test_the_quaternion_filter_integrates_as_scipy_does_and_levels_a_tilted_reading():
    rng = np.random.default_rng(1)
    f = AttitudeFilter(gain_per_s=0.0)  # the gyro alone
    truth, t = Rotation.identity(), 0.0
    f.step(t, (0, 0, 0), (0, 0, 9.81))
    for _ in range(500):
        w = rng.normal(0, 0.5, 3)
        t += 0.01
        f.step(t, w, (0, 0, 9.81))
        truth = truth * Rotation.from_rotvec(w * 0.01)
    assert (f.q.inv() * truth).magnitude() < 1e-9
    # a hull pitched and rolled, at rest: once the filter has settled, the levelled reading is
    # gravity alone (the planar model's 0 on x and y), where the raw one leaks g sin(pitch)
    for roll, pitch in ((0.1, 0.0), (0.0, 0.08), (0.15, -0.1)):
        body = Rotation.from_euler("ZYX", [0.3, pitch, roll])
        reading = body.inv().apply([0.0, 0.0, 9.81])
        g = AttitudeFilter(gain_per_s=5.0)
        for k in range(2000):
            g.step(k * 0.01, (0.0, 0.0, 0.0), reading)
        assert np.allclose(g.roll_pitch(), (roll, pitch), atol=1e-6)
        assert np.allclose(g.level(reading), (0.0, 0.0, 9.81), atol=1e-5)
        assert abs(reading[0]) > 0.5 * 9.81 * abs(math.sin(pitch)) - 1e-12


def est_at(x, y, heading):
    return stream.Est(
        speed_m_s=0.1,
        speed_std_m_s=0.01,
        u_m_s=0.1,
        u_std_m_s=0.01,
        v_m_s=0.0,
        v_std_m_s=0.01,
        r_rad_s=0.0,
        r_std_rad_s=0.01,
        heading_rad=heading,
        heading_std_rad=0.02,
        x_m=x,
        x_std_m=0.01,
        y_m=y,
        y_std_m=0.01,
        accel_bias_m_s2=[0.0, 0.0],
        accel_bias_std_m_s2=[0.01, 0.01],
        gyro_bias_z_rad_s=0.0,
        gyro_bias_z_std_rad_s=0.001,
        innovation=[0.0, 0.0, 0.0],
        innovation_std=[0.1, 0.1, 0.01],
        nis=3.0,
    )


def yaw_of(node):
    return Rotation.from_quat(node.wxyz, scalar_first=True).as_euler("zyx")[0]


def test_the_fish_swims_at_the_estimate_and_the_open_loop_ghost_at_the_prediction():
    """With an estimate the fish (and its trail and camera) is at the estimated pose and a faint
    ghost at the open-loop one; the checkbox hides the ghost; a sample without an estimate (a
    replay) puts the fish back at the prediction, with no ghost."""

    async def scenario():
        async with running_scene() as (hub, scene):
            fish, ghost = scene.shared.fish, scene.shared.ghost
            for k in range(5):
                s = sample_at(k * 0.01, 0.5, -0.2, heading=0.3)
                hub.publish(dataclasses.replace(s, est=est_at(0.45, -0.1, 0.4)))
            await until(lambda: tuple(fish.position[:2]) == pytest.approx((0.45, -0.1)))
            seen = {
                "fish": (tuple(fish.position), yaw_of(fish)),
                "ghost": (tuple(ghost.position), yaw_of(ghost)),
                "ghost visible": ghost.visible,
                "pose": scene.live.pose(),
            }
            scene.set_ghost(False)
            await until(lambda: not ghost.visible)
            scene.set_ghost(True)
            await until(lambda: ghost.visible)
            hub.publish(sample_at(0.05, 0.6, -0.3))  # no estimate: the prediction, no ghost
            await until(lambda: tuple(fish.position[:2]) == pytest.approx((0.6, -0.3)))
            seen["ghost without an estimate"] = ghost.visible
            seen["trail lines"] = len([line for line in scene.live.trail if line])
            return seen

    seen = asyncio.run(scenario())
    (pos, yaw) = seen["fish"]
    assert pos == pytest.approx((0.45, -0.1, 0.0)) and yaw == pytest.approx(0.4)
    (gpos, gyaw) = seen["ghost"]
    assert gpos == pytest.approx((0.5, -0.2, 0.0)) and gyaw == pytest.approx(0.3)
    assert seen["ghost visible"] and seen["pose"] == pytest.approx((0.45, -0.1, 0.4))
    assert seen["ghost without an estimate"] is False
    assert seen["trail lines"] == 2  # the estimate's path and the prediction's, never joined


def test_a_following_camera_keeps_the_viewers_angle_within_its_distances_and_never_drifts():
    """Issue 23 item 1: the camera is set whole from the fish's pose and the viewer's orbit, so a
    fish that swims for minutes stays in view (it used to move by increments, and its look-at
    point moved twice as far as the fish: after a few minutes the view was empty)."""
    from app.view3d import CAMERA_MAX_M, CAMERA_MIN_M, CAMERA_OFFSET_M, camera_offset

    mine = np.array([0.3, -0.4, 0.5])
    assert np.allclose(camera_offset(mine), mine)  # the viewer's own orbit
    far = camera_offset(np.array([30.0, 0.0, 40.0]))
    assert np.linalg.norm(far) == pytest.approx(CAMERA_MAX_M) and far[0] / far[2] == pytest.approx(0.75)
    near = camera_offset(np.array([0.0, 0.01, 0.0]))
    assert np.linalg.norm(near) == pytest.approx(CAMERA_MIN_M)
    for bad in (np.zeros(3), np.array([np.nan, 0.0, 1.0])):
        assert np.allclose(camera_offset(bad), CAMERA_OFFSET_M)


def test_a_lagging_or_easing_client_does_not_pull_the_camera_behind_the_fish():
    """What a slow page's viser client reports is not the viewer's orbit: a camera that looks
    where the server looked seconds ago, or one that trails the fish by its own way (a client
    easing toward the last setting). Taken for the viewer's, each such report put the camera a
    step further behind, and after 10 minutes of a CI run it was at its far limit with the fish
    a few pixels at the horizon. A viewer who orbits or zooms is still followed."""
    from collections import deque

    from app.view3d import CAMERA_OFFSET_M, _viewers_orbit

    offset = np.array(CAMERA_OFFSET_M)
    sets: deque = deque(maxlen=40)
    for k in range(40):  # the fish swims along x at 0.1 m per setting (fast: robot time sped up)
        target = np.array([0.1 * k, 0.0, 0.0])
        sets.append((target + offset, target))
    latest = sets[-1][1]
    # a client behind by ten settings: that setting's camera, whole
    assert not _viewers_orbit(sets[-11][0], sets[-11][1], offset, sets)
    # a client easing: the latest look, the camera partway from the last setting's place
    eased = sets[-2][0] + 0.5 * (sets[-1][0] - sets[-2][0])
    assert not _viewers_orbit(eased, latest, offset, sets)
    # a camera that stayed put while the fish swam on (looking where the server now looks)
    assert not _viewers_orbit(sets[-20][0], latest, offset, sets)
    # the viewer orbits a quarter turn about the fish, and zooms out
    turned = np.array([-offset[1], offset[0], offset[2]])
    assert _viewers_orbit(latest + turned, latest, offset, sets)
    assert _viewers_orbit(latest + 2.0 * offset, latest, offset, sets)
