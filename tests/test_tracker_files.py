"""Synthetic tracker files (synthetic_images/tracker.py) and their reader (handeye/trackerfile.py)."""

from __future__ import annotations

import csv
import json
import math
import shutil

import numpy as np
import pytest

from calib.utils import se3
from calib.utils.errors import InputError
from calib.utils.fileio import read_json
from handeye.markerframe import fit_marker_frame
from handeye.trackerfile import TrackerNoise, read_tracker
from synthetic_images.tracker import setup_configurations, write_tracker_files
from synthetic_images.world import default_world


@pytest.fixture(scope="module")
def world():
    return default_world(0, kind="clean")


@pytest.fixture(scope="module")
def written(world, tmp_path_factory):
    d = tmp_path_factory.mktemp("trk")
    info = write_tracker_files(world, d, np.random.default_rng(3))
    return d, info


def test_sigma_rule():
    n = TrackerNoise()
    # MPE 15 um + 5 um/m, read as 2 sigma: 10 um at 1 m, 12.5 um at 2 m
    assert n.sigma_mm([[1000.0, 0, 0]])[0] == pytest.approx(0.010)
    assert n.sigma_mm([[0, 2000.0, 0]], n_readings=4)[0] == pytest.approx(0.0125 / 2)
    assert TrackerNoise(sigma_um=3.0).sigma_mm([[5.0, 0, 0]])[0] == pytest.approx(0.003)


def test_setup_plan(world):
    plan = setup_configurations(world)
    plan2 = setup_configurations(world)
    assert np.array_equal(plan.configs.q_rad, plan2.configs.q_rad)  # deterministic
    assert plan.setup_config in plan.camera.config  # marker-1 seen at the set-up
    k = world.robot.k
    q0 = plan.configs.q_rad[plan.configs.config.index(plan.setup_config)]
    for j, ids in plan.sweeps.items():
        Q = np.array([plan.configs.q_rad[plan.configs.config.index(c)] for c in ids])
        moved = np.any(np.abs(Q - q0) > 1e-12, axis=0)
        assert moved.tolist() == [i == j - 1 for i in range(k)]
        assert np.all(np.diff(Q[:, j - 1]) > 0)  # listed in increasing angle
        assert world.robot.within_limits(Q).all()


def test_written_files_read_back(world, written):
    d, info = written
    t = read_tracker(d / "tracker", k=world.robot.k, markers=world.markers)
    plan = info["plan"]
    assert t.configs.config == plan.configs.config
    assert set(t.camera_configs) == set(plan.camera.config)
    assert {s.joint for s in t.sweeps} == {8, 7}
    assert t.smr_radius_mm == pytest.approx(6.35)
    # marker-1 at every configuration, marker-2 once, nests everywhere
    assert all(t.has(c, "marker-1") for c in t.configs.config)
    assert [c for (c, g) in t.points if g == "marker-2"] == [t.setup_config]
    assert len(t.targets_on(7, "nest")) == 4 and len(t.targets_on(6, "nest")) == 4
    truth = read_json(d / "truth" / "tracker_truth.json")
    assert np.allclose(truth["T_L_0"], world.T_L_0)


def test_touches_fit_the_true_marker_pose(world, written):
    """The synthetic touches are where the plate is: the fitted pose agrees with the true
    one within its uncertainty (chi-square over all configurations)."""
    d, _ = written
    t = read_tracker(d / "tracker", k=world.robot.k, markers=world.markers)
    truth = read_json(d / "truth" / "tracker_truth.json")
    chi2, n = 0.0, 0
    for c in t.configs.config:
        f = fit_marker_frame(t.points[(c, "marker-1")], t.targets["marker-1"].plate_size_mm,
                             t.smr_radius_mm, t.sigma_mm(c, "marker-1"))
        e = se3.pose_error(np.asarray(truth["T_L_m1"][c]), f.T_L_m)
        chi2 += e @ np.linalg.solve(f.cov, e)
        n += 6
        assert f.rms_mm / t.sigma_mm(c, "marker-1") == pytest.approx(1.0, abs=0.2)
    assert 0.6 < chi2 / n < 1.5
    # nests: the truth positions with the averaged-reading noise
    name = t.targets_on(7, "nest")[0]
    p = t.points[(t.setup_config, name)]["centre"][0]
    s = t.noise.sigma_mm(p[None], 100)[0]
    assert np.linalg.norm(p - truth["nests_L"][name][t.setup_config]) < 6 * s


