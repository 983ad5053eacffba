"""A few rows whose sigma is a bound, not noise, do not raise the noise floor of all.

Data from elastocal/worlds/floor_world.py (own forward kinematics, noise 0.02 mm / 5e-5 rad
on every row); the table's sigma columns then state the true noise, except on three rows
of a hundred, which state 100 times it (a measuring side that could not pin them down).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from calib import calibrate, paper8_robot
from calib.lab.diagnose.crossval import linear_cv, make_folds
from calib.lab.diagnose.linalg import fit
from calib.lab.diagnose.noise import independent_noise, noise_rows, pooled_dof, sigma_table
from elastocal.worlds.floor_world import make_case


def _with_sigmas(poses, factor_rows=(), factor=100.0):
    """``poses`` with sigma columns at the world's noise, times ``factor`` on rows
    ``factor_rows``, and 2 dof each (a 3-frame spread)."""
    sp, sr = np.full(poses.n, 0.02), np.full(poses.n, 5e-5)
    sp[list(factor_rows)] *= factor
    sr[list(factor_rows)] *= factor
    return replace(poses, sigma_pos_mm=sp, sigma_rot_rad=sr, sigma_dof=np.full(poses.n, 2.0))


@pytest.fixture(scope="module")
def world():
    case = make_case(paper8_robot(), "none", seed=3, n=100)
    cal = calibrate(case.robot, case.poses, sigma_pos_mm=0.02, sigma_rot_rad=5e-5)
    return case, cal


def _floor_mm(cal, poses) -> float:
    model = cal.model.bind(poses)
    sigma = sigma_table(poses, 0.02, 5e-5)
    f = fit(model, poses, cal.params, sigma, max_iter=4)
    return linear_cv(f.J, f.r, sigma, make_folds(poses, 5, "configuration", 0)).floor_mm


def test_three_rows_with_a_hundredfold_sigma_leave_the_floor_alone(world):
    case, cal = world
    true = _floor_mm(cal, _with_sigmas(case.poses))
    bounded = _with_sigmas(case.poses, factor_rows=(7, 40, 81))
    # the old floor, the RMS of every row's sigma, is sqrt((97 + 3e4) / 100) ~ 17x the true
    # one; without those rows it is the true one up to their share of the fold estimates'
    # uncertainty (measured within 1 %; the margin is 10 %)
    assert abs(_floor_mm(cal, bounded) / true - 1.0) < 0.10
    noise = independent_noise(bounded)
    assert noise.source == "table"
    assert abs(noise.sigma_pos_mm / 0.02 - 1.0) < 1e-12
    # pooled dof of the 97 noise rows (2 each; Welch-Satterthwaite: 194); with the three
    # bounds in, the pool would have about 6
    assert noise.dof_pos == pytest.approx(194.0)
    assert pooled_dof(bounded.sigma_pos_mm**2, bounded.sigma_dof) < 10


def test_the_usual_sigmas_give_the_floor_of_every_row(world):
    """Per-row sigmas that vary by a factor of a few (vision's frame spread, mocap's
    plateaus): every row counts, and the floor is the RMS of all of them as before."""
    case, cal = world
    rng = np.random.default_rng(0)
    sp = 0.02 * rng.uniform(0.4, 3.0, case.poses.n)
    poses = replace(case.poses, sigma_pos_mm=sp, sigma_rot_rad=sp * 2.5e-3, sigma_dof=None)
    assert noise_rows(sp).all()
    model = cal.model.bind(poses)
    sigma = sigma_table(poses, 0.02, 5e-5)
    f = fit(model, poses, cal.params, sigma, max_iter=4)
    h = linear_cv(f.J, f.r, sigma, make_folds(poses, 5, "configuration", 0))
    assert h.floor_noise_mm == pytest.approx(np.sqrt(np.mean(3 * sp**2)), rel=1e-12)
    assert independent_noise(poses).sigma_pos_mm == pytest.approx(np.sqrt(np.mean(sp**2)), rel=1e-12)
