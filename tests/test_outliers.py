"""Robust identification (issue 10, item 2): one bad measurement must not ruin the model.

Data: elastocal/worlds/outlier_world.py (elastocal.worlds.floor_world's independent arm, corruptions in closed form): the
paper's 8-joint arm, 60 configurations, 160 parameters, noise 0.02 mm / 5e-5 rad, held-out
truth on 300 other configurations. benchmarks/bench_outliers.py runs the same over 10
seeds per case and 100 clean seeds (figures in docs/identification.md, "Outliers").
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from calib import Calibration, calibrate, paper8_robot, write_pose_table
from calib.calibration import build_model
from calib.identify import Problem
from calib.identify.rowstats import row_statistics
from calib.lab.diagnose import diagnose
from calib.utils.errors import InputError
from elastocal.cli import main
from elastocal.worlds.outlier_world import KINDS, corrupt, heldout_median_mm, make_case

ROBOT = paper8_robot()


@pytest.fixture(scope="module")
def clean_fit():
    """Held-out error (mm) of the default fit of seed 0's clean table."""
    case = make_case(ROBOT, "none", 0, 0)
    return heldout_median_mm(calibrate(ROBOT, case.clean), case)


@pytest.mark.parametrize("kind", [*KINDS, "mixed"])
@pytest.mark.parametrize("n_bad", [1, 6])
def test_gross_rows_are_flagged_by_id_and_do_not_move_the_fit(kind, n_bad, clean_fit):
    case = make_case(ROBOT, kind, n_bad, 0)
    cal = calibrate(ROBOT, case.corrupted)
    assert set(cal.outliers.configs) == case.bad_configs  # every corrupted row, nothing else
    assert all(r.reason in ("screened", "rejected") and r.z_sigma > 50 for r in cal.outliers.rows)
    e = heldout_median_mm(cal, case)
    oracle = heldout_median_mm(calibrate(ROBOT, case.without_bad()), case)
    # the robust fit is the fit without the bad rows: measured 1.0000 in all 10 cases here
    # (within 0.4 % over 10 seeds per case in the benchmark); 2 % margin
    assert e / oracle < 1.02
    if n_bad == 1:
        # one row of 60 lost: measured 1.015-1.115 of the clean fit at seed 0 (the goal 1.2)
        assert e / clean_fit < 1.2
    else:
        # six rows of 60 lost: the fit without them is itself 1.08-1.48x the clean fit
        # (measured; 160 parameters from 54 poses), so the goal holds only against it
        assert e / clean_fit < 1.6


def test_plain_least_squares_is_ruined_by_one_flip(clean_fit):
    """The issue's case, and what ``--loss linear`` still does: flagged, not left out."""
    case = make_case(ROBOT, "flip", 1, 0)
    lin = calibrate(ROBOT, case.corrupted, loss="linear")
    # measured 42.8 mm in the issue, here > 2000x the clean fit: 100x is the claim
    assert heldout_median_mm(lin, case) > 100 * clean_fit
    assert set(lin.outliers.configs) == case.bad_configs
    assert lin.outliers.rows[0].reason == "kept" and "rotation" in lin.outliers.rows[0].why


@pytest.mark.parametrize("frames", [0, 3])
def test_clean_tables_flag_no_row(frames):
    """No row flagged on clean data in >= 95 % of seeds (measured in the benchmark: 99 of
    100 seeds with the robust scale, 100 of 100 with 3-frame sigma columns); 20 and 10
    seeds here, at most one may flag."""
    n_seeds = 20 if frames == 0 else 10
    flagged = [len(calibrate(ROBOT, make_case(ROBOT, "none", 0, 500 + s, frames=frames).clean).outliers.rows)
               for s in range(n_seeds)]
    assert sum(k > 0 for k in flagged) <= max(1, int(0.05 * n_seeds))


