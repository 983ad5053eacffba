"""Compensation on the simulator: commands from the identified model, sent to the true
robot (the simulator's separate implementation), land on the targets; classified vs full;
the `elastocal compensate` command and its bad inputs."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from calib import Model, calibrate, paper12_robot
from calib.design.compensation import compensate, split_parameters
from calib.effects import Chebyshev, Effect, Param
from calib.robot.nominal import save_robot
from calib.tables.posetable import PoseTable, read_pose_table, write_pose_table
from calib.utils import se3
from elastocal.cli import main
from synthetic_images.truth import paper12_truth, random_truth


def _configs(q, load=0.0):
    q = np.atleast_2d(q)
    return PoseTable(config=[f"t{i}" for i in range(len(q))], seq=np.arange(1, len(q) + 1),
                     q_rad=q, load_kg=np.full(len(q), float(load)))


@pytest.fixture(scope="module")
def paper_world():
    """Paper's k=12 truth, noise-free calibration on 60 random configurations, and 150
    targets: the nominal robot's poses at random commands (what a controller would send)."""
    robot = paper12_robot()
    truth = paper12_truth(robot)
    rng = np.random.default_rng(0)
    cal = calibrate(robot, truth.pose_table(_configs(robot.random_configurations(60, rng))))
    q_nom = robot.random_configurations(150, rng, margin=0.15)
    targets = _configs(q_nom).with_poses(robot.fk(q_nom))
    return robot, truth, cal, targets


def _true_errors(truth, targets, q_cmd):
    e = se3.pose_error(targets.T_0_K, truth.flange_poses(_configs(q_cmd)))
    return np.linalg.norm(e[:, :3], axis=1), np.linalg.norm(e[:, 3:], axis=1)


def test_split_parameters_reads_the_classes(paper_world):
    _, truth, cal, _ = paper_world
    geo, z0, cheb, ignored = split_parameters(cal.model, cal.params)
    np.testing.assert_allclose(geo[:, 0], truth.d_alpha_rad, atol=1e-9)
    np.testing.assert_allclose(geo[:, 1], truth.d_a_mm, atol=1e-7)
    np.testing.assert_allclose(geo[:, 3], truth.d_d_mm, atol=1e-7)
    np.testing.assert_allclose(z0, truth.z0_rad, atol=1e-9)
    assert cheb is not None and ignored == []


def test_compensation_reaches_targets_on_the_true_robot(paper_world):
    _, truth, cal, targets = paper_world
    unc, _ = _true_errors(truth, targets, targets.q_rad)
    cls = compensate(cal, targets, method="classified")
    full = compensate(cal, targets, method="full")
    both = cls.ok & full.ok
    assert both.mean() > 0.95
    e_cls, r_cls = _true_errors(truth, targets, cls.q_cmd_rad)
    e_full, r_full = _true_errors(truth, targets, full.q_cmd_rad)
    # classified (paper Step 6): 238-249x better than sending the nominal commands
    # (median 0.11-0.12 mm against 28 mm, calibration seeds 0-2); bound 2x below that
    assert np.median(e_cls[both]) < np.median(unc[both]) / 120
    # full IK on the complete model lands at the IK tolerance (1e-8 mm, 1e-10 rad; measured
    # max 9.6e-9 mm, 9.9e-11 rad); bounds 2x the tolerance
    assert np.max(e_full[both]) < 2e-8 and np.max(r_full[both]) < 2e-10
    assert np.median(e_full[both]) < 1e-6 * np.median(e_cls[both])  # measured 1.3e-8
    # what the model predicts for its commands is what the true robot does
    np.testing.assert_allclose(cls.model_pos_err_mm[both], e_cls[both], atol=1e-5)
    assert np.all(np.isin(cls.status, ["ok", "command outside joint limits",
                                       "unreachable within joint limits", "not converged",
                                       "not reached: stuck at a singular configuration "
                                       "(workspace boundary?)"]))
    assert np.all(cal.robot.within_limits(full.q_cmd_rad))


def test_compensation_with_several_loads():
    from calib.design.multiload import calibrate_multiload

    robot = paper12_robot()
    truth = random_truth(robot, np.random.default_rng(4), elastic_per_kg=0.002)
    rng = np.random.default_rng(1)
    tables = [truth.pose_table(_configs(robot.random_configurations(60, rng), m))
              for m in (0.0, 1.0)]
    ml = calibrate_multiload(robot, tables)
    q_nom = robot.random_configurations(60, rng, margin=0.15)
    targets = _configs(q_nom, 0.5).with_poses(robot.fk(q_nom))
    res = compensate(ml, targets, method="full")
    assert res.ok.mean() > 0.95
    e = se3.pose_error(targets.T_0_K, truth.flange_poses(_configs(res.q_cmd_rad, 0.5)))
    assert np.max(np.linalg.norm(e[res.ok, :3], axis=1)) < 1e-5
    with pytest.raises(Exception, match="outside the measured loads"):
        compensate(ml, targets, load_kg=2.0)
    # a single-load model refuses another load instead of silently using wrong elasticity
    with pytest.raises(Exception, match="identified at 0 kg"):
        compensate(calibrate(robot, tables[0]), targets)


# ------------------------------------------------------------------------------ CLI
@pytest.fixture(scope="module")
def cli_files(tmp_path_factory, paper_world):
    robot, truth, cal, targets = paper_world
    d = tmp_path_factory.mktemp("comp")
    save_robot(d / "robot.toml", robot)
    cal.save(d / "model" / "model.json")
    write_pose_table(d / "targets.csv", targets.subset(np.arange(20)))
    return d


