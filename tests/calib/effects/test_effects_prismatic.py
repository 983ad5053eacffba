"""Every registered effect works on URDF robots: a prismatic first joint (the TIAGo torso)
and Hayati's parallel-axis parameters, with analytic Jacobians against finite differences
and units that follow the joint type."""

from pathlib import Path

import numpy as np
import pytest
from fd_jacobian import fd_pose_jacobian  # noqa: E402

from calib import Model, PoseTable
from calib.effects import Chebyshev, Geometry, Marker, available_effects
from calib.robot.urdf import parse_urdf
from calib.robot.urdf_convert import load_robot_description, robot_from_urdf
from calib.utils import se3

TIAGO = load_robot_description(Path(__file__).parents[2] / "data" / "tiago" / "tiago_arm.urdf",
                               "base_footprint", "wrist_ft_tool_link")
#: a 3-joint arm whose second axis is 3 mrad off parallel to the first (Hayati beta != 0),
#: then a prismatic joint
TILTED = robot_from_urdf(parse_urdf("""<robot name="t"><link name="l0"/><link name="l1"/>
  <link name="l2"/><link name="l3"/>
  <joint name="j1" type="revolute"><parent link="l0"/><child link="l1"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 0 1"/><limit lower="-2" upper="2"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.25 0.05 0.1" rpy="0 0.003 0"/><axis xyz="0 0 1"/><limit lower="-2" upper="2"/></joint>
  <joint name="j3" type="prismatic"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.2 0 0" rpy="0 1.5707963 0"/><axis xyz="0 0 1"/><limit lower="0" upper="0.2"/></joint>
</robot>""").chain())


def _table(robot, n, seed):
    rng = np.random.default_rng(seed)
    return PoseTable(config=[f"c{i}" for i in range(n)], seq=rng.permutation(n),
                     q_rad=robot.random_configurations(n, rng, margin=0.02),
                     load_kg=np.arange(n) % 3 * 1.0, time_s=np.arange(n) * 8.0,
                     extra={"T_c_0": np.broadcast_to(se3.make_T(None, [0, 0, 1500.0]),
                                                     (n, 4, 4)).copy()})


DATA = _table(TIAGO, 40, 1)


def _check_jacobian(model, data, seed=6):
    h = np.array([1e-4 if u.startswith("mm") else 1e-7 for u in model.param_units])
    p = np.random.default_rng(seed).normal(size=model.n_params) * h * 30
    J, Jfd = model.twist_jacobian(p, data), fd_pose_jacobian(model, p, data, h)
    err = np.abs(J - Jfd).max(axis=(0, 1)) / np.maximum(np.abs(Jfd).max(axis=(0, 1)), 1e-12)
    worst = int(np.argmax(err))
    assert err[worst] < 1e-5, f"{model.param_names[worst]}: relative error {err[worst]:.2e}"


def _instances(cls):
    cands = cls.candidates(TIAGO, DATA) or [cls()]
    # the prismatic torso (joint 1) when the effect has per-joint instances
    first = [c for c in cands if 1 in c.joints_of(TIAGO)] or cands
    return [first[0]]


CASES = [pytest.param(cls, id=name) for name, cls in available_effects().items()
         if name not in ("mdh", "chebyshev", "registration", "tool-points", "tool-body", "tool-frame")]


@pytest.mark.parametrize("cls", CASES)
def test_effect_on_the_prismatic_torso(cls):
    for e in _instances(cls):
        b = e.bind(TIAGO, DATA)
        model = Model(TIAGO, [Chebyshev(order=1), b] + ([] if b.name == "marker" else [Marker()]))
        model = model.bind(DATA)
        _check_jacobian(model, DATA)
        for info in model.params[model.slice_of(b.label)]:
            if ".j1." in info.name + "." and "rad" in info.unit and cls.name != "harmonic":
                pytest.fail(f"{info.name}: the torso is prismatic, its unit is {info.unit}")


def test_chebyshev_and_geometry_names_follow_the_joint_type():
    m = Model(TIAGO, [Chebyshev(order=1)], geometry=Geometry(full=True))
    assert "chebyshev.j1.z0_mm" in m.param_names and "chebyshev.j2.z0_rad" in m.param_names
    assert "mdh.j1.d_theta_rad" in m.param_names and "mdh.j2.d_d_mm" in m.param_names
    assert "mdh.j3.d_beta_rad" in m.param_names and "mdh.j3.d_b_mm" in m.param_names
    _check_jacobian(m, DATA)


def test_a_torso_offset_moves_the_tool_along_the_torso_axis():
    m = Model(TIAGO, [Chebyshev(order=0)])
    p = m.zeros()
    p[m.index("chebyshev.j1.z0_mm")] = 2.5
    d = m.predict(p, DATA)[:, :3, 3] - m.predict(m.zeros(), DATA)[:, :3, 3]
    np.testing.assert_allclose(d, np.broadcast_to([0, 0, 2.5], d.shape), atol=1e-9)


def test_hayati_columns_with_a_tilted_nominal_axis():
    assert abs(TILTED.beta_rad[1]) > 1e-3 or abs(TILTED.alpha_rad[1]) > 1e-3
    data = _table(TILTED, 25, 3)
    m = Model(TILTED, [Chebyshev(order=1)], geometry=Geometry(full=True))
    _check_jacobian(m, data)


def test_compliance_of_a_prismatic_joint_is_per_newton():
    from calib.effects import Compliance, gravity_torques

    m = Model(TIAGO, [Compliance(joints=1)])
    assert m.params[m.index("compliance.j1.mm_per_N")].unit == "mm/N"
    f = gravity_torques(TIAGO, DATA.q_rad, np.zeros(DATA.n), link_kg=1.0)[:, 0]
    # the torso lifts all 8 links of 1 kg (its own included): 8 g along its upward axis
    np.testing.assert_allclose(f, -8 * 9.80665, rtol=1e-12)