def test_default_loss_keeps_clean_results_within_the_noise():
    """Huber against plain least squares on clean data: measured parameter changes at most
    0.04 standard deviations and held-out ratios 0.998-1.003 (3 seeds); thresholds 0.2 sd
    and 1 %."""
    for seed in range(3):
        case = make_case(ROBOT, "none", 0, seed)
        rob, lin = calibrate(ROBOT, case.clean), calibrate(ROBOT, case.clean, loss="linear")
        assert np.max(np.abs(rob.params - lin.params) / lin.identifiability.std) < 0.2
        assert abs(heldout_median_mm(rob, case) / heldout_median_mm(lin, case) - 1) < 0.01


def test_deletion_error_is_the_error_of_the_refit_without_the_row():
    """The per-row statistic against brute force: refit without the row, predict it."""
    case = make_case(ROBOT, "none", 0, 3)
    model = build_model(ROBOT).bind(case.clean)
    cal = calibrate(ROBOT, case.clean, model=model, loss="linear")
    st = row_statistics(Problem(model, case.clean), cal.params, np.ones(60))
    for i in (0, 17, 42):
        keep = np.arange(60) != i
        refit = calibrate(ROBOT, case.clean.subset(keep), model=model, x0=cal.params, loss="linear")
        e = refit.residuals(case.clean.subset(np.flatnonzero(~keep)))[0]
        # the deletion formula is one linear step: agreement to 1 % of the row's error
        assert np.linalg.norm(st.deletion_err[i] * [1, 1, 1, 1e3, 1e3, 1e3] - e * [1, 1, 1, 1e3, 1e3, 1e3]) \
            < 0.01 * np.linalg.norm(e * [1, 1, 1, 1e3, 1e3, 1e3])
    # a chi-square of 6 dof on clean rows: the mean over 60 rows within 6 +- 1.5 (3 SE)
    assert abs(np.mean(st.chi2) - 6.0) < 1.5


@pytest.mark.parametrize("method", ["gn", "lm", "iterative", "adaptive"])
def test_every_method_is_robust(method):
    case = make_case(ROBOT, "mixed", 3, 0)
    cal = calibrate(ROBOT, case.corrupted, method=method)
    assert cal.converged and set(cal.outliers.configs) == case.bad_configs
    oracle = calibrate(ROBOT, case.without_bad(), method=method)
    # measured 1.0005 for every method; 2 %
    assert heldout_median_mm(cal, case) / heldout_median_mm(oracle, case) < 1.02


def test_a_row_flagged_upstream_is_left_out_from_3_sigma():
    case = make_case(ROBOT, "none", 0, 4)
    T = case.clean.T_0_K.copy()
    T[11, :3, 3] += 0.1 * np.array([0.6, 0.0, 0.8])  # 0.1 mm: a moderate error
    table = case.clean.with_poses(T)
    plain = calibrate(ROBOT, table, loss="linear")
    z = plain.outliers  # scores of the linear fit: the row is between 3 and 5 sigma
    assert "c11" not in z.configs
    st = row_statistics(Problem(plain.model, table), plain.params, np.ones(60))
    assert 3.0 < st.z[11] < 5.0
    assert "c11" not in calibrate(ROBOT, table).outliers.configs
    flagged = calibrate(ROBOT, table, suspect={"c11": "vision flag ambiguous-pose"}).outliers
    assert flagged.configs == ["c11"] and "ambiguous-pose" in flagged.rows[0].why


def test_bad_settings_are_one_clear_error():
    case = make_case(ROBOT, "none", 0, 0)
    with pytest.raises(InputError, match="threshold"):
        calibrate(ROBOT, case.clean, outlier_threshold=-1)
    with pytest.raises(InputError, match="loss"):
        calibrate(ROBOT, case.clean, loss="tukey")


