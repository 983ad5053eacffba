"""The lab's choice on small sets (calib/lab/cv.py) and its readable console output.

A planted backlash on joint 5 of the paper's 8-joint arm, 60 configurations (the small-set
case): repeated grouped CV with the one-standard-error rule must add it, and nothing on a
clean set; the choice is deterministic for a seed; the console lines of `lab` and
`diagnose` are at most 160 characters and the lab's model replays in `calibrate
--effects-from lab.json`.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from calib import Calibration, save_robot, write_pose_table
from calib.effects.spec_text import short_spec
from calib.lab.cv import config_folds, select_by_cv
from elastocal.cli import main
from synthetic_images.planted import planted_dataset

MAX_LINE = 160


@pytest.fixture(scope="module")
def small():
    return planted_dataset("backlash", k=8, joints=5, n=60, seed=3, signature_mm=0.2)


def test_folds_group_configurations_and_are_seeded(small):
    poses = small.poses
    folds = config_folds(poses, 5, 2, seed=1)
    assert len(folds) == 2 and all(len(r) == 5 for r in folds)
    for split in folds:
        rows = np.concatenate(split)
        assert np.array_equal(np.sort(rows), np.arange(poses.n))  # a partition
        assert max(map(len, split)) - min(map(len, split)) <= 1
    assert not all(np.array_equal(a, b) for a, b in zip(folds[0], folds[1]))  # repeats differ
    again = config_folds(poses, 5, 2, seed=1)
    assert all(np.array_equal(a, b) for r, s in zip(folds, again) for a, b in zip(r, s))


@pytest.mark.slow
def test_cv_adds_the_planted_effect_and_not_more(small):
    """Backlash of joint 5 among three candidates: added (won most folds; measured 100 %),
    its CV error more than one paired SE below the start's (measured 0.054 against 0.147
    mm; threshold 0.7x); a second step adds nothing (gravity:joints=3 wins 60 % of the
    folds there, but by 0.001 mm, within one SE)."""
    cands = ["backlash:joints=5", "backlash:joints=2", "gravity:joints=3"]
    sel = select_by_cv(small.robot, small.poses, geometry_levels=("full",), candidates=cands,
                       repeats=2, chebyshev=True, max_steps=2, loss="linear")
    assert sel.chosen.effects == ("backlash:joints=5",)
    assert sel.chosen.cv_rms_mm < 0.7 * sel.start.cv_rms_mm
    step = sel.choices[1]
    assert step.key(step.chosen) == "backlash:joints=5" and step.wins["backlash:joints=5"] >= 0.7
    assert sel.effect_frequencies()["backlash:joints=5"] >= 0.7
    d = sel.to_dict()
    assert d["chosen"]["effects"] == ["backlash:joints=5"] and "one-standard-error" in d["method"]
    assert len(sel.choices) == 3 and sel.choices[2].chosen == 0  # the second step keeps it


def test_cv_keeps_the_start_on_clean_data_and_is_deterministic():
    """Clean data: no candidate is added (the start is returned, never a worse model), and
    the same seed gives the same fold errors."""
    ds = planted_dataset("none", k=8, n=60, seed=5)
    kw = dict(geometry_levels=("full",), candidates=["backlash:joints=5", "gravity:joints=3"],
              repeats=2, chebyshev=True, max_steps=1, loss="linear")
    sel = select_by_cv(ds.robot, ds.poses, **kw)
    assert sel.chosen.effects == ()
    assert sel.chosen.cv_rms_mm == sel.start.cv_rms_mm
    again = select_by_cv(ds.robot, ds.poses, **kw)
    assert all(np.array_equal(a.fold_mse_mm2, b.fold_mse_mm2)
               for a, b in zip(sel.choices[-1].scores, again.choices[-1].scores))


def test_short_spec():
    long = "harmonic:joints=3:harmonics=2+:start=0.00012345678901"
    assert short_spec(long) == "harmonic:joints=3:harmonics=2+"
    assert short_spec("lookup:joints=1:variable=q5:knots=0.1234567+0.2+0.3") == "lookup:joints=1:variable=q5"
    assert short_spec("gravity:masses_kg=1.2345678+3.3:com_mm=1+2+3") == "gravity"
    assert len(short_spec("x:joints=" + "+".join(str(i) for i in range(80)))) == 60


def _long_lines(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if len(ln) > MAX_LINE]


@pytest.mark.slow
def test_console_lines_and_replay(tmp_path, capsys):
    """`lab --selection cv` and `diagnose` on the small case: every console line at most 160
    characters, lab.json holds the machine specs, and `calibrate --effects-from lab.json`
    gives the lab's model back (the same effects; in-sample RMS within 1 %: the same fit
    from another start). The lab starts with backlash of joint 5 (``--effects``): the
    model leaves out the arm's compliance, which hides the planted backlash from the
    screen, and the replay must carry an effect."""
    small = planted_dataset("backlash", k=8, joints=5, n=60, seed=3, signature_mm=1.0)
    save_robot(tmp_path / "robot.toml", small.robot)
    write_pose_table(tmp_path / "poses.csv", small.poses)
    common = ["--robot", str(tmp_path / "robot.toml"), "--poses", str(tmp_path / "poses.csv")]
    capsys.readouterr()
    # without the Chebyshev term (40 parameters, not 162): fast; the misfit it leaves (the
    # arm's compliance) is what a real arm shows too
    assert main(["lab", *common, "--out", str(tmp_path / "lab"), "--selection", "cv", "--repeats", "1",
                 "--geometry", "full", "--no-chebyshev", "--effects-tried", "backlash",
                 "--effects", "backlash:joints=5", "--max-steps", "1", "--loss", "linear"]) == 0
    out = capsys.readouterr()
    assert not _long_lines(out.out), _long_lines(out.out)
    assert "backlash:joints=" in out.out and "effects-from" in out.out
    # the diagnosed model is named as the CV's choice, not as a "start" of internal terms
    assert "step 0: chosen by CV: full + backlash:joints=" in out.out and "chebyshev:order" not in out.out
    report = (tmp_path / "lab" / "lab.md").read_text()
    assert "Chosen by repeated cross-validation: full + backlash" in report
    lab = json.loads((tmp_path / "lab" / "lab.json").read_text())
    short = lab["replay"]["short"]
    assert short == lab["cv_selection"]["chosen"]["effects"]  # the starting effect, maybe merged
    assert len(short) == 1 and short[0].startswith("backlash:joints=") and "5" in short[0]
    assert lab["replay"]["geometry"] == "full" and lab["replay"]["chebyshev"] is False
    assert main(["-q", "calibrate", *common, "--out", str(tmp_path / "cal"), "--loss", "linear",
                 "--effects-from", str(tmp_path / "lab" / "lab.json")]) == 0
    a = Calibration.load(tmp_path / "cal" / "model.json")
    b = Calibration.load(tmp_path / "lab" / "model.json")
    assert [e.spec() for e in a.model.effects] == [e.spec() for e in b.model.effects]
    ra, rb = (float(c.residuals_after["pos_rms_mm"]) for c in (a, b))
    assert ra == pytest.approx(rb, rel=0.01)
    # diagnose the start model (full geometry, no backlash): a suggestion, printed short
    assert main(["-q", "calibrate", *common, "--out", str(tmp_path / "cal0"), "--geometry", "full",
                 "--no-chebyshev"]) == 0
    capsys.readouterr()
    assert main(["diagnose", "--model", str(tmp_path / "cal0" / "model.json"), "--poses",
                 str(tmp_path / "poses.csv"), "--json", str(tmp_path / "d.json")]) == 0
    out = capsys.readouterr().out
    assert not _long_lines(out), _long_lines(out)
    assert "Add " in out and "diagnosis.json" in out  # a suggestion, by short name
    assert "--effects " not in out


def test_effects_from_bad_file(tmp_path, capsys):
    bad = tmp_path / "x.json"
    bad.write_text(json.dumps({"foo": 1}))
    ds = planted_dataset("none", k=8, n=20, seed=1)
    save_robot(tmp_path / "robot.toml", ds.robot)
    write_pose_table(tmp_path / "poses.csv", ds.poses)
    rc = main(["-q", "calibrate", "--robot", str(tmp_path / "robot.toml"), "--poses",
               str(tmp_path / "poses.csv"), "--out", str(tmp_path / "cal"), "--effects-from", str(bad)])
    err = capsys.readouterr().err
    assert rc != 0 and "x.json" in err and "Traceback" not in err
    assert not (tmp_path / "cal").exists()


@pytest.mark.slow
def test_tiago_training_only_choice():
    """The real TIAGo session alone (37 postures; 11-26 never seen), full geometry, the two
    candidates the whole list ends with (bench_tiago runs them all, 3 repeats): both added
    (arm_6's load friction and gravity compliance), the CV error 2.40 against 4.40 mm
    (threshold 0.6x), 11-26 point BL 2.189 mm (threshold 2.26, 3 % above; the acceptance:
    2.5 mm; plain full geometry 4.17 mm)."""
    from elastocal.worlds.tiago import load, score

    robot, train, validation = load()
    sel = select_by_cv(robot, train, geometry_levels=("full",), repeats=1, max_steps=2,
                       candidates=["load-friction:joints=7", "gravity:joints=7"])
    assert set(sel.chosen.effects) == {"load-friction:joints=7", "gravity:joints=7"}
    assert sel.chosen.cv_rms_mm < 0.6 * sel.start.cv_rms_mm
    assert score(sel.final, train, validation)[1] < 2.26


def test_cv_lines_keep_long_labels_apart_within_160_characters():
    """Two models whose labels share their first 58 characters (the old fixed cut) are told
    apart in the printed lines, and no line exceeds 160 characters."""
    from calib.lab.cv import CVChoice, CVScore, CVSelection

    base = ("load-friction:joints=7", "gravity:joints=7")
    a = CVScore("full", base + ("backlash:joints=5",), 46, np.full((3, 5), 4.1), 1.0)
    b = CVScore("full", base + ("backlash:joints=6",), 46, np.full((3, 5), 4.4), 1.0)
    assert a.label[:58] == b.label[:58]
    huge = CVScore("full", base + ("lookup:joints=4:variable=q7",) * 6, 90, np.full((3, 5), 5.0), 1.0)
    choice = CVChoice("effect", (a, b, huge), 0, {}, "kept", ("a", "b", "huge"))
    lines = CVSelection([choice], None, 3, 5, 0).lines()
    assert max(len(x) for x in lines) <= 160
    assert any(a.label in x for x in lines) and any(b.label in x for x in lines)
    assert any("..." in x for x in lines)  # the too-long label is cut, visibly
