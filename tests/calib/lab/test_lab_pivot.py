"""The lab's test for a measuring-side turn (calib/lab/pose_noise_check.py) on worlds with
truth (elastocal/worlds/pivot_world.py, 23 postures of the UR10 as the real session has):
silent without a turn, named with a planted one, in the lab's default selection for a
URDF robot (repeated CV over the geometry levels, no Chebyshev term)."""

import pytest

from calib.lab.loop import run_lab
from calib.lab.pose_noise_check import finding_lines
from elastocal.worlds.pivot_world import make_independent_world, make_world
from elastocal.worlds.ur10 import load


def _lab(table):
    robot, _ = load()
    return run_lab(robot, table, selection="cv", chebyshev=False)


@pytest.mark.slow
def test_lab_silent_without_a_turn():
    """Independent noise (1, 1, 3 mm; 4, 4, 1 mrad): measured p 0.21 on the richest model
    tried (full + gravity:joints=4, 31 parameters; the lab keeps the registration); the
    threshold is 1e-3, the test allows 0.01."""
    lab = _lab(make_independent_world(23, 3).table)
    assert lab.pose_noise is not None and not lab.pose_noise["named"]
    assert lab.pose_noise["p_value"] > 0.01
    assert finding_lines(lab.pose_noise) == []


@pytest.mark.slow
def test_lab_names_a_planted_turn():
    """3.4 mrad per axis about (20, -30, 450) mm, 1 mm at the point (the UR10's size).
    Measured: tested on the full geometry (30 parameters), p 2.5e-4 (no null draw as high),
    the point 360 mm away (the full geometry pulls it towards the camera)."""
    lab = _lab(make_world(23, 3, sigma_turn_rad=3.4e-3, sigma_pos_mm=1.0).table)
    check = lab.pose_noise
    assert check["named"] and check["n_params"] >= max(s.n_params for s in lab.steps)
    lines = finding_lines(check)
    assert lines and all(len(line) <= 160 for line in lines)
    assert "no robot model removes" in " ".join(lines)
    assert 250 < check["distance_mm"] < 550


def test_finding_lines_stay_within_160_characters_with_a_long_model_label():
    """The finding's lines with the longest model label the lab prints (cut at 90): every
    line <= 160 characters (a 50-character label made a 196-character line before)."""
    from calib.lab.pose_noise_check import finding_lines

    check = {"named": True, "pivot_mm": [29.0, -18.0, 430.0], "distance_mm": 431.0, "distance_std_mm": 38.0,
             "p_value": 2.5e-4, "draws": 4000, "sigma_turn_noise_rad": 3.7e-3, "rows": 23,
             "model": "full + load-friction:joints=6+7 + gravity:joints=4+7 + backlash:joints=1+2+3 "
                      "+ harmonic:joints=3",
             "n_params": 130, "share": 0.66, "null_share_p99": 0.17, "turn_mm": 2.28, "floor_mm": 3.02}
    lines = finding_lines(check)
    assert lines and max(len(x) for x in lines) <= 160, [len(x) for x in lines]
