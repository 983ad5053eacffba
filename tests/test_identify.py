"""Identification methods against the independent simulator and the example data."""

from __future__ import annotations

import numpy as np
import pytest

from calib import calibrate, load_robot, position_errors_mm, read_pose_table
from calib.calibration import build_model
from calib.identify import Problem, available_methods, get_method
from calib.identify.linalg import decompose
from calib.identify.paper_methods import PRESETS, group_index
from calib.robot.nominal import paper8_robot, paper12_robot
from calib.tables.posetable import PoseTable
from synthetic_images.truth import paper12_truth, random_truth

METHODS = ("default", "gn", "iterative", "lm", "adaptive")


def _table(q, prefix="c"):
    return PoseTable(config=[f"{prefix}{i}" for i in range(q.shape[0])],
                     seq=np.arange(q.shape[0]), q_rad=q)


@pytest.fixture(scope="module")
def paper12():
    """The paper's k=12 problem, 60 random configurations, noise-free, and a test set."""
    robot = paper12_robot()
    truth = paper12_truth(robot)
    rng = np.random.default_rng(11)
    data = truth.pose_table(_table(robot.random_configurations(60, rng)))
    test = _table(robot.random_configurations(300, rng), "t")
    model = build_model(robot).bind(data)
    tv = np.array([truth.named_parameters()[n] for n in model.param_names])
    return model, data, test, truth.flange_poses(test), tv


def test_methods_registered():
    names = available_methods()
    for m in METHODS:
        assert m in names and names[m]


@pytest.mark.parametrize("method", METHODS)
def test_noise_free_paper12_every_method(paper12, method):
    model, data, test, T_test, tv = paper12
    pb = Problem(model, data)
    seen = []
    res = get_method(method)(pb, model.zeros(), callback=lambda rec, x: seen.append(x.copy()))
    assert res.converged, res.message
    # converged to rounding: worst relative parameter error 9e-13 to 2.5e-12 over the five
    # methods, held-out median 4e-13 to 1e-12 mm; bounds 40x and 10x above the worst, for
    # rounding (M1 stopped one iteration early leaves 6e-6 and 1.8e-5 mm)
    rel = np.abs(res.params - tv) / np.abs(tv)
    assert rel.max() < 1e-10, (method, rel.max())
    e = position_errors_mm(model.predict(res.params, test), T_test)
    assert np.median(e) < 1e-11
    # one linear step is far from the truth (the paper's point about linearisation
    # errors): worst relative error 2.4 (LM's damped step) to 5.2; bound 2.4x below
    assert res.first_step is not None
    rel1 = np.abs(res.first_step - tv) / np.abs(tv)
    assert rel1.max() > 1.0
    # history: start record + one per iteration, step norms recorded, time increasing
    h = res.history
    assert len(h) >= 2 and h[0].step_norm == 0.0
    assert all(b.elapsed_s >= a.elapsed_s for a, b in zip(h, h[1:]))
    assert h[-1].pos_rms_mm < 1e-11 < 1.0 < h[0].pos_rms_mm  # 1e-13 and 20.5 mm measured
    assert len(seen) == len(h) - 1


def test_paper12_example_data(examples):
    """The independent example data: every parameter and the held-out median position
    residual at the precision of the CSV files (measured: 5.9e-9 relative, 1.6e-9 mm;
    bounds 3.4x and 3x above)."""
    d = examples / "paper12-noise-free"
    robot = load_robot(d / "robot.toml")
    cal = calibrate(robot, read_pose_table(d / "poses.csv", k=robot.k))
    truth = paper12_truth(robot).named_parameters()
    for name, v in cal.named().items():
        assert abs(v - truth[name]) <= 2e-8 * abs(truth[name]), name
    cfg = read_pose_table(d / "test_configs.csv", k=robot.k, require_poses=False)
    tt = read_pose_table(d / "test_truth.csv", k=robot.k)
    e = position_errors_mm(cal.predict(cfg), tt.T_0_K)
    assert np.median(e) < 5e-9
    assert cal.first_step is not None