def test_cli_compensate_writes_commands_and_status(cli_files, paper_world, capsys):
    _, truth, _, _ = paper_world
    d = cli_files
    rc = main(["compensate", "--model", str(d / "model" / "model.json"), "--targets",
               str(d / "targets.csv"), "--out", str(d / "cmd.csv"), "--method", "full",
               "--allow-unreachable"])
    assert rc == 0
    cmd = read_pose_table(d / "cmd.csv", k=12, require_poses=False)
    tg = read_pose_table(d / "targets.csv", k=12)
    assert cmd.config == tg.config and np.array_equal(cmd.seq, tg.seq)
    status = (d / "cmd_status.csv").read_text().splitlines()
    assert status[0].startswith("config,seq,ok,status") and len(status) == 21
    ok = np.array([line.split(",")[2] == "1" for line in status[1:]])
    e = se3.pose_error(tg.T_0_K, truth.flange_poses(cmd))
    assert np.max(np.linalg.norm(e[ok, :3], axis=1)) < 1e-5
    assert "full compensation of 20 targets" in capsys.readouterr().out


def _fails(argv, capsys, out):
    rc = main(argv)
    err = capsys.readouterr().err.strip()
    assert rc != 0
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()
    return err


def test_cli_compensate_bad_input(cli_files, tmp_path, capsys):
    d = cli_files
    model = str(d / "model" / "model.json")
    out = tmp_path / "cmd.csv"
    err = _fails(["compensate", "--model", str(tmp_path / "nope.json"), "--targets",
                  str(d / "targets.csv"), "--out", str(out)], capsys, out)
    assert "nope.json" in err and "not found" in err
    # wrong joint count
    t8 = _configs(np.zeros((3, 8))).with_poses(np.tile(np.eye(4), (3, 1, 1)))
    write_pose_table(tmp_path / "t8.csv", t8)
    err = _fails(["compensate", "--model", model, "--targets", str(tmp_path / "t8.csv"),
                  "--out", str(out)], capsys, out)
    assert "8 joint columns" in err and "12 joints" in err
    # an unreachable target is named by row
    tg = read_pose_table(d / "targets.csv", k=12)
    T = tg.T_0_K.copy()
    T[2, :3, 3] = [3000.0, 0.0, 0.0]
    write_pose_table(tmp_path / "far.csv", tg.with_poses(T))
    err = _fails(["compensate", "--model", model, "--targets", str(tmp_path / "far.csv"),
                  "--out", str(out)], capsys, out)
    assert "row 3" in err and "cannot be reached" in err
    # a load the single-load model was not identified at
    err = _fails(["compensate", "--model", model, "--targets", str(d / "targets.csv"),
                  "--out", str(out), "--load-kg", "1.5"], capsys, out)
    assert "identified at 0 kg" in err
    # targets without poses
    write_pose_table(tmp_path / "noposes.csv", tg.with_poses(None))
    err = _fails(["compensate", "--model", model, "--targets", str(tmp_path / "noposes.csv"),
                  "--out", str(out)], capsys, out)
    assert "x_mm" in err


def test_rough_seeds_with_nominal_ik(paper_world):
    _, truth, cal, targets = paper_world
    sub = targets.subset(np.arange(30))
    rough = replace(sub, q_rad=np.clip(sub.q_rad + 0.3, cal.robot.min_rad, cal.robot.max_rad))
    res = compensate(cal, rough, method="full", nominal_ik=True)
    assert res.ok.mean() > 0.9
    e, _ = _true_errors(truth, rough, res.q_cmd_rad)
    assert np.max(e[res.ok]) < 1e-5
    # corrections are measured from the nominal IK solution: as small as with exact seeds
    exact = compensate(cal, sub, method="full")
    assert (np.median(np.abs(res.correction_rad[res.ok]))
            < 1.5 * np.median(np.abs(exact.correction_rad[exact.ok])))


class _Backlash(Effect):
    """Test-only direction-dependent joint error (needs the measurement order)."""

    name = "test_backlash"
    needs = ("seq",)

    def __init__(self, joints=(2, 5)):
        self.joints = joints

    def parameters(self, robot):
        return [Param(f"j{j}.b_rad", "rad") for j in self.joints]

    def mdh_offsets(self, robot, data, p):
        d = data.approach_direction()
        off = np.zeros((data.n, robot.k, 4))
        for i, j in enumerate(self.joints):
            off[:, j - 1, 2] = p[i] * d[:, j - 1]
        return off


def test_full_compensation_handles_order_dependent_effects():
    robot = paper12_robot()
    model = Model(robot, [Chebyshev(order=2), _Backlash()])
    rng = np.random.default_rng(3)
    p = rng.uniform(-0.003, 0.003, model.n_params)
    p[model.index("test_backlash.j2.b_rad")] = 0.01
    p[model.index("test_backlash.j5.b_rad")] = -0.01
    q = robot.random_configurations(40, rng, margin=0.15)
    tab = _configs(q)
    targets = tab.with_poses(model.predict(p, tab))  # the model is the truth here
    seeds = replace(targets, q_rad=q + rng.normal(scale=0.01, size=q.shape))
    full = compensate((model, p), seeds, method="full")
    cls = compensate((model, p), seeds, method="classified")
    assert any("test_backlash" in n for n in cls.notes)
    assert full.ok.mean() > 0.9
    got = model.predict(p, replace(tab, q_rad=full.q_cmd_rad))
    e = se3.pose_error(got, targets.T_0_K)
    assert np.max(np.linalg.norm(e[full.ok, :3], axis=1)) < 1e-6
    assert np.median(full.model_pos_err_mm) < 1e-3 * np.median(cls.model_pos_err_mm)
