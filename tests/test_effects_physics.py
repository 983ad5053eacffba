"""The physics effects of issue 11 (gravity, load-friction, thermal) against independent code.

Gravity torques are checked against the backward static recursion of
elastocal/worlds/physics_world.py (written separately: its own chain, force and moment carried
from the flange to the base); the inertial shape columns the model lab fits with, the
shared-compliance and explicit-inertial variants against finite differences of the model's
prediction; specs with fitted inertials round-trip and calibrate.
"""

from __future__ import annotations

import numpy as np
import pytest

from calib import Model, PoseTable, calibrate, paper8_robot, paper12_robot
from calib.effects import Chebyshev, Gravity, LoadFriction, Thermal, parse_spec
from calib.effects.gravity import gravity_regressor, link_vectors_mm, regressor_torques
from calib.effects.gravity import static_torques as calib_static_torques
from calib.effects.thermal import link_lengths
from calib.utils import se3
from elastocal.worlds.physics_world import Arm, Inertials, static_torques
from synthetic_images.truth import random_truth


def _nominal_arm(robot) -> Arm:
    T = np.asarray(robot.T_K_tool)
    return Arm(robot.alpha_rad, robot.a_mm, robot.theta_rad, robot.d_mm, T[:3, :3], T[:3, 3])


def _inertials(robot, rng) -> Inertials:
    return Inertials(rng.uniform(0.5, 3.0, robot.k), rng.normal(0.0, 60.0, (robot.k, 3)),
                     rng.normal(0.0, 30.0, 3))


@pytest.mark.parametrize("make_robot", [paper8_robot, paper12_robot])
def test_gravity_torques_match_an_independent_static_recursion(make_robot):
    robot = make_robot()
    rng = np.random.default_rng(4)
    inert = _inertials(robot, rng)
    q = robot.random_configurations(40, rng)
    load = rng.uniform(0.0, 3.0, 40)
    theirs = static_torques(_nominal_arm(robot), inert, q, np.zeros_like(q), load)
    # physics_world uses g = 9.81 m/s^2, calib 9.80665 (standard gravity): scale it out.
    # Both sum the same physics in double precision: agreement to rounding (~1e-13 of the
    # largest torque); a wrong lever (frame i vs i+1) or sign is off by tens of percent.
    # calib has two routes, the regressor the lab fits inertials with and the direct sums
    # of the effects: both are checked.
    for ours in (regressor_torques(gravity_regressor(robot, q, load), inert.mass_kg, inert.com_mm,
                                   inert.payload_com_mm),
                 calib_static_torques(robot, q, load, inert.mass_kg, inert.com_mm, inert.payload_com_mm)):
        np.testing.assert_allclose(ours, theirs * 9.80665 / 9.81, atol=1e-10 * np.abs(theirs).max())


def _potential_torques(robot, q, load, mass, com, payload_com, h=1e-6):
    """Generalised gravity forces by virtual work: ``tau_j = d/dq_j sum_i m_i g . c_i(q)``
    (the potential energy's slope, N*m per rad or N per mm), by central differences of the
    centres of mass placed with the forward kinematics -- no torque formula involved."""
    from calib.robot.kinematics import frames_of

    g = np.array([0.0, 0.0, -9.80665])

    def work(qq):
        F = frames_of(robot, qq)
        c = F[:, 1:, :3, 3] + np.einsum("nkab,kb->nka", F[:, 1:, :3, :3], com)
        T = F[:, -1] @ robot.T_K_tool
        pay = T[:, :3, 3] + T[:, :3, :3] @ payload_com
        return (np.einsum("nka,a,k->n", c, g, mass) + load * (pay @ g)) / 1000.0  # J per mm -> N*m

    tau = np.empty_like(q)
    prismatic = robot.prismatic
    for j in range(robot.k):
        # the work is linear in a prismatic joint's travel: a 1 mm step is exact there and
        # keeps the rounding small; J per rad is N*m, J per mm is 1000 N
        step = 1.0 if prismatic[j] else h
        d = np.zeros_like(q)
        d[:, j] = step
        tau[:, j] = (work(q + d) - work(q - d)) / (2 * step) * (1000.0 if prismatic[j] else 1.0)
    return tau