def _noisy_problem(seed, n=40):
    robot = paper8_robot()
    truth = random_truth(robot, rng=seed)
    rng = np.random.default_rng(seed + 100)
    data = truth.pose_table(_table(robot.random_configurations(n, rng)), 0.06, 2e-4, rng=rng)
    test = _table(robot.random_configurations(300, rng), "t")
    return robot, truth, data, test


def test_noisy_default_matches_plain_gauss_newton_examples(examples):
    """exp8-noisy: the default's held-out error is that of plain Gauss-Newton (5 %)."""
    d = examples / "exp8-noisy"
    robot = load_robot(d / "robot.toml")
    poses = read_pose_table(d / "poses.csv", k=robot.k)
    cfg = read_pose_table(d / "test_configs.csv", k=robot.k, require_poses=False)
    T_true = read_pose_table(d / "test_truth.csv", k=robot.k).T_0_K
    med = {}
    for m in ("default", "gn", "lm", "adaptive"):
        cal = calibrate(robot, poses, method=m, sigma_pos_mm=0.02, sigma_rot_rad=5e-5)
        assert cal.converged, (m, cal.message)
        med[m] = np.median(position_errors_mm(cal.predict(cfg), T_true))
    uncal = np.median(position_errors_mm(robot.fk(cfg.q_rad), T_true))
    assert med["default"] < 0.1 * uncal
    for m in ("gn", "lm", "adaptive"):
        assert abs(med["default"] - med[m]) <= 0.05 * med[m], med


def test_noisy_default_matches_plain_gauss_newton_simulated():
    robot, truth, data, test = _noisy_problem(3, n=60)
    model = build_model(robot).bind(data)
    T_test = truth.flange_poses(test)
    out = {}
    for m in ("default", "gn"):
        res = get_method(m)(Problem(model, data, 0.06, 2e-4), model.zeros())
        e = position_errors_mm(model.predict(res.params, test), T_test)
        out[m] = (np.median(e), res.params)
    assert abs(out["default"][0] - out["gn"][0]) <= 0.05 * out["gn"][0]
    # the same optimum, not just a similar error
    assert np.allclose(out["default"][1], out["gn"][1], rtol=1e-6, atol=1e-9)


def test_default_beats_a_truncated_fit():
    """The 5 % comparison can fail: stopping Gauss-Newton after one step is detected."""
    robot, truth, data, test = _noisy_problem(4, n=60)
    model = build_model(robot).bind(data)
    T_test = truth.flange_poses(test)
    full = get_method("gn")(Problem(model, data, 0.06, 2e-4), model.zeros())
    one = get_method("gn")(Problem(model, data, 0.06, 2e-4), model.zeros(), max_iter=1)
    e_full = np.median(position_errors_mm(model.predict(full.params, test), T_test))
    e_one = np.median(position_errors_mm(model.predict(one.params, test), T_test))
    assert abs(e_one - e_full) > 0.05 * e_full


def test_adaptive_weights_follow_steps_3_and_4(paper12):
    """Forced weight reductions (eps_I = 2) and restarts follow our reading of Steps 3-4."""
    model, data, _, _, tv = paper12
    pb = Problem(model, data)
    cfg = PRESETS["simulation"]
    res = get_method("adaptive")(pb, model.zeros(), eps_I=2, max_iter=400)
    w = np.array([h.weights for h in res.history])
    assert np.allclose(w[0], cfg["w"])
    restarts = res.extra["restarts_at"]
    assert restarts, "with eps_I = 2 the weights must run out and the method restart"
    # after the first restart the weights are the initial ones times sigma, and the run
    # starts again from the nominal parameters (residual back at its start value)
    i = restarts[0]
    assert np.allclose(w[i], np.array(cfg["w"]) * np.array(cfg["sigma"]))
    assert res.history[i].pos_rms_mm == pytest.approx(res.history[0].pos_rms_mm)
    # within a run every weight change is a multiplication by mu
    for a, b, h in zip(w[1:i], w[2:i], res.history[2:i]):
        if not np.allclose(a, b):
            assert np.allclose(b, a * np.array(cfg["mu"])) and h.accepted
    if res.converged:
        assert np.max(np.abs(res.params - tv) / np.abs(tv)) < 1e-6


