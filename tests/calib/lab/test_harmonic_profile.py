"""The harmonic number from the profile of the cost (issue 18, item 4): the vectorised
profile is the score test's sum of squares at every grid value, and on the issue's case
(2 cycles per revolution on joint 3 of the 8-joint +/-60 deg arm, 200 configurations,
noise 0.02 mm / 5e-5 rad, signature 1 mm as benchmarks/bench_misfit.py plants it) the
number is within 0.05 cycles/rev, with an honest uncertainty, with and without given sigmas."""

from __future__ import annotations

import numpy as np
import pytest

from calib import calibrate
from calib.effects import Harmonic
from calib.lab.diagnose import diagnose
from calib.lab.diagnose.candidates import make_candidate
from calib.lab.diagnose.harmonic import harmonic_profile
from calib.lab.diagnose.linalg import fit
from calib.lab.diagnose.noise import sigma_table
from calib.lab.diagnose.scoring import Scorer
from synthetic_images.planted import planted_dataset

SIG = {"sigma_pos_mm": 0.02, "sigma_rot_rad": 5e-5}


def test_profile_is_the_score_test_at_every_grid_value():
    """The profile's sum of squares equals the score test's of the candidate Harmonic at
    each number (low and high numbers, off-grid values; relative 1e-6: the two differ
    only by rounding along two eigen-decompositions), and the 95 % profile interval holds
    the planted number (2 cycles/rev)."""
    ds = planted_dataset("harmonic", k=8, joints=3, n=80, seed=4, signature_mm=0.5, harmonic=2.0)
    cal = calibrate(ds.robot, ds.poses, **SIG)
    model = cal.model.bind(ds.poses)
    scorer = Scorer(fit(model, ds.poses, cal.params, sigma_table(ds.poses, **SIG), max_iter=2))
    hs = np.array([0.37, 1.0, 2.0, 2.13, 5.5, 17.25, 31.0])
    cands = [make_candidate(model, ds.poses, Harmonic(joints=3, harmonics=float(h))) for h in hs]
    ref = np.array([s.ss for s, _ in scorer.score(cands)])
    prof = harmonic_profile(scorer, model, ds.poses, 3, known=True, grid=hs)
    assert np.allclose(prof.ss, ref, rtol=1e-6, atol=1e-9)  # two eigen-paths: not bit-equal
    full = harmonic_profile(scorer, model, ds.poses, 3, known=True)
    assert full.interval[0] <= 2.0 <= full.interval[1]  # the planted number is inside its 95 % interval


@pytest.mark.slow
@pytest.mark.parametrize("given", [False, True], ids=["residual noise", "sigmas given"])
def test_issue_case_number_within_0p05_with_an_honest_uncertainty(given):
    """Issue 18 item 4's case. Measured: 2.013 +/- 0.136, 95 % interval 1.73-2.25, 1.011x
    the floor (residual noise); 2.007 +/- 0.129, 1.73-2.24, 0.992x (sigmas given). The old
    grid hill-climb gave 2.125 +/- 0.47 (range 0.75-2.75) without sigmas: the standard error
    and the range came from a noise estimated with the harmonic still missing (3.9x too
    large). Margins: 0.017 cycles/rev on the number (threshold 0.03, the issue's 0.05),
    0.06 on the standard error, 0.03 on the floor ratio."""
    ds = planted_dataset("harmonic", k=8, joints=3, seed=0, signature_mm=1.0, harmonic=2.0)
    sig = SIG if given else {}
    d = diagnose(calibrate(ds.robot, ds.poses, **sig), ds.poses, **sig)
    top = d.suggestions[0]
    assert top.name == "harmonic" and top.joints == [3]
    h, se = float(top.cand.term.harmonics), top.shape_stderr[0]
    assert abs(h - 2.0) < 0.03, (h, se)
    assert 0.08 < se < 0.2, se
    option, lo, hi = top.shape_range
    assert option == "harmonics" and lo < 2.0 < hi and hi - lo < 0.7, (lo, hi)
    assert top.heldout_after_mm / d.noise_floor_mm < 1.04
    assert "95 % interval" in d.table()


@pytest.mark.slow
def test_a_model_with_the_harmonic_at_a_wrong_number_is_moved_towards_the_truth():
    """The issue's case with the model already holding the harmonic at 2.75 (the issue's
    report): the diagnosis (its re-estimate of the term's number, next to the profile of a
    new harmonic) runs and suggests the number moved towards 2. Measured: 2.15 (one
    damped Gauss-Newton step), 1.00x the floor; threshold 0.3 cycles/rev from 2."""
    ds = planted_dataset("harmonic", k=8, joints=3, seed=0, signature_mm=1.0, harmonic=2.0)
    cal = calibrate(ds.robot, ds.poses, "chebyshev,harmonic:joints=3:harmonics=2.75", **SIG)
    d = diagnose(cal, ds.poses, **SIG)
    moved = [s for s in d.suggestions if s.name == "harmonic" and s.joints == [3]]
    assert moved, [s.spec for s in d.suggestions]
    h = np.atleast_1d(moved[0].cand.term.harmonics)
    assert h.size == 1 and abs(float(h[0]) - 2.0) < 0.3, h


def test_interval_is_asymmetric_and_names_a_second_minimum_within_the_noise():
    """On a made-up profile (a cost of two wells: the deeper at 2.0, curvature 1/0.1^2 on the
    left and 1/0.2^2 on the right; a second at 4.0, 2.5 above the best): the 95 % interval
    ends where the cost is 3.84 above the best (2.0 - 0.196, 2.0 + 0.392; the linear
    interpolation on a 0.05 grid is within 0.01), and the second minimum is named with its
    chi-square; with a noise variance 20x larger (scale 20) the wells merge into one interval."""
    from calib.lab.diagnose.harmonic import _interval

    grid = np.round(np.arange(0.25, 8.0 + 1e-9, 0.05), 6)
    left = np.where(grid < 2.0, ((grid - 2.0) / 0.1) ** 2, ((grid - 2.0) / 0.2) ** 2)
    cost = np.minimum(left, 2.5 + ((grid - 4.0) / 0.2) ** 2)
    ss = 100.0 - cost
    i = int(np.argmax(ss))
    lo, hi, others = _interval(grid, ss, 100.0, 1.0, i)
    assert lo == pytest.approx(2.0 - 0.1 * np.sqrt(3.84), abs=0.01)
    assert hi == pytest.approx(2.0 + 0.2 * np.sqrt(3.84), abs=0.01)
    assert len(others) == 1 and others[0][0] == pytest.approx(4.0) and others[0][1] == pytest.approx(2.5)
    lo4, hi4, others4 = _interval(grid, ss, 100.0, 20.0, i)
    assert lo4 < lo and hi4 > 4.0 and others4 == ()