def test_gravity_torques_are_the_slope_of_the_potential_energy():
    robot = paper12_robot()
    rng = np.random.default_rng(6)
    inert = _inertials(robot, rng)
    q = robot.random_configurations(20, rng)
    load = rng.uniform(0.0, 3.0, 20)
    g = Gravity(link_kg=tuple(inert.mass_kg), com_mm=tuple(inert.com_mm.ravel()),
                payload_com_mm=tuple(inert.payload_com_mm))
    data = PoseTable(config=[f"c{i}" for i in range(20)], seq=np.arange(20), q_rad=q, load_kg=load)
    ours = g.joint_torques(robot, data)
    # central differences with a step of 1e-6 rad: truncation ~1e-12, rounding of the work
    # (~1e2 N*m*rad) ~1e-14 / 1e-6 ~ 1e-8 N*m; the torques are up to ~1e2 N*m
    np.testing.assert_allclose(ours, _potential_torques(robot, q, load, inert.mass_kg, inert.com_mm,
                                                        inert.payload_com_mm), atol=1e-6)


def test_gravity_on_a_urdf_robot_uses_its_inertials_and_loads_a_prismatic_torso():
    """With URDF inertials (TIAGo's arm, its torso prismatic): the robot's masses and centres,
    the torso bearing the weight of everything above it, every joint's torque the slope of
    the potential energy."""
    from pathlib import Path

    from calib.robot.urdf_convert import load_robot_description

    robot = load_robot_description(
        Path(__file__).parent / "data" / "tiago" / "tiago_arm.urdf", "base_footprint", "wrist_ft_tool_link")
    g = Gravity()
    m, com = g.inertials(robot)
    np.testing.assert_array_equal(m, robot.link_mass_kg)
    np.testing.assert_array_equal(com, robot.link_com_mm)
    data = _table(robot, n=20, seed=2)
    tau = g.joint_torques(robot, data)
    np.testing.assert_allclose(tau[:, 0], -(m.sum() + data.load_kg) * 9.80665, rtol=1e-12)
    np.testing.assert_allclose(tau, _potential_torques(robot, data.q_rad, data.load_kg, m, com, np.zeros(3)),
                               atol=1e-6)
    assert "gravity.j1.mm_per_N" in Model(robot, [g]).param_names


def test_default_inertials_put_one_kg_on_each_link_midpoint():
    robot = paper8_robot()
    m, com = Gravity().inertials(robot)
    np.testing.assert_array_equal(m, np.ones(robot.k))
    np.testing.assert_allclose(com, 0.5 * link_vectors_mm(robot))
    # the paper's 8-joint arm: links of 110 mm along x of every other joint frame
    assert np.allclose(np.linalg.norm(link_vectors_mm(robot), axis=1)[[1, 3, 5]], 110.0)


def _table(robot, n=40, seed=1):
    rng = np.random.default_rng(seed)
    return PoseTable(config=[f"c{i}" for i in range(n)], seq=rng.permutation(n),
                     q_rad=robot.random_configurations(n, rng, margin=0.02),
                     load_kg=np.arange(n) % 3 * 1.0, time_s=np.arange(n) * 8.0)


def _fd_twists(model, p, data, i, h):
    T = model.predict(p, data)
    d = np.zeros_like(p)
    d[i] = h
    return (se3.pose_error(T, model.predict(p + d, data))
            - se3.pose_error(T, model.predict(p - d, data))) / (2 * h)


FITTED = ("gravity:link_kg=1.2+0.8+2.0+1.5+1.1+0.9+0.7+0.4:com_mm=" + "+".join(
    f"{v:.1f}" for v in np.random.default_rng(2).normal(0, 40, 24)) + ":payload_com_mm=5.0+-3.0+40.0")


@pytest.mark.parametrize("spec", [FITTED, "gravity:shared=true", "load-friction:joints=4:" + FITTED[8:]])
def test_jacobian_of_fitted_and_shared_variants(spec):
    robot = paper8_robot()
    data = _table(robot)
    e = parse_spec(spec).bind(robot, data)
    assert parse_spec(e.spec()) == e
    model = Model(robot, [Chebyshev(order=1), e])
    rng = np.random.default_rng(3)
    p = rng.normal(0.0, 1e-4, model.n_params)  # rad per N*m: a sag of ~1 mrad at 10 N*m
    J = model.twist_jacobian(p, data)
    for name in [n for n in model.param_names if n.startswith(e.name + ".")]:
        i = model.index(name)
        fd = _fd_twists(model, p, data, i, 1e-6)
        # central differences with a step 1e-6 rad/(N*m) (1 % of the values): measured
        # <= 2.3e-8 relative, bound 40x above; a column at the wrong torque is off by order one
        assert np.abs(J[:, :, i] - fd).max() < 1e-6 * np.abs(fd).max(), name


