"""Sign-constrained parameters (issue 18, item 2): a compliance the data would make negative
is held at its bound 0, reported as such, and changes nothing where no bound is active.

The active-set rule is checked against SciPy's bounded least squares on linear problems;
the identification on elastocal/worlds/gravity_world.py (its own chain and statics: point
masses at the MDH frame origins, every joint yielding under its gravity torque), with one
joint rigid in the truth so that the noise alone decides the sign of its estimate.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from calib import calibrate
from calib.calibration import build_model
from calib.effects import Gravity
from calib.identify import Problem, get_method
from calib.identify.bounds import active_set, profiled, solve_bounded
from calib.lab.diagnose.scoring import bounded_coefficients
from elastocal.worlds.gravity_world import point_mass_case


def _linear_case(seed):
    """A random least-squares problem ``A x ~= b`` (60 x 6, correlated columns), its
    first three coefficients bounded below by 0 and true values near 0."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(60, 6)) @ (np.eye(6) + 0.5 * rng.normal(size=(6, 6)))
    x_true = np.concatenate([rng.uniform(-0.3, 0.3, 3), rng.normal(size=3)])
    b = A @ x_true + rng.normal(size=60)
    lower = np.array([0.0, 0.0, 0.0, -np.inf, -np.inf, -np.inf])
    return A, b, lower


def _exact_fit(A, b):
    def fit(x, held):
        out = x.copy()
        free = ~held
        out[free] = np.linalg.lstsq(A[:, free], b - A[:, held] @ x[held], rcond=None)[0]
        return out
    return fit


@pytest.mark.parametrize("seed", range(12))
def test_active_set_is_the_bounded_least_squares_optimum(seed):
    """The rule (fit, hold what falls below, release on the KKT test) ends at the optimum
    SciPy's bounded solver (BVLS) finds, on problems where the free fit breaks bounds."""
    A, b, lower = _linear_case(seed)
    x, held, rounds = active_set(_exact_fit(A, b), np.zeros(6), lower,
                                 lambda x, h: profiled(A.T @ A, A.T @ (b - A @ x), h)[0])
    ref = lsq_linear(A, b, bounds=(lower, np.inf), method="bvls", tol=1e-14).x
    # both solve the same convex problem; the optimum is unique (A has full rank): agreement
    # to rounding (1e-9 of values of order 1)
    np.testing.assert_allclose(x, ref, atol=1e-9)
    assert np.all(x[:3] >= 0.0)
    assert np.array_equal(held, (ref[:3] <= 1e-12).tolist() + [False] * 3)
    assert rounds <= 8
    # the lab's version (truncated solves on projected columns) gives the same
    np.testing.assert_allclose(bounded_coefficients(A, b, lower, np.linalg.lstsq(A, b, rcond=None)[0]),
                               ref, atol=1e-9)


def test_the_linear_cases_exercise_holding_and_releasing():
    """The seeds above include free fits that break a bound, and optima where a parameter
    the free fit put below its bound ends above it (held first, then released)."""
    broke, released = 0, 0
    for seed in range(12):
        A, b, lower = _linear_case(seed)
        free = np.linalg.lstsq(A, b, rcond=None)[0]
        ref = lsq_linear(A, b, bounds=(lower, np.inf), method="bvls", tol=1e-14).x
        broke += bool(np.any(free[:3] < 0))
        released += bool(np.any((free[:3] < 0) & (ref[:3] > 1e-9)))
    assert broke >= 6 and released >= 1


def _gravity_model(case):
    """Full geometry and the gravity term with the world's true inertials (0.25 kg at
    every joint's frame origin), so that only the compliances and the geometry are fitted."""
    robot = case.robot
    g = Gravity(link_kg=0.25, com_mm=(0.0,) * (3 * robot.k))
    return build_model(robot, [g], chebyshev=False, geometry="full", data=case.poses)


