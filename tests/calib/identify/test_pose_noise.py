"""Correlated pose noise (calib/identify/pose_noise.py): the pivot model in the weighted
least squares, on a world of its own (elastocal/worlds/pivot_world.py: a camera whose board
readings turn about a point 450 mm ahead, truth known) and on the real UR10 session."""

import numpy as np
import pytest

from calib.calibration import build_model, calibrate
from calib.identify.pose_noise import CovarianceNoise, PivotNoise, estimate_pivot
from calib.identify.problem import Problem
from calib.utils import se3
from elastocal.worlds.pivot_world import make_world
from elastocal.worlds.ur10 import cross_validate, load


@pytest.fixture(scope="module")
def ur10():
    return load()


def _fit(robot, table, **kw):
    model = build_model(robot, None, chebyshev=False, geometry="registration", data=table)
    return calibrate(robot, table, model=model, reduce=True, loss="linear", **kw)


def _true_error_mm(cal, truth) -> float:
    e = se3.pose_error(cal.predict(truth.table), truth.T_true)
    return float(np.sqrt(np.mean(np.sum(e[:, :3] ** 2, axis=1))))


def test_pivot_recovered_and_weighting_lowers_the_error(ur10):
    """30 noisy postures per draw, 200 noiseless held-out ones. Measured (6 draws): the
    pivot within 48 mm of the true one (|c| = 451 mm), the pivot weighting's held-out error
    against the true poses 0.55x the independent weighting's on average."""
    robot, _ = ur10
    plain, pivot = [], []
    for seed in range(6):
        world = make_world(30, seed)
        truth = make_world(200, 100 + seed, noise=False)
        a = _fit(robot, world.table)
        b = _fit(robot, world.table, pose_pivot_mm="estimate")
        c = np.array(b.settings["pose_noise"]["model"]["pivot_mm"])
        assert np.linalg.norm(c - world.pivot_mm) < 70.0  # margin ~20 mm over the worst draw
        plain.append(_true_error_mm(a, truth))
        pivot.append(_true_error_mm(b, truth))
    assert np.mean(pivot) < 0.75 * np.mean(plain)  # measured 0.55 (margin 0.20)


def test_covariance_and_pivot_models_weigh_alike(ur10):
    """The full 6x6 covariance ``A diag(s^2) A^T`` of the pivot model (factored by Cholesky
    in CovarianceNoise) gives the pivot model's whitened cost; a zero pivot is the diagonal
    path."""
    robot, _ = ur10
    world = make_world(12, 1)
    model = build_model(robot, None, chebyshev=False, geometry="registration",
                        data=world.table).bind(world.table)
    p = model.zeros()
    noise = PivotNoise(world.pivot_mm, 0.3, 4e-3)
    A = np.eye(6)
    A[:3, 3:] = se3.hat(world.pivot_mm)
    S = A @ np.diag([0.09] * 3 + [1.6e-5] * 3) @ A.T
    cov = CovarianceNoise(np.tile(S, (12, 1, 1)))
    r_piv = Problem(model, world.table, pose_noise=noise).residual(p)
    r_cov = Problem(model, world.table, pose_noise=cov).residual(p)
    assert r_cov @ r_cov == pytest.approx(r_piv @ r_piv, rel=1e-9)
    r0 = Problem(model, world.table, 0.3, 4e-3, pose_noise=PivotNoise((0, 0, 0))).residual(p)
    np.testing.assert_allclose(r0, Problem(model, world.table, 0.3, 4e-3).residual(p))


def test_estimate_pivot_of_pure_turns():
    """Errors that are exact rotations about c give c back and nothing left at it."""
    rng = np.random.default_rng(0)
    w = rng.normal(0, 5e-3, (20, 3))
    c = np.array([10.0, -40.0, 430.0])
    est = estimate_pivot(np.column_stack([np.cross(c, w), w]))
    np.testing.assert_allclose(est["pivot_mm"], c, atol=1e-6)
    assert est["rms_pivot_mm"] < 1e-9 < est["rms_tool_mm"]


def test_ur10_cross_validation_with_the_pivot_noise(ur10):
    """Real UR10, 5 row folds (seed 0), the pivot estimated per training fold. Measured:
    registration 3.956 mm (plain weighting 4.125), full geometry 3.803 mm (4.152); the full
    geometry's held-out errors at their pivots 2.17 mm. Margins 0.04-0.05 mm."""
    robot, table = ur10
    reg = cross_validate(robot, table, "registration", at_pivot="noise")
    full = cross_validate(robot, table, "full", at_pivot="noise")
    assert reg["pos_mm"] < 4.00
    assert full["pos_mm"] < 3.85
    at = [full["errors"][i, :3] + np.cross(full["errors"][i, 3:], c)
          for i, c in _rows_with_pivots(table.n, full["pivots"])]
    assert np.sqrt(np.mean(np.sum(np.array(at) ** 2, axis=1))) < 2.25
    assert all(350 < np.linalg.norm(c) < 500 for c in full["pivots"])


def _rows_with_pivots(n, pivots):
    from elastocal.worlds.ur10 import fold_plan

    for test, c in zip(fold_plan(n, len(pivots)), pivots):
        for i in test:
            yield i, c


def test_finding_named_only_when_the_errors_turn_about_a_point(ur10):
    """The summary's finding: named for readings that turn about the board (450 mm ahead),
    not for independent rotation and position noise (a pivot at the camera itself).
    Measured (3 draws): turning, RMS at the pivot 0.13-0.31 of the one at the camera (the
    threshold is 0.8); independent, 0.96-1.00, with the pivot 0.8-2.8 standard errors away
    (threshold 3)."""
    from calib.identify.pose_noise import pivot_finding

    robot, _ = ur10
    for seed in range(3):
        turning = _fit(robot, make_world(30, seed).table).settings["pose_noise"]["finding"]
        plain = _fit(robot, make_world(30, seed, sigma_pos_mm=1.0, pivot_mm=(0, 0, 0)).table)
        found = plain.settings["pose_noise"]["finding"]
        assert pivot_finding({**turning, "pivot_mm": np.array(turning["pivot_mm"])})
        assert pivot_finding({**found, "pivot_mm": np.array(found["pivot_mm"])}) is None
