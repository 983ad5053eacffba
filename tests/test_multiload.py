"""Several payloads (paper Step 5) on simulator data with load-scaled elasticity: per-load
identification, averaging, interpolation to an unmeasured tool mass, range handling,
JSON round trip and the `elastocal multiload` command."""

from __future__ import annotations

import numpy as np
import pytest

from calib import calibrate, position_errors_mm
from calib.design.multiload import MultiLoadCalibration, calibrate_multiload, group_by_load
from calib.robot.nominal import paper8_robot
from calib.tables.posetable import PoseTable
from calib.utils.errors import InputError
from elastocal.cli import main
from synthetic_images.truth import random_truth

LOADS = (0.0, 0.5, 1.0, 1.5)


def _configs(q, load=0.0, start=0):
    q = np.atleast_2d(q)
    return PoseTable(config=[f"c{start + i}" for i in range(len(q))],
                     seq=np.arange(start, start + len(q)), q_rad=q,
                     load_kg=np.full(len(q), float(load)))


@pytest.fixture(scope="module")
def world():
    robot = paper8_robot()
    truth = random_truth(robot, np.random.default_rng(11), elastic_per_kg=0.003)
    rng = np.random.default_rng(0)
    parts = [truth.pose_table(_configs(robot.random_configurations(40, rng), m, 100 * i))
             for i, m in enumerate(LOADS)]
    poses = PoseTable(
        config=sum((p.config for p in parts), ()), seq=np.concatenate([p.seq for p in parts]),
        q_rad=np.vstack([p.q_rad for p in parts]),
        load_kg=np.concatenate([p.load_kg for p in parts]),
        T_0_K=np.concatenate([p.T_0_K for p in parts]))
    test_q = robot.random_configurations(300, np.random.default_rng(9))
    return robot, truth, poses, test_q


def test_interpolated_model_predicts_an_unmeasured_load(world):
    robot, truth, poses, test_q = world
    ml = calibrate_multiload(robot, poses)  # one table, grouped by load_kg
    assert ml.loads_kg.tolist() == list(LOADS)
    test = _configs(test_q, 0.75)
    T_true = truth.flange_poses(test)
    err = position_errors_mm(ml.predict(test), T_true)
    assert np.max(err) < 1e-6  # noise-free, elasticity linear in the load: exact
    p = ml.params_at(0.75)
    named = truth.named_parameters(0.75)
    for i, name in enumerate(ml.param_names):
        assert p[i] == pytest.approx(named[name], abs=1e-9)
    # the nearest measured load is clearly worse: the interpolation matters
    err_near = position_errors_mm(ml.calibration_at(0.5).predict(test), T_true)
    assert np.median(err_near) > 1e3 * np.median(err)
    # load-independent parameters are the same at every load (and averaged)
    ind = ~ml.load_dependent
    assert ind.sum() == 8 * 4  # z0, d_alpha, d_a, d_d per joint
    assert np.max(ml.load_independent_spread[ind]) < 1e-8


def test_noisy_loads_interpolate_better_than_the_nearest_load(world):
    robot, truth, poses, test_q = world
    noisy = [truth.pose_table(t, 0.02, 5e-5, rng=i) for i, t in enumerate(group_by_load(poses))]
    ml = calibrate_multiload(robot, noisy)
    test = _configs(test_q, 1.25)
    T_true = truth.flange_poses(test)
    e_int = np.median(position_errors_mm(ml.predict(test), T_true))
    e_near = np.median(position_errors_mm(ml.calibration_at(1.0).predict(test), T_true))
    assert e_int < 0.5 * e_near
    assert e_int < 0.2
    assert "spread over loads" in ml.describe()


def test_outside_the_range_and_round_trip(world, tmp_path):
    robot, truth, poses, test_q = world
    ml = calibrate_multiload(robot, poses)
    with pytest.raises(InputError, match="outside the measured loads"):
        ml.params_at(2.0)
    np.testing.assert_allclose(ml.params_at(2.0, outside="clamp"), ml.params_at(1.5))
    # elasticity is linear in the truth, so extrapolation is exact here
    test = _configs(test_q, 2.0)
    err = position_errors_mm(ml.predict(test, outside="extrapolate"), truth.flange_poses(test))
    assert np.max(err) < 1e-6
    p, note = ml.params_at(2.0, outside="extrapolate", return_note=True)
    assert "extrapolated" in note
    ml.save(tmp_path / "ml.json")
    back = MultiLoadCalibration.load(tmp_path / "ml.json")
    for m in (0.0, 0.3, 1.5):
        np.testing.assert_array_equal(back.params_at(m), ml.params_at(m))
    with pytest.raises(InputError, match="non-negative"):
        ml.params_at(-1.0)


def test_mixed_load_calibration_is_refused(world):
    robot, _, poses, _ = world
    cal = calibrate(robot, poses.subset(np.isin(poses.load_kg, [0.0, 0.5])))
    with pytest.raises(InputError, match="mixes"):
        MultiLoadCalibration.from_calibrations([cal])


def test_cli_multiload_and_compensate_at_a_load(world, tmp_path, capsys):
    from calib.tables.posetable import read_pose_table, write_pose_table

    robot, truth, poses, test_q = world
    paths = []
    for t in group_by_load(poses):
        d = tmp_path / f"m{t.load_kg[0]:g}"
        calibrate(robot, t).save(d / "model.json")
        paths.append(str(d / "model.json"))
    out = tmp_path / "ml.json"
    assert main(["multiload", "--models", *paths, "--out", str(out)]) == 0
    assert "4 loads in [0, 1.5] kg" in capsys.readouterr().out
    q = paper8_robot().random_configurations(10, np.random.default_rng(3), margin=0.15)
    targets = _configs(q, 0.75).with_poses(robot.fk(q))
    write_pose_table(tmp_path / "targets.csv", targets)
    cmd = tmp_path / "cmd.csv"
    rc = main(["compensate", "--multiload", str(out), "--targets", str(tmp_path / "targets.csv"),
               "--out", str(cmd), "--method", "full", "--allow-unreachable"])
    assert rc == 0
    c = read_pose_table(cmd, k=8, require_poses=False)
    assert np.all(c.load_kg == 0.75)
    status = np.array([ln.split(",")[2] == "1"
                       for ln in (tmp_path / "cmd_status.csv").read_text().splitlines()[1:]])
    err = position_errors_mm(truth.flange_poses(c), targets.T_0_K)
    assert status.mean() >= 0.9 and np.max(err[status]) < 1e-5
    capsys.readouterr()
    # a load outside the measured range: one line, non-zero exit, no output
    cmd2 = tmp_path / "cmd2.csv"
    rc = main(["compensate", "--multiload", str(out), "--targets", str(tmp_path / "targets.csv"),
               "--out", str(cmd2), "--load-kg", "3"])
    err_text = capsys.readouterr().err.strip()
    assert rc != 0 and not cmd2.exists() and len(err_text.splitlines()) == 1
    assert "outside the measured loads [0, 1.5] kg" in err_text
