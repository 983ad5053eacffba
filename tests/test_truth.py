"""The simulator's true robot against independent example data and hand-computed cases."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from calib.robot.nominal import paper8_robot, paper12_robot
from calib.tables.posetable import PoseTable, read_pose_table
from calib.utils import se3
from synthetic_images.truth import (
    HIDDEN_EFFECTS,
    HiddenEffect,
    SimContext,
    TrueRobot,
    paper12_truth,
    random_truth,
    register_hidden,
)


def _table(q_rad, load_kg=0.0):
    q = np.atleast_2d(q_rad)
    return PoseTable(tuple(f"t{i}" for i in range(len(q))), np.arange(len(q)), q, load_kg=load_kg)


def test_paper12_truth_matches_fk_reference(examples):
    cases = {c["name"]: c for c in json.loads((examples / "fk_reference.json").read_text())}
    case = cases["paper12-table3-errors"]
    q = np.radians(np.asarray(case["q_deg"]))
    T = paper12_truth().flange_poses(_table(q))
    np.testing.assert_allclose(T, np.asarray(case["T_0_k"]), atol=1e-9)


def test_zero_truth_matches_nominal_fk_reference(examples):
    cases = {c["name"]: c for c in json.loads((examples / "fk_reference.json").read_text())}
    for name, robot in (("paper12-nominal", paper12_robot()), ("exp8-nominal", paper8_robot())):
        case = cases[name]
        k = robot.k
        zero = TrueRobot(robot, np.zeros(k), np.zeros(k), np.zeros(k), np.zeros(k),
                         np.zeros((k, k, 2)))
        T = zero.flange_poses(_table(np.radians(np.asarray(case["q_deg"]))))
        np.testing.assert_allclose(T, np.asarray(case["T_0_k"]), atol=1e-9)


def test_paper12_truth_matches_noise_free_test_poses(examples):
    t = read_pose_table(examples / "paper12-noise-free" / "test_truth.csv")
    T = paper12_truth().flange_poses(t.with_poses(None))
    np.testing.assert_allclose(T[:, :3, 3], t.T_0_K[:, :3, 3], atol=1e-6)
    np.testing.assert_allclose(T[:, :3, :3], t.T_0_K[:, :3, :3], atol=1e-9)


def test_joint_angle_errors_by_hand():
    """eq. 3-4 written out for one configuration: z0 + sum_j z_j1 x_j + z_j2 (2 x_j^2 - 1),
    with the coefficients growing linearly with the payload."""
    robot = paper8_robot()
    rng = np.random.default_rng(4)
    t = random_truth(robot, rng, elastic_per_kg=0.001)
    q = robot.random_configurations(1, rng)
    for load in (0.0, 1.5):
        got = t.joint_angle_errors(t.context(_table(q, load)))[0]
        x = 2 * (q[0] - robot.min_rad) / (robot.max_rad - robot.min_rad) - 1
        for i in range(robot.k):
            want = t.z0_rad[i]
            for j in range(robot.k):
                z1 = t.elastic_rad[i, j, 0] + load * t.elastic_per_kg[i, j, 0]
                z2 = t.elastic_rad[i, j, 1] + load * t.elastic_per_kg[i, j, 1]
                want += z1 * x[j] + z2 * (2 * x[j] ** 2 - 1)
            assert got[i] == pytest.approx(want, abs=1e-15)


def test_frame_poses_chain_by_hand():
    robot = paper8_robot()
    t = random_truth(robot, 1)
    q = robot.random_configurations(2, 2)
    table = _table(q)
    F = t.frame_poses(table)
    assert F.shape == (2, robot.k + 1, 4, 4)
    np.testing.assert_allclose(F[:, 0], np.broadcast_to(np.eye(4), (2, 4, 4)))
    dth = t.joint_angle_errors(t.context(table))
    i = 4  # frame 5 from frame 4 by Rx Dx Rz Dz (eq. 2), written with plain matrices
    al = robot.alpha_rad[i] + t.d_alpha_rad[i]
    a = robot.a_mm[i] + t.d_a_mm[i]
    th = q[1, i] + robot.theta_rad[i] + dth[1, i]
    d = robot.d_mm[i] + t.d_d_mm[i]
    ca, sa, ct, st = math.cos(al), math.sin(al), math.cos(th), math.sin(th)
    step = np.array([[ct, -st, 0, a], [ca * st, ca * ct, -sa, -sa * d],
                     [sa * st, sa * ct, ca, ca * d], [0, 0, 0, 1]])
    np.testing.assert_allclose(F[1, i + 1], F[1, i] @ step, atol=1e-12)
    np.testing.assert_allclose(t.flange_poses(table), F[:, -1] @ robot.T_K_tool)


def test_hidden_effects_registry_and_physics():
    @register_hidden
    class _ConstantOffset(HiddenEffect):
        name = "_test-constant-offset"

        def __init__(self, joint=3, offset_rad=0.004):
            self.joint, self.offset_rad = joint, offset_rad

        def joint_offsets(self, ctx: SimContext):
            out = np.zeros_like(ctx.q_rad)
            out[:, self.joint - 1] = self.offset_rad
            return out

    try:
        assert HIDDEN_EFFECTS["_test-constant-offset"] is _ConstantOffset
        robot = paper8_robot()
        base = random_truth(robot, 7)
        planted = random_truth(robot, 7, hidden=[_ConstantOffset()])
        same = random_truth(robot, 7)
        same.z0_rad = same.z0_rad.copy()
        same.z0_rad[2] += 0.004  # a constant joint offset is a zero-offset change
        table = _table(robot.random_configurations(5, 3))
        np.testing.assert_allclose(planted.flange_poses(table), same.flange_poses(table), atol=1e-12)
        assert not np.allclose(planted.flange_poses(table), base.flange_poses(table))
        d = planted.to_dict()
        assert d["hidden_effects"] == [{"name": "_test-constant-offset", "joint": 3, "offset_rad": 0.004}]
    finally:
        HIDDEN_EFFECTS.pop("_test-constant-offset", None)


def test_measurement_noise_statistics():
    robot = paper8_robot()
    t = random_truth(robot, 0)
    table = _table(robot.random_configurations(4000, 1))
    T_true = t.flange_poses(table)
    T_meas = t.measured_poses(table, sigma_pos_mm=0.05, sigma_rot_rad=2e-4, rng=2)
    dT = np.linalg.inv(T_true) @ T_meas
    v = dT[:, :3, 3]
    w = se3.log_so3(dT[:, :3, :3])
    assert np.std(v, axis=0) == pytest.approx([0.05] * 3, rel=0.05)
    assert np.std(w, axis=0) == pytest.approx([2e-4] * 3, rel=0.05)
    assert abs(np.mean(v)) < 0.003


def test_random_truth_sizes_and_seeding():
    robot = paper8_robot()
    a, b = random_truth(robot, 11), random_truth(robot, 11)
    np.testing.assert_array_equal(a.elastic_rad, b.elastic_rad)
    assert np.all(np.abs(a.d_a_mm) <= 2.0) and np.all(np.abs(a.z0_rad) <= 0.01)
    assert np.all(np.abs(a.elastic_rad) <= 0.002) and a.elastic_rad.shape == (8, 8, 2)
    assert not np.allclose(random_truth(robot, 12).d_a_mm, a.d_a_mm)
    named = a.named_parameters()
    assert named["mdh.j3.d_a_mm"] == a.d_a_mm[2]
    assert named["chebyshev.j2.q5_T2_rad"] == a.elastic_rad[1, 4, 1]
