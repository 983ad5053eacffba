"""DETMAX configuration design: optimality against random and brute force, the rank-6
update bookkeeping against a direct determinant, predicted vs simulated accuracy, and the
`elastocal design` command."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from calib import build_model, calibrate, paper12_robot, position_errors_mm
from calib.design.detmax import (
    candidate_pool,
    design_jacobian,
    detmax,
    information_logdet,
    measuring_order,
    random_design,
)
from calib.robot.nominal import Robot
from calib.tables.posetable import PoseTable, read_pose_table
from calib.utils.errors import InputError
from synthetic_images.truth import random_truth


def _robot6(limit_deg=120.0) -> Robot:
    alpha = np.radians([-90, 90, -90, 90, -90, 90])
    a = np.array([100.0, 0, 100, 0, 100, 0])
    return Robot(alpha_rad=alpha, a_mm=a, theta_rad=np.zeros(6), d_mm=np.zeros(6),
                 min_rad=np.full(6, -np.radians(limit_deg)),
                 max_rad=np.full(6, np.radians(limit_deg)), name="test6")


def _configs(q, load=0.0):
    q = np.atleast_2d(q)
    return PoseTable(config=[f"t{i}" for i in range(len(q))], seq=np.arange(len(q)), q_rad=q,
                     load_kg=np.full(len(q), load))


@pytest.fixture(scope="module")
def paper_design():
    robot = paper12_robot()
    model = build_model(robot)
    cand = robot.random_configurations(2000, np.random.default_rng(0))
    return model, cand, detmax(model, cand, 60, rng=1, n_test=300)


def test_detmax_beats_random_and_matches_brute_force(paper_design):
    model, cand, res = paper_design
    assert res.indices.shape == (60,) and np.unique(res.indices).size == 60
    np.testing.assert_array_equal(res.q_rad, cand[res.indices])
    # recompute log det directly from the model's Jacobian of the chosen rows
    ld = information_logdet(design_jacobian(model, cand[res.indices]), res.column_scale)
    assert ld == pytest.approx(res.logdet, rel=1e-9, abs=1e-6)
    # the tracked (rank-6-updated) value agrees with the recomputed one
    assert res.history[-2].logdet == pytest.approx(ld, abs=1e-3)
    assert np.all(np.diff([h.logdet for h in res.history[:-1]]) > 0)
    rand = [random_design(model, cand, 60, rng=s, column_scale=res.column_scale, n_test=300)
            for s in range(5)]
    assert res.logdet > max(r.logdet for r in rand) + 50  # e^50 times the volume
    assert res.accuracy.pos_median_mm < 0.8 * min(r.accuracy.pos_median_mm for r in rand)
    assert res.accuracy.rank == model.n_params
    assert np.all(np.isfinite(res.param_std)) and res.param_std.shape == (model.n_params,)


def test_detmax_finds_the_exhaustive_optimum_on_a_small_problem():
    robot = _robot6()
    model = build_model(robot, order=0)  # 18 geometry + 6 zero offsets = 24 parameters
    cand = robot.random_configurations(13, np.random.default_rng(3))
    res = detmax(model, cand, 5, rng=0, n_test=50)
    A = design_jacobian(model, cand)
    best = max(information_logdet(A[list(s)], res.column_scale)
               for s in itertools.combinations(range(13), 5))
    assert res.logdet == pytest.approx(best, abs=1e-6)


def test_near_square_design_is_full_rank():
    robot = paper12_robot()
    model = build_model(robot)
    cand = robot.random_configurations(600, np.random.default_rng(7))
    res = detmax(model, cand, 56, rng=0, n_test=50)  # 336 equations for 336 parameters
    assert np.isfinite(res.logdet)
    assert res.accuracy.rank == 336


def test_mask_and_init_are_respected():
    robot = _robot6()
    model = build_model(robot, order=1)
    cand = robot.random_configurations(400, np.random.default_rng(1))

    def visible(q):
        return q[:, 0] > 0.0  # a stand-in for "marker visible"

    res = detmax(model, cand, 20, mask=visible, rng=0, n_test=50)
    assert np.all(cand[res.indices, 0] > 0)
    boolmask = visible(cand)
    res2 = detmax(model, cand, 20, mask=boolmask, rng=0, n_test=50)
    assert set(res2.indices) == set(res.indices)
    start = np.flatnonzero(boolmask)[:20]
    res3 = detmax(model, cand, 20, mask=boolmask, init=start, rng=0, n_test=50)
    assert res3.history[0].action == "given start"
    assert res3.logdet >= information_logdet(design_jacobian(model, cand[start]),
                                             res3.column_scale)
    with pytest.raises(InputError):
        detmax(model, cand, 20, mask=boolmask, init=np.flatnonzero(~boolmask)[:20])


def test_predicted_accuracy_matches_the_simulator():
    robot = _robot6()
    model = build_model(robot)  # 6 * (3 + 13) = 96 parameters
    truth = random_truth(robot, np.random.default_rng(2))
    cand = robot.random_configurations(1500, np.random.default_rng(4))
    test_q = robot.random_configurations(400, np.random.default_rng(5))
    T_test = truth.flange_poses(_configs(test_q))
    sp, sr = 0.05, 1e-4

    def actual(q, seed):
        tab = truth.pose_table(_configs(q), sp, sr, rng=seed)
        cal = calibrate(robot, tab)
        return float(np.median(position_errors_mm(cal.predict(_configs(test_q)), T_test)))

    d = detmax(model, cand, 24, rng=0, sigma_pos_mm=sp, sigma_rot_rad=sr, test_q=test_q)
    rnd = random_design(model, cand, 24, rng=9, sigma_pos_mm=sp, sigma_rot_rad=sr,
                        test_q=test_q)
    d_act = np.median([actual(d.q_rad, s) for s in range(4)])
    r_act = np.median([actual(rnd.q_rad, s) for s in range(4)])
    assert d_act < 0.85 * r_act
    for res, act in ((d, d_act), (rnd, r_act)):
        assert act == pytest.approx(res.accuracy.pos_median_mm, rel=0.35)


def test_bad_arguments():
    robot = _robot6()
    model = build_model(robot, order=1)
    cand = robot.random_configurations(50, np.random.default_rng(1))
    with pytest.raises(InputError, match="fewer"):
        detmax(model, cand, 60)
    with pytest.raises(InputError, match="equations"):
        detmax(model, cand, 3)
    bad = cand.copy()
    bad[7, 2] = np.radians(150)
    with pytest.raises(InputError, match="candidate 7: joint 3"):
        detmax(model, bad, 10)
    with pytest.raises(InputError, match="shape"):
        detmax(model, cand[:, :5], 10)


def test_measuring_order_is_a_short_permutation():
    q = np.random.default_rng(0).uniform(-1, 1, size=(40, 6))
    perm = measuring_order(q)
    assert sorted(perm.tolist()) == list(range(40))

    def travel(order):
        pts = np.vstack([np.zeros(6), q[order]])
        return np.sum(np.max(np.abs(np.diff(pts, axis=0)), axis=1))

    assert travel(perm) < 0.7 * travel(np.arange(40))


def test_candidate_pool_filters():
    robot = _robot6()
    q = candidate_pool(robot, 100, rng=0, mask=lambda q: q[:, 1] > 0.5)
    assert q.shape == (100, 6) and np.all(q[:, 1] > 0.5) and np.all(robot.within_limits(q))
    with pytest.raises(InputError, match="filter"):
        candidate_pool(robot, 10, rng=0, mask=lambda q: q[:, 1] > 10, max_tries=2)


def test_design_table_round_trip(tmp_path, paper_design):
    from calib.tables.posetable import write_pose_table

    _, _, res = paper_design
    tab = res.configs_table(load_kg=0.5)
    write_pose_table(tmp_path / "c.csv", tab)
    back = read_pose_table(tmp_path / "c.csv", k=12, require_poses=False)
    np.testing.assert_allclose(back.q_rad, res.q_rad, atol=1e-11)
    assert back.seq.tolist() == list(range(1, 61)) and np.all(back.load_kg == 0.5)


# ------------------------------------------------------------------------------ CLI
def test_cli_design_writes_a_configurations_table(tmp_path, capsys):
    from calib.robot.nominal import save_robot
    from elastocal.cli import main

    robot = _robot6()
    save_robot(tmp_path / "robot.toml", robot)
    out = tmp_path / "configs.csv"
    rc = main(["-q", "design", "--robot", str(tmp_path / "robot.toml"), "--out", str(out),
               "--n", "20", "--pool", "400", "--order", "1", "--n-test", "100",
               "--random-trials", "2", "--load-kg", "0.5"])
    assert rc == 0
    tab = read_pose_table(out, k=6, require_poses=False)
    assert tab.n == 20 and tab.seq.tolist() == list(range(1, 21))
    assert np.all(robot.within_limits(tab.q_rad)) and np.all(tab.load_kg == 0.5)
    rc = main(["design", "--robot", str(tmp_path / "robot.toml"), "--out",
               str(tmp_path / "c2.csv"), "--n", "20", "--candidates", str(out), "--order", "1",
               "--n-test", "100", "--random-trials", "1"])
    text = capsys.readouterr().out
    assert rc == 0 and "20 candidates from" in text and "random (mean of 1)" in text
    again = read_pose_table(tmp_path / "c2.csv", k=6, require_poses=False)
    assert {tuple(np.round(q, 8)) for q in again.q_rad} == {tuple(np.round(q, 8)) for q in tab.q_rad}


def test_cli_design_bad_input(tmp_path, capsys):
    from calib.robot.nominal import save_robot
    from elastocal.cli import main

    save_robot(tmp_path / "robot.toml", _robot6())
    out = tmp_path / "configs.csv"

    def fails(*extra):
        rc = main(["design", "--out", str(out), *extra])
        err = capsys.readouterr().err.strip()
        assert rc != 0 and not out.exists()
        assert len(err.splitlines()) == 1 and "Traceback" not in err
        return err

    assert "not found" in fails("--robot", str(tmp_path / "missing.toml"))
    robot = str(tmp_path / "robot.toml")
    assert "choose at least 16" in fails("--robot", robot, "--n", "5", "--pool", "100")
    q8 = PoseTable(config=["a", "b"], seq=[1, 2], q_rad=np.zeros((2, 8)))
    from calib.tables.posetable import write_pose_table

    write_pose_table(tmp_path / "c8.csv", q8)
    assert "8 joint columns" in fails("--robot", robot, "--candidates", str(tmp_path / "c8.csv"))
    wide = PoseTable(config=["a", "b"], seq=[1, 2], q_rad=np.full((2, 6), np.radians(150)))
    write_pose_table(tmp_path / "wide.csv", wide)
    assert "outside its limits" in fails("--robot", robot, "--candidates",
                                         str(tmp_path / "wide.csv"), "--n", "2")


def test_design_for_a_second_round_from_a_calibration():
    robot = _robot6()
    truth = random_truth(robot, np.random.default_rng(8))
    q = robot.random_configurations(40, np.random.default_rng(1))
    cal = calibrate(robot, truth.pose_table(_configs(q)), order=1)
    cand = robot.random_configurations(300, np.random.default_rng(2))
    res = detmax(cal, cand, 20, rng=0, n_test=50)
    # the Jacobian is taken at the identified parameters, not at the nominal robot
    A_cal = design_jacobian(cal.model, cand[res.indices], cal.params)
    assert information_logdet(A_cal, res.column_scale) == pytest.approx(res.logdet, abs=1e-6)
    A_nom = design_jacobian(cal.model, cand[res.indices])
    assert abs(information_logdet(A_nom, res.column_scale) - res.logdet) > 1e-3
