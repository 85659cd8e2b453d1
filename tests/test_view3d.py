"""The measured attitude filter and the 3D scene."""

import asyncio
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from app.attitude import AttitudeFilter
from app.hub import Hub, Message
from app.view3d import Scene3D, ellipsoid_mesh
from model import FishParams


def test_yaw_follows_the_gyro():
    f = AttitudeFilter()
    for k in range(201):
        f.update(k * 0.01, [0.0, 0.0, 0.5], [0.0, 0.0, 9.81])
    roll, pitch, yaw = f.euler_deg
    assert yaw == pytest.approx(math.degrees(1.0), abs=0.01) and abs(roll) < 1e-6 and abs(pitch) < 1e-6


def test_the_accelerometer_pulls_a_tilt_back_and_a_gyro_bias_cannot_tilt_it():
    f = AttitudeFilter(gain_per_s=2.0)
    tilted = Rotation.from_euler("x", 10, degrees=True)   # the body rolled 10 deg
    g_body = tilted.inv().apply([0, 0, 9.81])
    for k in range(1000):
        f.update(k * 0.01, [0.0, 0.0, 0.0], g_body)
    assert f.euler_deg[0] == pytest.approx(10.0, abs=0.2)
    level = AttitudeFilter(gain_per_s=2.0)
    for k in range(3000):
        level.update(k * 0.01, [0.01, 0.0, 0.0], [0.0, 0.0, 9.81])   # 0.01 rad/s roll bias for 30 s
    assert abs(level.euler_deg[0]) < 0.5                                # integrated alone: 17 deg


def test_a_gap_is_not_integrated():
    f = AttitudeFilter()
    f.update(0.0, [0, 0, 1.0], [0, 0, 9.81])
    f.update(5.0, [0, 0, 1.0], [0, 0, 9.81])      # 5 s later: a link drop, not 5 rad of yaw
    assert abs(f.euler_deg[2]) < 1e-9


def test_ellipsoid_mesh_has_the_body_size():
    v, faces = ellipsoid_mesh(0.245, 0.096)
    assert v[:, 0].max() == pytest.approx(0.1225) and v[:, 1].max() == pytest.approx(0.048, rel=0.01)
    assert faces.max() < len(v)


def test_the_scene_follows_the_prediction_and_the_servo_angles():
    async def scenario():
        hub = Hub()
        scene = Scene3D(hub, FishParams(), "127.0.0.1", 0)
        await scene.start()
        try:
            pred = {"x_m": 0.5, "y_m": -0.2, "heading_rad": 0.3, "fins_deg": [0, 40, -90, 0, -40, -90],
                    "fin_force_N": [[0.1, 0.05], [0.1, -0.05]]}
            for k in range(5):
                hub.publish(Message({"type": "sample", "t_s": k * 0.01, "source": "live",
                                     "meas": {"accel_m_s2": [0, 0, 9.81], "gyro_rad_s": [0, 0, 0]}, "pred": pred}))
            for _ in range(100):
                await asyncio.sleep(0.02)
                if scene.frames:
                    break
            return scene, scene.port
        finally:
            await scene.stop()

    scene, port = asyncio.run(scenario())
    assert port and scene.frames >= 1
    np.testing.assert_allclose(scene.world.position, (-0.5, 0.2, 0.0))       # following the fish
    yaw = Rotation.from_quat(scene.fish.wxyz, scalar_first=True).as_euler("zyx")[0]
    assert yaw == pytest.approx(0.3)
    left = Rotation.from_quat(scene.fins["left"].wxyz, scalar_first=True)
    np.testing.assert_allclose(left.as_matrix(), Rotation.from_euler("YZY", [0, 40, -90], degrees=True).as_matrix(),
                               atol=1e-6)
