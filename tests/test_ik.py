"""Inverse kinematics: reachable targets to < 1e-6 mm (checked with the simulator's own
chain), joint limits, unreachable targets flagged, null-space posture, the complete model's
joint Jacobian against finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from calib import build_model, paper8_robot, paper12_robot
from calib.robot.ik import chain_kinematics, model_kinematics, solve_ik
from calib.robot.nominal import Robot
from calib.tables.posetable import PoseTable
from calib.utils import se3
from synthetic_images.truth import TrueRobot, random_truth


def _configs(q):
    q = np.atleast_2d(q)
    return PoseTable(config=[f"t{i}" for i in range(len(q))], seq=np.arange(len(q)), q_rad=q)


def _exact_fk(robot, q):
    """Forward kinematics of the simulator's separate chain with all errors zero."""
    k = robot.k
    z = np.zeros(k)
    t = TrueRobot(robot=robot, d_alpha_rad=z, d_a_mm=z, d_d_mm=z, z0_rad=z,
                  elastic_rad=np.zeros((k, k, 1)))
    return t.flange_poses(_configs(q))


def _robot(k, limit_deg=90.0):
    alpha = np.where(np.arange(k) % 2 == 0, -90.0, 90.0)
    a = np.where(np.arange(k) % 2 == 0, 60.0, 0.0)
    return Robot(alpha_rad=np.radians(alpha), a_mm=a, theta_rad=np.zeros(k), d_mm=np.full(k, 5.0),
                 min_rad=np.full(k, -np.radians(limit_deg)), max_rad=np.full(k, np.radians(limit_deg)))


@pytest.mark.parametrize("robot", [paper12_robot(), paper8_robot(), _robot(24)],
                         ids=["k12", "k8", "k24"])
def test_reaches_reachable_targets(robot):
    rng = np.random.default_rng(0)
    q_true = robot.random_configurations(300, rng, margin=0.05)
    T = _exact_fk(robot, q_true)
    seed = np.clip(q_true + rng.normal(scale=0.15, size=q_true.shape), robot.min_rad, robot.max_rad)
    res = solve_ik(robot, T, seed)
    assert res.converged.mean() >= 0.99
    assert np.all(robot.within_limits(res.q_rad))
    e = se3.pose_error(_exact_fk(robot, res.q_rad), T)
    ok = res.converged
    assert np.max(np.linalg.norm(e[ok, :3], axis=1)) < 1e-6
    assert np.max(np.linalg.norm(e[ok, 3:], axis=1)) < 1e-9
    np.testing.assert_allclose(res.pos_err_mm[ok], np.linalg.norm(e[ok, :3], axis=1), atol=1e-7)
    assert all(s == "converged" for s, c in zip(res.status, ok) if c)


def test_without_seed_restarts_find_solutions():
    robot = paper8_robot()
    q_true = robot.random_configurations(200, np.random.default_rng(3), margin=0.05)
    res = solve_ik(robot, robot.fk(q_true), rng=0)
    assert res.converged.mean() >= 0.99
    assert np.all(robot.within_limits(res.q_rad))


def test_limits_are_respected_and_unreachable_targets_flagged():
    robot = paper12_robot(limit_deg=60.0)
    rng = np.random.default_rng(1)
    q_out = rng.uniform(-np.radians(85), np.radians(85), size=(60, 12))
    q_out[:, 3] = np.radians(80.0)  # joint 4 beyond its 60 deg limit in every target
    T = paper12_robot(limit_deg=90.0).fk(q_out)
    far = se3.make_T(np.eye(3), [5000.0, 0.0, 0.0])  # far outside the workspace
    T = np.concatenate([T, far[None]])
    res = solve_ik(robot, T, np.clip(q_out[[*range(60), 0]], robot.min_rad, robot.max_rad))
    assert res.q_rad.shape == (61, 12)  # nothing dropped
    assert np.all(robot.within_limits(res.q_rad))
    assert not res.converged[60] and res.status[60] != "converged"
    assert res.pos_err_mm[60] > 4000
    # converged rows really reach their targets inside the limits; failed ones say why
    e = se3.pose_error(_exact_fk(robot, res.q_rad), T)
    assert np.all(np.linalg.norm(e[res.converged, :3], axis=1) < 1e-6)
    assert {s for s in res.status if s != "converged"} <= {
        "unreachable within joint limits", "not converged",
        "not reached: stuck at a singular configuration (workspace boundary?)"}
    assert (~res.converged).sum() >= 1
    assert np.array_equal(res.failed_rows(), np.flatnonzero(~res.converged))


def test_null_space_pull_chooses_the_posture():
    robot = paper12_robot()
    rng = np.random.default_rng(5)
    q_a = robot.random_configurations(40, rng, margin=0.2)
    T = robot.fk(q_a)
    q_b = robot.random_configurations(40, rng, margin=0.2)
    mid = np.zeros(12)
    near_a = solve_ik(robot, T, mid, rest=q_a, null_gain=0.3, max_iter=200)
    near_b = solve_ik(robot, T, mid, rest=q_b, null_gain=0.3, max_iter=200)
    ok = near_a.converged & near_b.converged
    assert ok.mean() > 0.8
    da = np.linalg.norm(near_a.q_rad - q_a, axis=1)[ok]
    db = np.linalg.norm(near_b.q_rad - q_a, axis=1)[ok]
    assert np.median(da) < 0.5 * np.median(db)


def test_single_target_and_fixed_offsets():
    robot = paper8_robot()
    off = np.zeros((8, 4))
    off[:, 0] = 0.01
    off[:, 1] = -1.0
    q = np.radians([10, -20, 30, 15, -5, 25, 10, -30])
    T = chain_kinematics(robot, off)(q[None])[0][0]
    res = solve_ik(robot, T, np.zeros(8), kinematics=chain_kinematics(robot, off))
    assert res.converged[0] and res.pos_err_mm[0] < 1e-8


def test_model_kinematics_jacobian_matches_finite_differences():
    robot = paper8_robot()
    model = build_model(robot)
    truth = random_truth(robot, np.random.default_rng(0))
    p = model.zeros()
    for name, v in truth.named_parameters().items():
        p[model.index(name)] = v
    q = robot.random_configurations(5, np.random.default_rng(2))
    tmpl = _configs(q)
    kin = model_kinematics(model, p, tmpl)
    T, J = kin(q)
    np.testing.assert_allclose(T, model.predict(p, tmpl), atol=1e-12)
    h = 1e-6
    for j in range(robot.k):
        qp, qm = q.copy(), q.copy()
        qp[:, j] += h
        qm[:, j] -= h
        d = (se3.pose_error(T, kin(qp)[0]) - se3.pose_error(T, kin(qm)[0])) / (2 * h)
        np.testing.assert_allclose(J[:, :, j], d, atol=2e-4 * np.abs(J).max())
    # the elastic dependence matters: the plain chain Jacobian differs from it
    _, J0 = chain_kinematics(robot)(q)
    assert np.abs(J - J0).max() > 1e-3 * np.abs(J).max()
