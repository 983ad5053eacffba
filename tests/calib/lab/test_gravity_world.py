"""Gravity with physical inertials (issue 18, item 2) on the second gravity world
(elastocal/worlds/gravity_world.py: its own chain and torque code).

Figures these thresholds stand near (python benchmarks/bench_gravity_world.py): final
held-out / true floor 0.97 (8 joints, seed 0), 0.98 (12 joints, seed 0), 1.25 (TALOS,
seed 0); every fitted inertial inside its prior's bounds.
"""

from __future__ import annotations

import numpy as np
import pytest

from calib.effects.gravity import Gravity, inertial_prior, static_torques
from calib.lab.loop import run_lab
from elastocal.worlds.gravity_world import TALOS_URDF, UrdfArm, point_mass_case, talos_case


def test_world_torques_agree_with_calib_on_the_talos_urdf():
    """Two independent codes (the world's URDF chain with transposed point Jacobians, and
    calib's MDH conversion with its lumped inertials and regressor sums) give the same
    gravity torques: each checks the other. Agreement to 1e-6 N*m of torques up to 60 N*m."""
    case = talos_case(0, n=6)
    arm = UrdfArm(TALOS_URDF, "base_link", "arm_left_7_link")
    q = case.poses.q_rad
    mine = arm.torques(q, {}, {})
    r = case.robot
    theirs = static_torques(r, q, np.zeros(q.shape[0]), r.link_mass_kg, r.link_com_mm)
    assert np.abs(mine).max() > 10.0  # torso_2 carries the upper body
    np.testing.assert_allclose(mine, theirs, atol=1e-6)


def test_shape_steps_stay_physical():
    """However far a Gauss-Newton step throws them, the masses stay within the stated factor
    of the description's and every centre of mass within its link's ball (the 474 kg link
    with its centre 403 m away of the issue cannot be written)."""
    case = talos_case(0, n=6)
    robot, g = case.robot, Gravity()
    k = robot.k
    rng = np.random.default_rng(0)
    prior = inertial_prior(g, robot)
    for scale in (1e2, 1e5, 1e8):
        delta = rng.normal(0.0, scale, 4 * k + 3)
        g2 = g.shape_step(robot, delta)
        m, com = g2.inertials(robot)
        assert np.all(m >= prior.mass_lo - 1e-3) and np.all(m <= prior.mass_hi + 1e-3)
        assert np.all(m <= 2.0 * robot.link_mass_kg + 1e-3)
        far = np.linalg.norm(com - prior.middle_mm, axis=1)
        assert np.all(far <= prior.radius_mm + 0.1)
        assert np.linalg.norm(g2.payload_com_mm) <= 200.0 + 0.1


def test_prior_rows_pull_towards_the_description():
    """The MAP rows are zero at the prior; from centres moved 50 mm their solution returns
    them exactly (they are linear in the first moments at a fixed mass), and from masses
    doubled it moves them closer in ln m (one Gauss-Newton step on ln m: to 0.61 m0)."""
    case = talos_case(0, n=6)
    robot, g = case.robot, Gravity()
    prior = inertial_prior(g, robot)
    m0, c0, k = prior.mass_kg, prior.com_mm, robot.k
    P, t = prior.rows(m0, c0, np.zeros(3))
    assert np.allclose(t, 0.0)
    c1 = c0 + 50.0
    x = np.linalg.lstsq(*prior.rows(m0, c1, np.zeros(3)), rcond=None)[0]
    assert np.allclose(x[:k], 0.0, atol=1e-9)
    np.testing.assert_allclose(c1 + x[k:4 * k].reshape(k, 3) / m0[:, None], c0, atol=1e-6)
    m1 = 2.0 * m0
    x = np.linalg.lstsq(*prior.rows(m1, c0, np.zeros(3)), rcond=None)[0]
    m2 = m1 + x[:k]
    assert np.all(np.abs(np.log(m2 / m0)) < 0.75 * np.log(2.0))  # 0.49 of ln 2 left (overshoots to 0.61 m0)