def test_model_json_keeps_the_flagged_rows(tmp_path):
    case = make_case(ROBOT, "mixed", 3, 1)
    cal = calibrate(ROBOT, case.corrupted)
    cal.save(tmp_path / "model.json")
    d = json.loads((tmp_path / "model.json").read_text())
    assert {r["config"] for r in d["outliers"]} == case.bad_configs
    assert d["robust"]["loss"] == "huber" and d["robust"]["n_flagged"] == 3
    back = Calibration.load(tmp_path / "model.json").outliers
    assert back.configs == cal.outliers.configs
    assert back.rows[0].shift_rms_mm == pytest.approx(cal.outliers.rows[0].shift_rms_mm)
    # the influence is the move of the predictions at full weight: a flip's is mm, a
    # 5 mm row's a fraction of its error
    assert all(r.shift_rms_mm > 0.01 for r in back.rows)


# -- the commands ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def exp8_robot(examples):
    return examples / "exp8-noisy" / "robot.toml"


def _table(tmp_path, kind, n_bad, seed=0):
    case = make_case(ROBOT, kind, n_bad, seed)
    return case, write_pose_table(tmp_path / "poses.csv", case.corrupted)


def test_calibrate_command_names_the_outliers(tmp_path, exp8_robot, capsys):
    case, poses = _table(tmp_path, "mixed", 2)
    rc = main(["calibrate", "--robot", str(exp8_robot), "--poses", str(poses),
               "--out", str(tmp_path / "cal")])
    out = capsys.readouterr().out
    assert rc == 0
    assert "outliers: 2 of 60 rows flagged and left out" in out
    for c in case.bad_configs:
        assert c in out
    d = json.loads((tmp_path / "cal" / "model.json").read_text())
    assert {r["config"] for r in d["outliers"]} == case.bad_configs


def test_calibrate_command_not_converged_exits_4_unless_allowed(tmp_path, exp8_robot, capsys):
    _, poses = _table(tmp_path, "none", 0)
    args = ["calibrate", "--robot", str(exp8_robot), "--poses", str(poses), "--out", str(tmp_path / "cal"),
            "--max-iter", "1"]
    assert main(args) == 4
    err = capsys.readouterr().err
    assert "did not converge" in err and "--allow-unconverged" in err and "Traceback" not in err
    assert json.loads((tmp_path / "cal" / "model.json").read_text())["converged"] is False
    assert main(args + ["--allow-unconverged"]) == 0
    assert "warning: method 'default' did not converge" in capsys.readouterr().err


def test_calibrate_command_checks_the_robust_options(tmp_path, exp8_robot, capsys):
    _, poses = _table(tmp_path, "none", 0)
    base = ["calibrate", "--robot", str(exp8_robot), "--poses", str(poses), "--out", str(tmp_path / "cal")]
    assert main(base + ["--outlier-threshold", "0"]) == 2
    assert "threshold" in capsys.readouterr().err
    assert not (tmp_path / "cal" / "model.json").exists()
    assert main(base + ["--loss", "tukey"]) == 2
    assert "invalid choice: 'tukey'" in capsys.readouterr().err


# -- the diagnosis -----------------------------------------------------------------------------
def test_diagnose_names_the_outliers_first_and_leaves_them_out():
    """The issue: a 20 mm row called "noise", a flipped row a hand-eye error."""
    case = make_case(ROBOT, "none", 0, 2)
    T = case.clean.T_0_K.copy()
    T[5] = corrupt(T[5], "20mm", np.random.default_rng(0))
    T[30] = corrupt(T[30], "flip", np.random.default_rng(1))
    table = case.clean.with_poses(T)
    cal = calibrate(ROBOT, table)
    d = diagnose(cal, table, sigma_pos_mm=0.02, sigma_rot_rad=5e-5)
    assert set(d.outliers.configs) == {"c05", "c30"}
    assert "c05" not in d.data.config and "c30" not in d.data.config
    text = d.table()
    first = text.splitlines()[0]
    assert first.startswith("Rows c") and "are outliers" in first
    assert "c05 (row 6)" in first and "c30 (row 31)" in first
    assert not any(s.name in ("handeye", "marker") for s in d.suggestions)
    # without the two rows the rest is clean: at the floor (measured 1.04x)
    assert d.floor_check.kind == "at floor"
    assert {r["config"] for r in d.to_json_dict()["outliers"]} == {"c05", "c30"}


