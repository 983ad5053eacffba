"""Building blocks of the diagnosis against independent routes: extended-model Jacobians,
classical nested F tests, hand-computed absorption and BH, brute-force refitted folds."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from calib import Model, PoseTable, calibrate, paper8_robot
from calib.effects import Backlash, CameraScale, Chebyshev, Coupling, HandEye, Marker
from calib.lab.diagnose.candidates import make_candidate, term_for
from calib.lab.diagnose.columns import ColumnFactory
from calib.lab.diagnose.crossval import linear_cv, make_folds
from calib.lab.diagnose.linalg import Projector, fit, whitened
from calib.lab.diagnose.noise import estimate_sigmas, sigma_table
from calib.lab.diagnose.scoring import benjamini_hochberg, f_log10_sf, score_block
from synthetic_images.planted import planted_dataset
from synthetic_images.truth import random_truth

ROBOT = paper8_robot()


@pytest.fixture(scope="module")
def clean():
    return planted_dataset("none", k=8, n=120, seed=11)


def test_candidate_columns_equal_extended_model_jacobian(clean):
    data = clean.poses
    # a model with a pose map already in it, so joint-channel candidates pass through it
    model = Model(ROBOT, [Chebyshev(order=1), Marker(dofs=("tx", "ry"))]).bind(data)
    rng = np.random.default_rng(1)
    p = rng.normal(scale=1e-4, size=model.n_params)
    sigma = sigma_table(data, 0.02, 5e-5)
    err, r, J = whitened(model, p, data, sigma)
    fac = ColumnFactory(model, p, data, err, sigma)
    for cand in (Backlash(joints=3), Coupling(pairs="2x5"),
                 CameraScale(axis=(0.9, 0.1, 0.4)), HandEye(dofs=("ty", "rz"))):
        c = make_candidate(model, data, cand)
        A, _ = fac.whitened([c.effect])
        ext = Model(ROBOT, list(model.effects) + [c.term], geometry=model.terms[0]).bind(data)
        pe = ext.expand(p, model)
        _, _, Je = whitened(ext, pe, data, sigma)
        own = [i for i, n in enumerate(ext.param_names) if n not in model.param_names]
        np.testing.assert_allclose(A, Je[:, own], rtol=1e-9, atol=1e-9 * np.abs(Je[:, own]).max())


def test_term_for_merges_and_refuses_duplicates():
    model = Model(ROBOT, [Chebyshev(order=1), Backlash(joints=2)])
    assert term_for(model, Backlash(joints=6)) == Backlash(joints=(2, 6))
    assert term_for(model, Backlash(joints=2)) is None


def test_score_test_equals_classical_nested_f_test():
    rng = np.random.default_rng(0)
    m, P, q = 300, 12, 3
    J = rng.normal(size=(m, P))
    C = rng.normal(size=(m, q)) + J[:, :q] * 0.5  # partly inside the model's span
    y = J @ rng.normal(size=P) + C @ np.array([0.3, 0.0, -0.2]) + rng.normal(size=m)
    # independent route: two ordinary least-squares fits
    rss0 = np.sum((y - J @ np.linalg.lstsq(J, y, rcond=None)[0]) ** 2)
    X = np.hstack([J, C])
    rss1 = np.sum((y - X @ np.linalg.lstsq(X, y, rcond=None)[0]) ** 2)
    F = ((rss0 - rss1) / q) / (rss1 / (m - P - q))
    # the score test on the residual of the small model, projections only
    proj = Projector(J)
    r = proj.perp(y)
    s = score_block(C, proj.perp(C), r, float(r @ r), m - P)
    assert s.q == q
    assert s.f_stat == pytest.approx(F, rel=1e-9)
    assert s.log10_p == pytest.approx(stats.f.logsf(F, q, m - P - q) / np.log(10), rel=1e-9)
    # its first-order coefficients are the big model's coefficients (Frisch-Waugh-Lovell)
    beta = np.linalg.lstsq(X, y, rcond=None)[0][P:]
    np.testing.assert_allclose(s.coef, beta, rtol=1e-8, atol=1e-10)


def test_score_test_p_values_are_uniform_under_the_null():
    rng = np.random.default_rng(3)
    m, P = 240, 20
    J = rng.normal(size=(m, P))
    proj = Projector(J)
    ps = []
    for _ in range(400):
        r = proj.perp(rng.normal(size=m))
        C = rng.normal(size=(m, 2))
        ps.append(10 ** score_block(C, proj.perp(C), r, float(r @ r), m - P).log10_p)
    assert stats.kstest(ps, "uniform").pvalue > 0.01


def test_absorption_hand_computed():
    rng = np.random.default_rng(4)
    Q, _ = np.linalg.qr(rng.normal(size=(100, 4)))
    u, v = Q[:, 0], Q[:, 3]
    J = Q[:, :3]
    proj = Projector(J)
    r = proj.perp(rng.normal(size=100)) + 5 * v
    c = (0.6 * u + 0.8 * v)[:, None]  # 36 % of its energy inside the model's span
    s = score_block(c, proj.perp(c), r, float(r @ r), 97)
    assert s.absorption == pytest.approx(0.36, abs=1e-9)
    inside = (0.3 * Q[:, 1] - 0.2 * Q[:, 2])[:, None]
    s2 = score_block(inside, proj.perp(inside), r, float(r @ r), 97)
    assert s2.q == 0 and s2.absorption == 1.0


def test_benjamini_hochberg_hand_computed():
    p = np.array([0.01, 0.04, 0.03, 0.2])
    q = benjamini_hochberg(np.log10(p))
    np.testing.assert_allclose(q, [0.04, 0.04 * 4 / 3, 0.04 * 4 / 3, 0.2], rtol=1e-12)


def test_f_tail_is_finite_and_monotone():
    vals = [f_log10_sf(f, 1, 1000) for f in (10.0, 1e3, 1e4, 1e6)]
    assert all(np.isfinite(vals)) and all(a > b for a, b in zip(vals, vals[1:]))
    assert f_log10_sf(100.0, 25, 700) == pytest.approx(stats.f.logsf(100.0, 25, 700) / np.log(10), rel=1e-9)


def test_folds_keep_configurations_and_time_blocks():
    q = np.repeat(ROBOT.random_configurations(30, 1), 2, axis=0)  # each configuration twice
    t = PoseTable(config=[f"c{i}" for i in range(60)], seq=np.arange(60), q_rad=q, time_s=np.arange(60.0))
    folds = make_folds(t, 5, "configuration", seed=2)
    assert sorted(np.concatenate(folds).tolist()) == list(range(60))
    for f in folds:
        assert all((i ^ 1) in f for i in f), "a configuration's rows were split"
    blocks = make_folds(t, 4, "time")
    assert [b.tolist() for b in blocks] == [list(range(i, i + 15)) for i in (0, 15, 30, 45)]


def test_linear_cv_matches_brute_force_refits(clean):
    data = clean.poses
    model = Model(ROBOT).bind(data)  # the truth's structure: the residual is noise
    sigma = sigma_table(data, 0.02, 5e-5)
    f = fit(model, data, model.zeros(), sigma)
    folds = make_folds(data, 4, "configuration", seed=0)
    h = linear_cv(f.J, f.r, sigma, folds)
    brute = np.zeros(data.n)
    for idx in folds:
        train = np.setdiff1d(np.arange(data.n), idx)
        # plain least squares, as the linear cross-validation assumes (the default Huber
        # loss may down-weight a row or two of clean data)
        cal = calibrate(ROBOT, data.subset(train), model=model, sigma_pos_mm=0.02, sigma_rot_rad=5e-5,
                        x0=f.p, loss="linear")
        e = cal.residuals(data.subset(idx))
        brute[idx] = np.linalg.norm(e[:, :3], axis=1)
    np.testing.assert_allclose(h.errors_mm, brute, rtol=1e-3, atol=2e-5)


def test_noise_estimates_and_floor_on_clean_data():
    ratios, sig = [], []
    for seed in range(2):
        ds = planted_dataset("none", k=8, n=150, seed=20 + seed, sigma_pos_mm=0.03, sigma_rot_rad=8e-5)
        data = ds.poses
        model = Model(ROBOT).bind(data)
        sigma = sigma_table(data, 0.05, 1e-4)  # deliberately wrong weights
        f = fit(model, data, model.zeros(), sigma)
        sp, sr = estimate_sigmas(f.err, Projector(f.J).leverage().reshape(data.n, 6))
        sig.append((sp, sr))
        s_true = sigma_table(data, 0.03, 8e-5)
        f2 = fit(model, data, f.p, s_true)
        h = linear_cv(f2.J, f2.r, s_true, make_folds(data, 5))
        assert h.floor_noise_mm == pytest.approx(np.sqrt(3) * 0.03, rel=1e-12)
        ratios.append(h.rms_mm / h.floor_mm)
    sp, sr = np.mean(sig, axis=0)
    assert sp == pytest.approx(0.03, rel=0.08) and sr == pytest.approx(8e-5, rel=0.08)
    # a correct model's held-out RMS sits at the floor (noise + estimation), not below it
    assert 0.9 < np.mean(ratios) < 1.1


def test_planted_effects_are_independent_of_calib_effects():
    import synthetic_images.planted as planted

    src = open(planted.__file__, encoding="utf-8").read()
    assert "from calib.effects" not in src and "import calib.effects" not in src
    assert "calib.lab.diagnose" not in src
    truth = random_truth(ROBOT, 0)
    assert truth.hidden == []