def _fits(case):
    """(calibration, free fit, its 1-sigma) on ``case``: ``calibrate`` (bounds honoured),
    and the unconstrained default method on the same reduced model (the old behaviour)."""
    cal = calibrate(case.robot, case.poses, model=_gravity_model(case), reduce=True,
                    sigma_pos_mm=case.sigma_pos_mm, sigma_rot_rad=case.sigma_rot_rad)
    problem = Problem(cal.model, case.poses, case.sigma_pos_mm, case.sigma_rot_rad)
    free = get_method("default")(problem, cal.model.zeros())
    return cal, free, problem


RIGID = dict(seed=2, n=80, sag_mm=0.5, rigid_joints=(5,))


def test_a_rigid_joint_that_noise_makes_negative_is_held_at_zero():
    """Joint 5 has no compliance in the truth; the free fit puts it 1.7 sigma below zero
    (what the old code returned). The fit holds it at 0, says so, and the other parameters
    stay within their sigmas of the free fit and of the truth."""
    case = point_mass_case(8, **RIGID)
    cal, free, _ = _fits(case)
    names = cal.model.param_names
    i5 = names.index("gravity.j5.rad_per_Nm")
    std = cal.identifiability.std
    assert free.params[i5] < -1.0 * std[i5]  # the premise: the old code reports it negative
    assert cal.params[i5] == 0.0
    held = cal.at_bound()
    assert [b.name for b in held] == ["gravity.j5.rad_per_Nm"]
    assert held[0].preferred < 0.0 < held[0].upper_95
    # the preferred value is the free fit's (linearised at the held fit)
    assert abs(held[0].preferred - free.params[i5]) < 0.01 * std[i5]  # measured 2e-5 sigma
    assert "gravity.j5.rad_per_Nm held at 0" in cal.bound_lines()[0]
    entry = cal.to_dict()["parameters"][i5]
    assert entry["at_bound"] and entry["std_is"].startswith("not a normal sigma")
    # holding one parameter 1.7 sigma from its free value moves a parameter correlated
    # with it by at most 1.7 of its own sigmas (|correlation| <= 1); measured 1.2
    shift = np.abs(cal.params - free.params) / std
    shift[i5] = 0.0
    assert shift.max() < 1.7
    # the other compliances: within 3 sigma of the truth (measured at most 1.0 sigma)
    for j in (2, 3, 4, 6):
        i = names.index(f"gravity.j{j}.rad_per_Nm")
        assert abs(cal.params[i] - case.compliance_rad_per_Nm[j - 1]) < 3.0 * std[i]


def test_true_positive_compliances_fit_exactly_as_without_bounds():
    """No bound active: the bounded fit is the free fit itself, to the bit, and nothing is
    reported at a bound."""
    case = point_mass_case(8, seed=0, n=80, sag_mm=0.5)
    cal, free, problem = _fits(case)
    assert cal.at_bound() == [] and cal.to_dict()["at_bound"] == []
    solve = get_method("default")
    bounded = solve_bounded(problem, solve, cal.model.zeros(), cal.model.lower_bounds())
    assert np.array_equal(bounded.params, free.params)
    assert bounded.extra["bounds"] == {"rounds": 1, "held": []}
    sl = cal.model.slice_of("gravity")
    assert np.all(cal.params[sl] > 0)


def test_a_start_below_the_bound_is_released_when_the_data_want_it_up():
    """A warm start with every compliance negative starts them held at 0; the KKT test
    releases them one by one, and the fit ends where the free fit does (all positive)."""
    case = point_mass_case(8, seed=0, n=80, sag_mm=0.5)
    cal, free, problem = _fits(case)
    sl = cal.model.slice_of("gravity")
    x0 = cal.model.zeros()
    x0[sl] = -1e-4
    res = solve_bounded(problem, get_method("default"), x0, cal.model.lower_bounds())
    assert res.extra["bounds"]["held"] == []
    assert res.extra["bounds"]["rounds"] > 2  # held, then released
    # the same optimum as the free fit, to its convergence (1e-3 sigma)
    assert np.all(np.abs(res.params - free.params) < 1e-3 * cal.identifiability.std)