def test_lab_command_not_converged_exits_4(tmp_path, exp8_robot, capsys):
    """Plain least squares with a flipped row does not converge in 100 iterations."""
    _, poses = _table(tmp_path, "flip", 1)
    rc = main(["-q", "lab", "--robot", str(exp8_robot), "--poses", str(poses), "--out", str(tmp_path / "lab"),
               "--loss", "linear", "--max-steps", "0", "--sigma-pos-mm", "0.02", "--sigma-rot-rad", "5e-5"])
    err = capsys.readouterr().err
    assert rc == 4 and "did not converge" in err and "--allow-unconverged" in err
    assert (tmp_path / "lab" / "model.json").exists()


# -- the pipeline ------------------------------------------------------------------------------
def test_pipeline_fails_on_an_unconverged_result_fit_only():
    from calib.utils.errors import NotConvergedError
    from pipeline.stages.identify import check_converged

    fits = [{"method": "default", "load_kg": 0.5, "converged": True, "message": "ok"},
            {"method": "iterative", "load_kg": 0.5, "converged": False, "message": "max_iter"},
            {"method": "default", "load_kg": None, "converged": False, "message": "stopped after 100"}]
    with pytest.raises(NotConvergedError, match="default fit at the joint payload fit did not converge"):
        check_converged("default", fits, allow=False)
    warnings = check_converged("default", fits, allow=True)
    assert len(warnings) == 2 and "iterative fit at 0.5 kg" in warnings[0]
    # a compared method that does not converge is part of the comparison, not a failure
    assert check_converged("default", fits[:2], allow=False) == ["the iterative fit at 0.5 kg did not "
                                                                "converge (max_iter)"]


def test_suspect_vision_flags_reach_the_identification():
    from handeye.poses_cam import CamPose, PosesCam
    from pipeline.stages.poses import vision_flags

    case = make_case(ROBOT, "none", 0, 0)

    def row(c, flags):
        return CamPose(c, 1, "marker-1", np.eye(4), np.zeros(3), 0.0, 3, flags, 0)

    pc = PosesCam("poses_cam.csv", (row("c01", ("flip-corrected",)),
                                    row("c02", ("ambiguous-pose", "partial")),
                                    row("c03", ("pose-mean-mismatch",))))
    assert vision_flags(case.clean, pc) == {"c02": "vision flag ambiguous-pose",
                                            "c03": "vision flag pose-mean-mismatch"}


def test_a_bad_point_row_is_flagged_alone():
    """Point rows (3 components, h6's point tables) are measurements of their own: a 5 mm
    error on one tool point leaves the configuration's other points in the fit."""
    from test_points import ROBOT as TIAGO_ARM
    from test_points import perturbed_urdf, simulated_points

    q = TIAGO_ARM.random_configurations(60, rng=1, margin=0.05)
    clean = simulated_points(perturbed_urdf(7), q, 0.05, 2)
    T = clean.T_0_K.copy()
    i = 3 * 10 + 1  # configuration c010, tool point "2"
    T[i, :3, 3] += [3.0, 4.0, 0.0]
    bad = clean.with_poses(T)
    model = build_model(TIAGO_ARM, None, chebyshev=False, geometry="full", data=clean)
    assert calibrate(TIAGO_ARM, clean, model=model, reduce=True).outliers.rows == ()
    out = calibrate(TIAGO_ARM, bad, model=model, reduce=True).outliers
    assert out.configs == ["c010/2"] and out.rows[0].dof == 3
    assert out.rows[0].pos_mm == pytest.approx(5.0, abs=0.3)