def _lab(case, chebyshev=True, max_steps=2):
    return run_lab(case.robot, case.poses, sigma_pos_mm=case.sigma_pos_mm, sigma_rot_rad=case.sigma_rot_rad,
                   max_steps=max_steps, chebyshev=chebyshev)


@pytest.mark.slow
@pytest.mark.parametrize("seed,drift_mm,sag_mm,bound", [(0, 0.0, 1.0, 1.15), (1, 0.0, 0.3, 1.25)])
def test_point_mass_world_reaches_the_floor_with_physical_inertials(seed, drift_mm, sag_mm, bound):
    """8 joints: measured 0.97 (1 mm sag) and 1.07 (0.3 mm sag); about 15 % margin. The
    12-joint arm (0.98-1.22) and the drifting zero (0.99-1.05) are held by
    benchmarks/bench_gravity_world.py: a case there takes longer than a test may (26-91 s)."""
    case = point_mass_case(8, seed, sag_mm=sag_mm, drift_mm=drift_mm)
    lab = _lab(case, max_steps=3 if drift_mm else 2)
    first, last = lab.steps[0], lab.steps[-1]
    assert first.heldout_rms_mm / first.noise_floor_mm > 2.0  # the sag is plain to see (3.9, 13.7)
    assert last.heldout_rms_mm / last.noise_floor_mm <= bound
    g = [e for e in lab.final.model.effects if e.name == "gravity"]
    assert g, lab.added
    m, com = g[0].inertials(case.robot)
    assert inertial_prior(g[0], case.robot).inside(m, com, g[0].payload_com_mm)
    assert np.all(np.linalg.norm(com, axis=1) < 300.0)  # the paper arms' links are 110 mm
    if drift_mm:
        assert "drift" in [a.split(":")[0] for a in lab.added], lab.added


@pytest.mark.slow
def test_talos_names_gravity_with_urdf_inertials_and_reaches_the_floor():
    """TALOS, 56 postures, soft torso, 0.3 mm mocap noise: gravity named, inertials inside
    their priors, the end within 1.3x the floor (measured 1.25; the issue's bound), and the
    report gives the torso compliance by joint name with its sigma."""
    case = talos_case(0)
    lab = _lab(case, chebyshev=False)
    last = lab.steps[-1]
    assert last.heldout_rms_mm / last.noise_floor_mm <= 1.3
    g = [e for e in lab.final.model.effects if e.name == "gravity"]
    assert g, lab.added
    m, com = g[0].inertials(case.robot)
    assert inertial_prior(g[0], case.robot).inside(m, com, g[0].payload_com_mm)
    text = lab.steps[0].verdict  # the first diagnosis suggests gravity
    assert "torso_2 yields" in text and "+/-" in text, text
    planted = case.compliance_rad_per_Nm[1] * 1e3
    got = float(text.split("torso_2 yields ")[1].split(" mrad")[0])
    assert abs(got - planted) < 0.3 * planted  # 0.172 vs 0.2 planted (inertials off by up to 20 %)


def test_describe_uses_joint_names_and_flags_negative_compliance():
    case = talos_case(0, n=6)
    g = Gravity()
    text = g.describe(case.robot, {"gravity.j2.rad_per_Nm": 4e-4, "gravity.j9.rad_per_Nm": -1e-3},
                      {"gravity.j2.rad_per_Nm": 2e-5, "gravity.j9.rad_per_Nm": 1e-4})
    assert "torso_2 yields 0.4 mrad +/- 0.02 mrad per N*m" in text
    # a negative compliance (only an older fit gives one: fits now hold it at 0) is never
    # printed as a value: the bound is, flagged as the data's non-physical preference
    assert "arm_left_7: compliance at 0 (bound)" in text and "not physical" in text
    assert "-1 mrad" not in text