def test_inertial_shape_columns_are_the_derivative_of_the_sag():
    """What the lab's shape fit moves: d(pose)/d(inertials) at given compliances, against
    finite differences of the pose with the masses, first moments and payload centre moved
    (built as explicit gravity terms, no rounding)."""
    robot = paper8_robot()
    data = _table(robot)
    g = Gravity().bind(robot, data)
    m, com = g.inertials(robot)
    h = m[:, None] * com
    k, js = robot.k, g.joints_of(robot)
    c = np.random.default_rng(5).uniform(2e-5, 8e-5, len(js))

    def term(dm=0.0, dh=0.0, dpay=0.0):
        mm, hh = m + dm, h + dh
        return Gravity(joints=tuple(js), link_kg=tuple(mm), com_mm=tuple((hh / mm[:, None]).ravel()),
                       payload_com_mm=tuple(np.zeros(3) + dpay))

    def predict(e):
        model = Model(robot, [e])
        p = model.zeros()
        p[model.slice_of("gravity")] = c
        return model.predict(p, data)

    from calib.robot.kinematics import frames_of, mdh_twist_jacobian

    base = Model(robot, [g])
    p = base.zeros()
    p[base.slice_of("gravity")] = c
    frames = frames_of(robot, data.q_rad, base.mdh_offsets(p, data))
    J_mdh = mdh_twist_jacobian(frames, frames[:, -1] @ robot.T_K_tool)
    S = g.shape_columns(robot, c)
    cols = S.pose_jacobian(robot, data, np.zeros(len(S.parameters(robot))), J_mdh)
    T0 = predict(g)
    eps = 1e-4
    for i in (1, 4, 7, k + 4, k + 11, 4 * k, 4 * k + 2):  # masses, first moments, payload centre
        d = np.zeros(4 * k + 3)
        d[i] = eps
        parts = lambda x: (x[:k], x[k:4 * k].reshape(k, 3), x[4 * k:])  # noqa: E731
        fd = (se3.pose_error(T0, predict(term(*parts(d))))
              - se3.pose_error(T0, predict(term(*parts(-d))))) / (2 * eps)
        # the columns are the first-order change at the deflected pose; differences of a
        # smooth map with a step 1e-4: measured <= 4.2e-6 relative, bound 12x above; a
        # column of the wrong link or frame is off by order one
        assert np.abs(cols[:, :, i] - fd).max() <= 5e-5 * np.abs(fd).max(), i


def test_gravity_skips_joints_without_torque_and_names_units():
    robot = paper8_robot()  # joint 1 turns about the vertical: gravity gives it no torque
    g = Gravity()
    assert 1 not in g.joints_of(robot)
    names = [p.name for p in g.parameters(robot)]
    assert names == [f"j{j}.rad_per_Nm" for j in g.joints_of(robot)]
    assert [p.name for p in Gravity(shared=True).parameters(robot)] == ["rad_per_Nm"]
    with pytest.raises(ValueError, match="com_mm must have 24"):
        Gravity(com_mm=(1.0, 2.0)).parameters(robot)


def test_thermal_grows_the_link_length_in_mm():
    robot = paper8_robot()
    L, ua, ud = link_lengths(robot)
    assert Thermal().joints_of(robot) == [j + 1 for j in range(robot.k) if L[j] >= 1.0]
    data = _table(robot)
    th = Thermal(joints=3, order=1).bind(robot, data)
    off = th.mdh_offsets(robot, data, np.array([0.05]))
    tau = th.tau(data)
    np.testing.assert_allclose(off[:, 2, 1], 0.05 * tau * ua[2])  # a_3 grows, 0.05 mm at the end
    assert np.all(off[:, np.arange(robot.k) != 2] == 0)
    with pytest.raises(ValueError, match="no link length"):
        Thermal(joints=2).parameters(robot)


def test_load_friction_lag_grows_with_the_torque():
    robot = paper8_robot()
    data = _table(robot)
    lf = LoadFriction(joints=4).bind(robot, data)
    off = lf.mdh_offsets(robot, data, np.array([1e-4, 2e-5]))[:, 3, 2]
    tau = np.abs(lf.joint_torques(robot, data)[:, 3])
    s = data.approach_direction()[:, 3]
    np.testing.assert_allclose(off, s * (1e-4 + 2e-5 * tau))
    assert lf.restrict(robot, ["j4.rad_per_Nm"]).coulomb is False


def test_fitted_gravity_spec_calibrates():
    """A spec with fitted inertials, as the lab writes it, runs in calibrate and model.json."""
    robot = paper8_robot()
    truth = random_truth(robot, np.random.default_rng(3))
    data = _table(robot, n=60)
    poses = truth.pose_table(data, 0.01, 2e-5, np.random.default_rng(4))
    cal = calibrate(robot, poses, effects=FITTED, order=1)
    assert any(n.startswith("gravity.j2.") for n in cal.param_names)
    assert cal.model.effects[-1] == parse_spec(FITTED)
