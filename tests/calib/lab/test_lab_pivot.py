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