def test_adaptive_groups_and_presets(paper12):
    model, data, _, _, _ = paper12
    pb = Problem(model, data)
    g = group_index(pb)
    names = model.param_names
    assert all(g[i] == 0 for i, n in enumerate(names) if "d_alpha" in n)
    assert all(g[i] == 2 for i, n in enumerate(names) if n.endswith("_mm"))
    assert all(g[i] == 1 for i, n in enumerate(names) if n.startswith("chebyshev."))
    res = get_method("adaptive")(pb, model.zeros(), preset="experiment")
    assert res.converged and np.allclose(res.history[1].weights, (1, 1, 1))


def test_chunked_linearisation_and_routes(paper12):
    """Chunked normal equations equal the whole-Jacobian ones; Gram and SVD steps agree;
    the triangular factor reproduces the Gram matrix."""
    model, data, _, _, tv = paper12
    pb = Problem(model, data)
    x = 0.5 * tv
    whole = pb.linearise(x, keep_jacobian=True)
    chunked = pb.linearise(x, chunk_mb=0.05)
    assert chunked.J is None
    assert np.allclose(chunked.N, whole.N, rtol=1e-12, atol=1e-9 * np.abs(whole.N).max())
    assert np.allclose(chunked.g, whole.g, rtol=1e-12, atol=1e-9 * np.abs(whole.g).max())
    assert np.allclose(chunked.r, whole.r)
    R, c = pb.triangular_factor(x, chunk_mb=0.05)
    assert np.allclose(R.T @ R, whole.N, rtol=1e-9, atol=1e-9 * np.abs(whole.N).max())
    assert np.allclose(R.T @ c, whole.g, rtol=1e-9, atol=1e-9 * np.abs(whole.g).max())
    d_gram = decompose(chunked, route="gram")
    d_svd = decompose(chunked, route="svd", problem=pb, p=x)
    d_full = decompose(whole, route="svd")
    for d in (d_svd, d_full):
        assert np.allclose(d.s, d_gram.s, rtol=1e-6)
        assert np.allclose(d.step()[0], d_gram.step()[0], rtol=1e-6, atol=1e-10)
    # the step from the exact lstsq of the whole Jacobian
    ref = np.linalg.lstsq(whole.J, whole.r, rcond=None)[0]
    assert np.allclose(d_gram.step()[0], ref, rtol=1e-6, atol=1e-10)


def test_default_chunked_on_larger_problem():
    """The default with a tiny chunk budget reaches the same optimum as with none."""
    robot = paper8_robot()
    truth = random_truth(robot, rng=5, order=1)
    rng = np.random.default_rng(5)
    data = truth.pose_table(_table(robot.random_configurations(80, rng)), 0.02, 5e-5, rng=rng)
    model = build_model(robot, order=1).bind(data)
    a = get_method("default")(Problem(model, data), model.zeros())
    b = get_method("default")(Problem(model, data), model.zeros(), chunk_mb=0.02, route="svd")
    assert a.converged and b.converged
    assert np.allclose(a.params, b.params, rtol=1e-7, atol=1e-10)


