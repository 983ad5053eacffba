"""The significance test for pose errors that turn about a pivot
(calib/identify/pivot_test.py): silent on worlds without a turn (independent, anisotropic
noise; robot structure the fit absorbs), firing on a planted turn of the UR10's size, and
on the real UR10 session's full-geometry residuals. The worlds are
elastocal/worlds/pivot_world.py (own forward kinematics; truth kept apart)."""

import numpy as np
import pytest

from calib.identify.pivot_test import explained_share, pivot_test
from elastocal.worlds.pivot_world import make_independent_world, make_world
from elastocal.worlds.ur10 import fit, load

DRAWS = 1000


@pytest.fixture(scope="module")
def ur10():
    return load()


def test_silent_without_a_turn(ur10):
    """30 draws of 23 postures, full geometry (30 parameters) fitted, independent noise
    (1, 1, 3 mm; 4, 4, 1 mrad along / about the camera axes), half of them with 3 mrad joint
    offsets in the true robot. Measured: fired 0 of 30 (0 of 100 per setting over more
    seeds, 0 of 300 with isotropic noise); the p-values spread as a proper test's do (mean
    0.45 here, smallest 0.04; over 100 seeds 10 % below 0.05, 26 % below 0.2)."""
    robot, _ = ur10
    p = []
    for seed in range(30):
        off = 3e-3 * np.array([1, -1, 1, 0.5, -1, 1]) if seed % 2 else None
        w = make_independent_world(23, seed, joint_offsets_rad=off)
        r = pivot_test(fit(robot, w.table, "full"), w.table, n_draws=DRAWS)
        p.append(r["p_value"])
        assert not r["significant"], f"seed {seed}: p {r['p_value']:.1e}"
    assert 0.33 < np.mean(p) < 0.67  # uniform: 0.50 +/- 0.05; the test is not silent by construction


def test_fires_on_a_planted_turn(ur10):
    """20 draws of 23 postures whose readings turn about (20, -30, 450) mm by 3.4 mrad per
    axis (the UR10's size) with 1 mm at the point. Measured: fired 19 of 20 (99 of 100 over
    100 seeds with 2000 draws); the noise-corrected turn 1.00x the true one on average
    (0.81-1.17), but the full geometry pulls the point 40-220 mm towards the camera, so the
    turn's held-out cost comes out 0.80x the true 2.17 mm: an underestimate."""
    robot, _ = ur10
    fired, ratio, cost = 0, [], []
    for seed in range(20):
        w = make_world(23, seed, sigma_turn_rad=3.4e-3, sigma_pos_mm=1.0)
        r = pivot_test(fit(robot, w.table, "full"), w.table, n_draws=DRAWS)
        fired += r["significant"]
        ratio.append(r["sigma_turn_noise_rad"] / 3.4e-3)
        cost.append(r["turn_mm"] / (np.sqrt(2) * 3.4e-3 * np.linalg.norm(w.pivot_mm)))
        assert np.linalg.norm(np.array(r["pivot_mm"]) - w.pivot_mm) < 260  # worst 219 mm
    assert fired >= 18  # measured 19
    assert 0.9 < np.mean(ratio) < 1.1  # measured 1.00
    assert 0.7 < np.mean(cost) < 0.9  # measured 0.80


def test_explained_share_of_pure_turns_and_of_none():
    """Exact turns about c are fully explained; position errors independent of the
    rotations are explained only by chance (3 of 3m degrees of freedom)."""
    rng = np.random.default_rng(1)
    w = rng.normal(0, 4e-3, (200, 3))
    turns = np.column_stack([np.cross([10.0, -40.0, 430.0], w), w])
    assert explained_share(turns[None])[0] == pytest.approx(1.0, abs=1e-9)
    plain = np.column_stack([rng.normal(0, 1.0, (200, 3)), w])
    assert explained_share(plain[None])[0] < 3 * 3 / 600  # expected 3 / 600


def test_ur10_full_geometry_residuals_turn(ur10):
    """The real session's full-geometry fit: measured share 0.66 of the position errors'
    squares (chance at p 0.01: 0.17), no draw of 4000 as high, the point 431 +/- 38 mm
    ahead, the turn alone 2.28 mm per held-out camera position (margins ~10 %)."""
    robot, table = ur10
    r = pivot_test(fit(robot, table, "full"), table)
    assert r["significant"] and r["p_value"] <= 1 / 4001 + 1e-12
    assert r["share"] > 0.55 and r["null_share_p99"] < 0.3
    assert 380 < r["distance_mm"] < 480 and r["pivot_mm"][2] > 0.9 * r["distance_mm"]
    assert 2.0 < r["turn_mm"] < 2.6
