"""The everyday hand-eye's camera poses as measuring-frame pose rows (handeye/pose_rows.py,
``handeye --pose-table``): their sigmas, and the robot's kinematic errors estimated with both
frames by ``calibrate`` on them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from calib.robot.urdf_convert import load_robot_description
from calib.utils import se3
from elastocal.cli import main
from handeye.pose_rows import row_sigmas

UR10 = Path(__file__).resolve().parents[1] / "data" / "ur10_handeye" / "ur10_robot.urdf"


def _perturbed(T, v, w):
    """``T exp([v, w])`` by elementary rotation/translation (first order in (v, w) is all
    the test needs; the exact SE(3) exponential is not the code under test)."""
    return T @ se3.make_T(se3.exp_so3(w), v)


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_row_sigmas_match_monte_carlo(setup):
    """The isotropic sigmas of a row (camera in board for eye-in-hand: the rotation error
    has the viewing distance as lever) against 20000 perturbed poses: within 3 %."""
    rng = np.random.default_rng(0)
    T = se3.make_T(se3.exp_so3(np.array([0.3, -0.2, 0.5])), np.array([30.0, -20.0, 500.0]))
    sd = np.array([0.1, 0.05, 0.08, 4e-4, 6e-4, 5e-4])
    cov = np.diag(sd**2)
    s_mm, s_rad = row_sigmas(setup, T[None], cov[None])
    xi = rng.normal(size=(20000, 6)) * sd
    Tp = np.array([_perturbed(T, x[:3], x[3:]) for x in xi])
    row = se3.inv(Tp) if setup == "eye-in-hand" else Tp
    p = row[:, :3, 3]
    mc = np.sqrt(np.mean(np.sum((p - p.mean(axis=0)) ** 2, axis=1)) / 3)
    assert s_mm[0] == pytest.approx(mc, rel=0.03)
    assert s_rad[0] == pytest.approx(np.sqrt(np.mean(sd[3:] ** 2)), rel=1e-9)
    if setup == "eye-in-hand":
        assert s_mm[0] > 2.5 * np.sqrt(np.mean(sd[:3] ** 2))  # the 500 mm lever dominates


def _world(tmp_path, n=30, seed=1):
    """A UR10 with joint offset errors (the commanded angle is not the real one), a camera
    on its flange and a board in the base: the board's pose in the camera from the
    URDF's nominal chain at the real angles, with 0.05 mm / 0.2 mrad noise."""
    robot = load_robot_description(UR10, None, "wrist_3_link")
    rng = np.random.default_rng(seed)
    q = rng.uniform(-1.2, 1.2, (n, robot.k))
    q[:, 1], q[:, 2] = rng.uniform(-2.0, -1.0, n), rng.uniform(0.8, 2.0, n)
    delta_rad = np.array([0.0, 3e-3, -2e-3, 2e-3, 0.0, 0.0])
    X = se3.make_T(se3.exp_so3(np.array([0.1, -0.05, 0.2])), np.array([10.0, 60.0, 90.0]))
    Z = se3.make_T(se3.exp_so3(np.array([3.1, 0.0, 0.3])), np.array([900.0, 100.0, -50.0]))
    T_cam_board = se3.inv(robot.fk(q + delta_rad) @ X) @ Z
    noise = np.concatenate([rng.normal(0, 0.05, (n, 3)), rng.normal(0, 2e-4, (n, 3))], axis=1)
    T_cam_board = np.array([_perturbed(T, e[:3], e[3:]) for T, e in zip(T_cam_board, noise)])
    cam, jt = tmp_path / "camera.csv", tmp_path / "joints.csv"
    cam.write_text("pose,x_mm,y_mm,z_mm,qw,qx,qy,qz\n" + "".join(
        f"p{i}," + ",".join(repr(float(v)) for v in (*T[:3, 3], *se3.quat_wxyz_from_matrix(T[:3, :3]))) + "\n"
        for i, T in enumerate(T_cam_board)))
    jt.write_text("pose," + ",".join(f"{j}_rad" for j in robot.joint_names) + "\n" + "".join(
        f"p{i}," + ",".join(repr(float(v)) for v in q[i]) + "\n" for i in range(n)))
    return cam, jt, delta_rad


def test_pose_table_gives_the_kinematic_errors_with_both_frames(tmp_path, capsys):
    """``handeye --pose-table`` then ``calibrate --geometry offsets``: the planted joint
    offsets of joints 2-5 come back within 3 of their sigmas (measured: within 0.6 sigma,
    sigmas 0.06-0.26 mrad), and the in-sample position RMS falls below half of the
    frames-only fit's (measured 1.24 -> 0.49 mm)."""
    cam, jt, delta = _world(tmp_path)
    rows = tmp_path / "rows.csv"
    assert main(["handeye", "--setup", "eye-in-hand", "--camera-poses", str(cam), "--camera-sigma", "0.05",
                 "0.2", "--joints", str(jt), "--robot", str(UR10), "--tip", "wrist_3_link", "--robot-sigma",
                 "1", "3", "--out", str(tmp_path / "he.json"), "--pose-table", str(rows)]) == 0
    assert "calibrate --points" in capsys.readouterr().out
    fits = {}
    for level in ("registration", "offsets"):
        assert main(["-q", "calibrate", "--robot", str(UR10), "--tip", "wrist_3_link", "--points", str(rows),
                     "--geometry", level, "--no-chebyshev", "--loss", "linear",
                     "--out", str(tmp_path / level)]) == 0
        fits[level] = json.loads((tmp_path / level / "model.json").read_text())
    rms = {k: v["residuals"]["after"]["pos_rms_mm"] for k, v in fits.items()}
    assert rms["offsets"] < 0.5 * rms["registration"], rms
    found = {p["name"]: (p["value"], p["std"]) for p in fits["offsets"]["parameters"]}
    for j in (2, 3, 4, 5):
        v, s = found[f"chebyshev.j{j}.z0_rad"]
        assert abs(v - delta[j - 1]) < 3 * s, (j, v, s)


def test_pose_table_needs_joints(tmp_path, capsys):
    assert main(["handeye", "--setup", "eye-in-hand", "--camera-poses", "c.csv", "--robot-poses", "r.csv",
                 "--out", str(tmp_path / "o.json"), "--pose-table", str(tmp_path / "rows.csv")]) == 2
    assert "--pose-table needs --joints" in capsys.readouterr().err
    assert not (tmp_path / "rows.csv").exists()


def test_pose_table_is_not_the_result_file(tmp_path, capsys):
    """--pose-table naming the same (not yet existing) file as --out: refused before
    anything is written (an inode check alone cannot see it)."""
    cam, jt, _ = _world(tmp_path, n=6)
    same = tmp_path / "out.csv"
    assert main(["handeye", "--setup", "eye-in-hand", "--camera-poses", str(cam), "--joints", str(jt),
                 "--robot", str(UR10), "--tip", "wrist_3_link", "--out", str(same),
                 "--pose-table", str(same)]) == 2
    assert "--pose-table" in capsys.readouterr().err and not same.exists()