def test_lm_matches_scipy_least_squares():
    """M3 reaches scipy's MINPACK Levenberg-Marquardt optimum on the same residuals."""
    from scipy.optimize import least_squares

    robot, truth, data, _ = _noisy_problem(6, n=40)
    model = build_model(robot, order=1).bind(data)
    pb = Problem(model, data, 0.06, 2e-4)
    res = get_method("lm")(pb, model.zeros())

    def jac(p):
        return -pb.residual_and_jacobian(p)[1]

    ref = least_squares(pb.residual, model.zeros(), jac=jac, method="lm", x_scale="jac",
                        xtol=1e-14, ftol=1e-14, gtol=1e-14)
    assert res.converged
    assert 0.5 * np.sum(pb.residual(res.params) ** 2) <= ref.cost * (1 + 1e-9)
    assert np.allclose(res.params, ref.x, rtol=1e-5, atol=1e-8)


def test_iterative_reports_divergence_honestly():
    """M2 says what happened and returns what it says: converged (then at the truth), or
    stopped at max_iter (then the last iterate, with the residual its history records)."""
    robot = paper8_robot()
    truth = random_truth(robot, rng=7, order=1, z0_rad=0.6, d_length_mm=40.0)
    rng = np.random.default_rng(7)
    data = truth.pose_table(_table(robot.random_configurations(40, rng)))
    model = build_model(robot, order=1).bind(data)
    tv = np.array([truth.named_parameters()[n] for n in model.param_names])
    pb = Problem(model, data)
    # from this start (zero offsets up to 0.6 rad, lengths 40 mm off) M2 converges in 7
    # iterations to a worst relative parameter error of 1.9e-12; the bound is 50x that
    # (stopping one iteration early, eps_U = 0.1 instead of 1e-5, leaves 1.7e-8)
    res = get_method("iterative")(pb, model.zeros(), max_iter=30)
    assert res.converged and "eps_U" in res.message, res.message
    assert np.max(np.abs(res.params - tv) / np.abs(tv)) < 1e-10
    assert res.history[-1].pos_rms_mm < 1e-10  # 8.4e-14 mm measured
    # stopped after 3 of those iterations it is not converged, says so, and returns the
    # third iterate (34 mm RMS, against 168 mm at the start and 1e-13 mm at the end)
    short = get_method("iterative")(pb, model.zeros(), max_iter=3)
    assert not short.converged and "max_iter=3" in short.message and short.n_iter == 3
    assert len(short.history) == 4
    assert pb.summary(short.params)["pos_rms_mm"] == pytest.approx(
        short.history[-1].pos_rms_mm, rel=1e-9)
    assert short.history[-1].pos_rms_mm > 1.0


def test_default_robust_where_plain_iteration_diverges():
    """Errors 40x Table 3's (d_alpha, z0 up to 0.4 rad, lengths 80 mm): plain full-step
    iteration (M2) diverges and says so; the default (damped) still finds the truth."""
    robot = paper12_robot()
    truth = random_truth(robot, rng=1, d_alpha_rad=0.4, d_length_mm=80.0, z0_rad=0.4,
                         elastic_rad=0.08)
    rng = np.random.default_rng(1)
    data = truth.pose_table(_table(robot.random_configurations(80, rng)))
    model = build_model(robot).bind(data)
    tv = np.array([truth.named_parameters()[n] for n in model.param_names])
    pb = Problem(model, data)
    m2 = get_method("iterative")(pb, model.zeros(), max_iter=50)
    assert not m2.converged and "diverged" in m2.message
    # it returns the last estimate before the explosion: finite, with the residual its
    # history records, and that residual within the explosion bound (cost 1e12 x start)
    assert np.all(np.isfinite(m2.params))
    last = m2.history[-1]
    assert pb.summary(m2.params)["pos_rms_mm"] == pytest.approx(last.pos_rms_mm, rel=1e-9)
    assert np.isfinite(last.cost) and last.cost < 1e12 * m2.history[0].cost
    res = get_method("default")(Problem(model, data), model.zeros())
    assert res.converged
    assert np.max(np.abs(res.params - tv) / np.abs(tv)) < 1e-6
    assert any(h.damping > 0 for h in res.history)
