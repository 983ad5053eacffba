"""Kinematics and model Jacobians against an independent reference and finite differences."""

import json

import numpy as np
import pytest

from calib import Model, PoseTable, paper8_robot, paper12_robot
from calib.effects import Chebyshev, Geometry
from calib.robot.kinematics import chain
from calib.utils import se3


def table3_params(model):
    p = model.zeros()
    for i, n in enumerate(model.param_names):
        if n.endswith("d_alpha_rad"):
            p[i] = -0.01
        elif n.endswith(("d_a_mm", "d_d_mm")):
            p[i] = -2.0
        elif n.endswith("z0_rad"):
            p[i] = 0.01
        else:
            p[i] = 0.002
    return p


def configs(q):
    return PoseTable(config=[f"c{i}" for i in range(len(q))], seq=np.arange(len(q)), q_rad=q)


def test_fk_matches_independent_reference(examples):
    cases = json.loads((examples / "fk_reference.json").read_text())
    assert len(cases) >= 3
    for case in cases:
        robot = paper12_robot() if "paper12" in case["name"] else paper8_robot()
        q = np.radians(case["q_deg"])
        model = Model(robot)
        p = table3_params(model) if "errors" in case["name"] else model.zeros()
        T = model.predict(p, configs(q))
        np.testing.assert_allclose(T, np.array(case["T_0_k"]), atol=1e-9, err_msg=case["name"])


def test_two_link_planar_hand_computed():
    # alpha = 0, a = [0, L1], theta = q: planar 2R arm; frame 2 origin at L1 (cos q1, sin q1)
    T = chain(np.zeros(2), [0.0, 100.0], [0.3, 0.5], np.zeros(2))[0, -1]
    np.testing.assert_allclose(T[:3, 3], [100 * np.cos(0.3), 100 * np.sin(0.3), 0], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3], se3.rot_z(0.8), atol=1e-15)


def _fd_twist_jacobian(model, p, data, h=1e-6):
    T = model.predict(p, data)
    J = np.zeros((data.n, 6, p.size))
    for i in range(p.size):
        e = np.zeros_like(p)
        e[i] = h
        J[:, :, i] = (
            se3.pose_error(T, model.predict(p + e, data)) - se3.pose_error(T, model.predict(p - e, data))
        ) / (2 * h)
    return J


@pytest.mark.parametrize("order", [0, 1, 2, 3])
def test_twist_jacobian_matches_finite_differences(order):
    rng = np.random.default_rng(order)
    robot = paper8_robot()
    model = Model(robot, Chebyshev(order=order))
    p = rng.normal(size=model.n_params) * 0.01
    data = configs(robot.random_configurations(6, rng))
    J = model.twist_jacobian(p, data)
    Jfd = _fd_twist_jacobian(model, p, data)
    np.testing.assert_allclose(J, Jfd, atol=1e-6 * np.abs(J).max())


def test_residual_jacobian_is_exact_away_from_zero():
    rng = np.random.default_rng(7)
    robot = paper8_robot()
    model = Model(robot, Chebyshev(order=1))
    data = configs(robot.random_configurations(4, rng))
    p_true = rng.normal(size=model.n_params) * 0.02
    meas = data.with_poses(model.predict(p_true, data))
    p = np.zeros(model.n_params)
    _, dE = model.residuals_and_jacobian(p, meas)
    h = 1e-6
    for i in rng.choice(model.n_params, 12, replace=False):
        e = np.zeros_like(p)
        e[i] = h
        fd = (model.residuals(p + e, meas) - model.residuals(p - e, meas)) / (2 * h)
        np.testing.assert_allclose(dE[:, :, i], fd, atol=1e-6)


def test_parameter_names_units_and_count():
    robot = paper12_robot()
    model = Model(robot)
    assert model.n_params == 12 * (2 * 12 + 4) == 336
    assert model.param_names[:3] == ["mdh.j1.d_alpha_rad", "mdh.j1.d_a_mm", "mdh.j1.d_d_mm"]
    assert "chebyshev.j12.q12_T2_rad" in model.param_names
    units = dict(zip(model.param_names, model.param_units))
    assert units["mdh.j3.d_a_mm"] == "mm" and units["chebyshev.j3.z0_rad"] == "rad"
    # order 0 keeps only the zero offsets
    assert Model(robot, Chebyshev(order=0)).n_params == 12 * 4


def test_chebyshev_contribution_hand_computed():
    robot = paper8_robot()  # limits +/-60 deg
    model = Model(robot, Chebyshev(order=2, joints=(3,)))
    p = model.zeros()
    p[model.index("chebyshev.j3.z0_rad")] = 0.01
    p[model.index("chebyshev.j3.q2_T1_rad")] = 0.002
    p[model.index("chebyshev.j3.q2_T2_rad")] = 0.003
    q = np.zeros((1, 8))
    q[0, 1] = np.radians(30.0)  # normalised 0.5: T1 = 0.5, T2 = 2*0.25-1 = -0.5
    d = model.joint_angle_errors(p, configs(q))
    assert d[0, 2] == pytest.approx(0.01 + 0.002 * 0.5 - 0.003 * 0.5)
    assert np.count_nonzero(d) == 1


def test_effects_compose_flat_and_reject_duplicates():
    with pytest.raises(ValueError, match="appear twice"):
        Geometry() + Chebyshev(order=1) + Chebyshev(order=2, joints=2)
    from calib.effects import backlash

    s = Geometry() + (Chebyshev(order=1) + backlash.Backlash(joints=2))
    assert [e.name for e in s] == ["mdh", "chebyshev", "backlash"]  # flat, in order
    model = Model(paper8_robot(), list(s)[1:])
    assert model.param_names[-1] == "backlash.j2.offset_rad"
