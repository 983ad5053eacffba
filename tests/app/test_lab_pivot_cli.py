"""The lab's default run on the real UR10 session, as a user runs it (`import-poses`, then
`lab` with no options): it keeps the registration, and names the measuring-side error that
stops a better model, the camera's pose errors turning about a point ahead of it, with its
size and held-out cost; lab.json holds the test."""

import json
from pathlib import Path

import pytest

from elastocal.cli import main

UR10 = Path(__file__).parents[1] / "data" / "ur10_handeye"
CHAIN = ["--robot", str(UR10 / "ur10_robot.urdf"), "--tip", "wrist_3_link"]


@pytest.mark.slow
def test_default_lab_names_the_pivot(tmp_path, capsys):
    poses = tmp_path / "poses.csv"
    assert main(["-q", "import-poses", str(UR10 / "calibration.csv"), *CHAIN, "--out", str(poses)]) == 0
    assert main(["lab", *CHAIN, "--points", str(poses), "--out", str(tmp_path / "lab")]) == 0
    out = capsys.readouterr().out
    assert "measuring side: pose errors turn about a point" in out
    assert "a measuring-side error no robot model removes" in out
    assert all(len(line) <= 160 for line in out.splitlines())
    lab = json.loads((tmp_path / "lab" / "lab.json").read_text())
    assert lab["replay"]["geometry"] == "registration"  # what the lab keeps (CV 4.068 mm)
    check = lab["pose_noise"]
    # measured: tested on the full geometry (30 parameters, the richest tried), no null draw
    # of 4000 as high (p 2.5e-4), 431 +/- 38 mm ahead, 6.5 mrad RMS, 2.28 mm per held-out
    # camera position from the turn alone (3.02 mm with the noise at the point)
    assert check["named"] and check["model"] == "full" and check["n_params"] == 30
    assert check["p_value"] <= 1 / 4001 + 1e-12
    assert 380 < check["distance_mm"] < 480 and check["pivot_mm"][2] > 0.9 * check["distance_mm"]
    assert 5.5e-3 < 3**0.5 * check["sigma_turn_noise_rad"] < 7.5e-3
    assert 2.0 < check["turn_mm"] < 2.6 and 2.7 < check["floor_mm"] < 3.4
    assert "The measuring side" in (tmp_path / "lab" / "lab.md").read_text()
