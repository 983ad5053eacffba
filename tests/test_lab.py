"""The lab loop: two planted effects are found one after the other, the error falls to the
noise floor, the loop stops there; its files and the `elastocal lab` command."""

from __future__ import annotations

import json

import numpy as np
import pytest

from calib import Calibration, PoseTable, paper8_robot, save_robot, write_pose_table
from calib.lab.loop import run_lab
from elastocal.cli import main
from synthetic_images.planted import PlantedBacklash, PlantedHarmonic
from synthetic_images.truth import random_truth


@pytest.fixture(scope="module")
def two_effects():
    robot = paper8_robot()
    rng = np.random.default_rng(21)
    n = 200
    q = robot.random_configurations(n, rng)
    seq = rng.permutation(n)
    table = PoseTable(config=[f"c{i}" for i in range(n)], seq=seq, q_rad=q, time_s=8.0 * seq)
    truth = random_truth(robot, rng, hidden=[PlantedHarmonic(joints=3, harmonic=7, amplitude_rad=2.5e-4),
                                             PlantedBacklash(joints=6, deadband_rad=1e-3)])
    return robot, truth.pose_table(table, 0.02, 5e-5, rng)


def test_lab_finds_both_effects_and_stops_at_the_floor(two_effects, tmp_path):
    robot, poses = two_effects
    lab = run_lab(robot, poses, sigma_pos_mm=0.02, sigma_rot_rad=5e-5)  # the planted noise
    names = [s.added.split(":")[0] for s in lab.steps[1:]]
    assert sorted(names) == ["backlash", "harmonic"], [s.added for s in lab.steps]
    assert "joints=6" in lab.steps[names.index("backlash") + 1].added
    assert "joints=3" in lab.steps[names.index("harmonic") + 1].added
    h = [s.heldout_rms_mm for s in lab.steps]
    assert all(a > b for a, b in zip(h, h[1:])), h
    assert h[-1] <= 1.3 * lab.steps[-1].noise_floor_mm
    assert lab.stop_reason.startswith("at the noise floor"), lab.stop_reason
    assert all(s.noise_source == "given" for s in lab.steps)
    # files, atomically in one folder
    out = lab.save(tmp_path / "lab")
    js = json.loads((out / "lab.json").read_text())
    assert len(js["steps"]) == 3 and js["final_effects"] == list(lab.steps[-1].effects)
    md = (out / "lab.md").read_text()
    assert "| step |" in md and "error_fall.png" in md and lab.steps[1].added in md
    assert (out / "error_fall.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    final = Calibration.load(out / "model.json")
    assert [e.spec() for e in final.model.effects] == list(lab.steps[-1].effects)


def test_lab_without_independent_noise_never_claims_the_floor(two_effects):
    """The same data, no sigmas: the same effects are added, and the stop says that the
    residual alone cannot tell noise from structure."""
    robot, poses = two_effects
    lab = run_lab(robot, poses)
    assert sorted(s.added.split(":")[0] for s in lab.steps[1:]) == ["backlash", "harmonic"]
    assert lab.stop_reason.startswith("nothing significant left to add; no independent noise")
    assert "No independent noise estimate" in lab.steps[-1].verdict
    assert "at the noise floor" not in lab.to_markdown().lower()


def test_lab_step_limit_and_cli(two_effects, tmp_path, capsys):
    robot, poses = two_effects
    lab = run_lab(robot, poses, max_steps=1)
    assert len(lab.steps) == 2 and lab.stop_reason.startswith("step limit")
    save_robot(tmp_path / "robot.toml", robot)
    write_pose_table(tmp_path / "poses.csv", poses)
    rc = main(["-q", "lab", "--robot", str(tmp_path / "robot.toml"), "--poses", str(tmp_path / "poses.csv"),
               "--out", str(tmp_path / "out"), "--max-steps", "1"])
    assert rc == 0
    for f in ("model.json", "lab.json", "lab.md", "error_fall.png"):
        assert (tmp_path / "out" / f).is_file()
    rc = main(["lab", "--robot", str(tmp_path / "robot.toml"), "--poses", str(tmp_path / "poses.csv"),
               "--out", str(tmp_path / "bad"), "--max-steps", "-1"])
    assert rc == 2 and not (tmp_path / "bad").exists()
    assert capsys.readouterr().err.count("\n") == 1