def _copy(src, dst):
    shutil.copytree(src / "tracker", dst / "tracker")
    return dst / "tracker"


def _edit_json(folder, fn):
    meta = json.loads((folder / "tracker.json").read_text())
    fn(meta)
    (folder / "tracker.json").write_text(json.dumps(meta))


def _edit_rows(folder, fn):
    p = folder / "touches.csv"
    rows = list(csv.reader(p.open()))
    rows = fn(rows)
    with p.open("w", newline="") as f:
        csv.writer(f).writerows(rows)


@pytest.mark.parametrize("case, pattern", [
    ("version", "unsupported version"),
    ("unknown_key", "unknown key"),
    ("no_sweeps", "missing key 'sweeps'"),
    ("sweep_other_joint", "differs from the set-up configuration in joint"),
    ("sweep_without_setup", "must include the set-up configuration"),
    ("bad_target", "not declared in tracker.json"),
    ("bad_feature", "does not fit nest target"),
    ("bad_config", "is not in the tracker configurations"),
    ("bad_number", "is not a number"),
    ("unknown_column", "unknown column"),
    ("marker_role", "not a marker role"),
])
def test_bad_tracker_files(world, written, tmp_path, case, pattern):
    src, _ = written
    f = _copy(src, tmp_path)
    if case == "version":
        _edit_json(f, lambda m: m.update(version=2))
    elif case == "unknown_key":
        _edit_json(f, lambda m: m.update(smr_radius=6.35))
    elif case == "no_sweeps":
        _edit_json(f, lambda m: m.pop("sweeps"))
    elif case == "sweep_other_joint":
        _edit_json(f, lambda m: m["sweeps"][0]["configs"].append(m["sweeps"][1]["configs"][0]))
    elif case == "sweep_without_setup":
        _edit_json(f, lambda m: m["sweeps"][0]["configs"].remove(m["setup_config"]))
    elif case == "marker_role":
        _edit_json(f, lambda m: m["targets"].update({"marker-9": {"kind": "marker", "link": 8}}))
    else:
        def edit(rows):
            r = rows[5]
            if case == "bad_target":
                r[1] = "marker-3"
            elif case == "bad_feature":
                i = next(i for i, x in enumerate(rows) if x[1].startswith("nest"))
                rows[i][2] = "face"
            elif case == "bad_config":
                r[0] = "nowhere"
            elif case == "bad_number":
                r[3] = "1.2.3"
            elif case == "unknown_column":
                rows[0][6] = "readings"
            return rows
        _edit_rows(f, edit)
    with pytest.raises(InputError, match=pattern) as e:
        read_tracker(f, k=world.robot.k, markers=world.markers)
    assert "tracker" in str(e.value)  # names the file


def test_missing_folder_and_joint_count(world, written, tmp_path):
    with pytest.raises(InputError, match="tracker folder not found"):
        read_tracker(tmp_path / "nope")
    src, _ = written
    with pytest.raises(InputError, match="joint columns"):
        read_tracker(src / "tracker", k=7)


def test_distance_dependent_noise(world, written):
    """Sigma grows with the distance from the tracker (15 um + 5 um/m over 2)."""
    src, _ = written
    t = read_tracker(src / "tracker", k=world.robot.k)
    p = t.points[(t.setup_config, "marker-1")]["face"]
    d_m = np.linalg.norm(p, axis=1).mean() / 1000
    assert t.sigma_mm(t.setup_config, "marker-1", "face") == pytest.approx(
        (15 + 5 * d_m) / 2e3, rel=0.02)
    assert math.isfinite(d_m) and 0.5 < d_m < 3
