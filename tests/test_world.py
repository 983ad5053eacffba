"""The synthetic world's geometry: camera, marker mounting, markers, view checks."""

from __future__ import annotations

import numpy as np
import pytest

from calib.tables.posetable import PoseTable
from calib.utils import se3
from calib.utils.errors import InputError
from synthetic_images.world import default_world, facing, look_at, marker_set


def _table(q, load=0.0):
    return PoseTable(tuple(f"q{i}" for i in range(len(q))), np.arange(len(q)), q, load_kg=load)


@pytest.fixture(scope="module")
def world():
    return default_world(0, kind="clean")


def test_camera_is_table5(world):
    c = world.camera
    assert (c.width, c.height) == (5120, 5120)
    assert c.fx == pytest.approx(15.96e-3 / 2.5e-6) and c.fx == pytest.approx(6384.0)
    assert c.cx == pytest.approx(2559.5)
    assert any(d != 0 for d in c.dist)


def test_look_at_and_facing():
    T = look_at([100.0, 50.0, 200.0], [300.0, 0.0, 0.0])
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    z = np.array([200.0, -50.0, -200.0]) / np.linalg.norm([200.0, -50.0, -200.0])
    np.testing.assert_allclose(R[:, 2], z, atol=1e-12)
    assert R[2, 0] == pytest.approx(0.0, abs=1e-12)  # image x stays horizontal
    assert R[2, 1] < 0  # image y (down) points down in the world
    F = facing(se3.make_T(p=[0.0, 0.0, 0.0]), [0.0, 0.0, 10.0])
    np.testing.assert_allclose(F[:3, 2], [0.0, 0.0, 1.0], atol=1e-12)


def test_marker1_mounting_error_is_small_but_real(world):
    dT = se3.inv(world.T_K_m1_nominal) @ world.T_K_m1
    dp = np.linalg.norm(dT[:3, 3])
    dr = np.linalg.norm(se3.log_so3(dT[:3, :3]))
    assert 0.05 < dp < 4.0
    assert np.radians(0.05) < dr < np.radians(4.0)
    np.testing.assert_allclose(world.T_m2_0_known @ world.T_0_m2, np.eye(4), atol=1e-9)


def test_marker2_in_view_and_facing(world):
    g = world.view_geometry(world.T_c_m2()[None], 50.0)
    assert g["in_view"][0] and g["facing"][0]
    assert 400 < g["depth_mm"][0] < 800


def test_workspace_in_view(world):
    """A useful share of random configurations shows marker-1 at the paper's distances."""
    q = world.robot.random_configurations(2000, np.random.default_rng(1))
    t = _table(q)
    vis = world.marker1_visible(t)
    assert 0.08 < vis.mean() < 0.5
    g = world.view_geometry(world.T_c_m1(t), 50.0)
    d = g["depth_mm"][vis]
    assert d.min() > 250 and d.max() < 800 and np.median(d) < 600
    # marker centre projected by hand (pinhole + the camera's distortion through cv2)
    i = int(np.flatnonzero(vis)[0])
    P = world.T_c_m1(t.subset([i]))[0][:3, 3]
    uv = world.camera.project(P)
    assert 0 < uv[0] < 5120 and 0 < uv[1] < 5120
    # marker poses dict
    poses = world.marker_poses(t.subset([i]))
    np.testing.assert_allclose(poses[1][0], world.T_c_0 @ world.T_0_8(t.subset([i]))[0] @ world.T_K_m1)
    np.testing.assert_allclose(poses[2][0], world.T_c_m2())


def test_view_geometry_by_hand(world):
    """Fronto-parallel 50 mm marker 400 mm in front of the camera: side = 50 f / 400 px
    (within the barrel distortion near the centre), tilt 0, in view."""
    T = se3.make_T(se3.rot_x(np.pi), [0.0, 0.0, 400.0])
    g = world.view_geometry(T[None], 50.0)
    assert g["in_view"][0] and g["tilt_deg"][0] == pytest.approx(0.0, abs=1e-9)
    assert g["side_px"][0] == pytest.approx(50 * 6384 / 400, rel=2e-3)
    back = se3.make_T(np.eye(3), [0.0, 0.0, 400.0])  # printed face away from the camera
    assert not world.view_geometry(back[None], 50.0)["facing"][0]
    far_left = se3.make_T(se3.rot_x(np.pi), [-400.0, 0.0, 400.0])
    assert not world.view_geometry(far_left[None], 50.0)["in_view"][0]


def test_load_makes_the_arm_bend_more(world):
    q = world.robot.random_configurations(20, np.random.default_rng(3))
    d0 = world.truth.joint_angle_errors(world.truth.context(_table(q, 0.0)))
    d1 = world.truth.joint_angle_errors(world.truth.context(_table(q, 1.0)))
    d2 = world.truth.joint_angle_errors(world.truth.context(_table(q, 2.0)))
    np.testing.assert_allclose(d2 - d1, d1 - d0, atol=1e-15)  # linear in the payload
    assert np.max(np.abs(d1 - d0)) > 1e-4
    rigid = default_world(0, elastic_per_kg_rel=0.0, kind="clean")
    e0 = rigid.truth.joint_angle_errors(rigid.truth.context(_table(q, 0.0)))
    e1 = rigid.truth.joint_angle_errors(rigid.truth.context(_table(q, 1.0)))
    np.testing.assert_allclose(e0, e1)
    np.testing.assert_allclose(e0, d0)  # same random stream, same zero-load truth


def test_seeds():
    a, b, c = default_world(5), default_world(5), default_world(6)
    np.testing.assert_array_equal(a.T_K_m1, b.T_K_m1)
    np.testing.assert_array_equal(a.truth.d_a_mm, b.truth.d_a_mm)
    assert not np.allclose(a.truth.d_a_mm, c.truth.d_a_mm)
    d = a.to_dict()
    assert set(d) >= {"T_c_0", "T_K_m1", "T_K_m1_nominal", "T_0_m2", "T_m2_0_known", "T_L_0"}


def test_marker_families():
    aruco = marker_set("aruco")
    assert aruco.bits(1).shape == (6, 6) and aruco.bits(1)[0].sum() == 0  # black border
    april = marker_set("apriltag")
    assert april.dictionary == "DICT_APRILTAG_36h11" and april.bits(2).shape == (8, 8)
    ch = marker_set("charuco")
    m1 = ch.by_role("marker-1")
    assert m1.extra["squares_x"] * m1.extra["square_mm"] == pytest.approx(50.0)
    assert set(m1.extra["marker_ids"]).isdisjoint(ch.by_role("marker-2").extra["marker_ids"])
    with pytest.raises(InputError, match="unknown marker family"):
        marker_set("qr")
    assert default_world(0, marker_family="apriltag").markers.family == "apriltag"
