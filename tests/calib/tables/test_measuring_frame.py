"""Pose rows in a measuring frame: the pose of a tool frame (unknown on the hand) in a
measuring frame (unknown relative to the base), with the 6D registration and the 6D
tool-frame; and the real UR10 eye-in-hand set (FIGAROH's 5-fold figures)."""

from pathlib import Path

import numpy as np
import pytest
from fd_jacobian import fd_pose_jacobian
from scipy.spatial.transform import Rotation

import elastocal.worlds.ur10 as bench_ur10
from calib.calibration import build_model, calibrate
from calib.effects.pose_frames import solve_ax_zb
from calib.robot.urdf import read_urdf
from calib.tables.pointtable import point_table_text, read_point_table
from calib.tables.posetable import PoseTable
from calib.utils.errors import InputError

UR10 = Path(__file__).resolve().parents[2] / "data" / "ur10_handeye"


def _T(rotvec, xyz):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = xyz
    return T


@pytest.fixture(scope="module")
def ur10():
    return bench_ur10.load(UR10)


def _world(robot, n=20, seed=0, scale=0.0, noise_mm=0.0, noise_rad=0.0):
    """Camera-on-flange poses in a board frame from the URDF's own composition (not the
    MDH model): truth X (board <- base), Y (flange -> camera); returns (table, X, Y)."""
    rng = np.random.default_rng(seed)
    chain = read_urdf(UR10 / "ur10_robot.urdf").chain(None, "wrist_3_link")
    q = rng.uniform(-2.5, 2.5, size=(n, robot.k))
    X = _T([0.3, -0.2, 2.0], [400.0, -900.0, 150.0])
    Y = _T([0.5, 0.1, -0.4], [30.0, -120.0, 60.0])
    A = X @ chain.fk(q) @ Y
    A[:, :3, 3] *= 1.0 + scale
    A[:, :3, 3] += rng.normal(size=(n, 3)) * noise_mm
    A[:, :3, :3] = A[:, :3, :3] @ Rotation.from_rotvec(rng.normal(size=(n, 3)) * noise_rad).as_matrix()
    table = PoseTable(config=[f"c{i}" for i in range(n)], seq=np.arange(n), q_rad=q, T_0_K=A,
                      point=("",) * n, measuring_frame=np.ones(n, bool), source="world")
    return table, X, Y


def test_closed_form_start_is_exact_on_exact_data(ur10):
    robot, _ = ur10
    table, X, Y = _world(robot)
    from calib.robot.kinematics import forward_kinematics

    Xe, Ye = solve_ax_zb(table.T_0_K, forward_kinematics(robot, table.q_rad))
    assert np.abs(Xe - X).max() < 1e-6 and np.abs(Ye - Y).max() < 1e-6


def test_fit_recovers_both_frames_and_a_planted_scale(ur10):
    robot, _ = ur10
    # 0.05 mm / 0.1 mrad noise on 20 poses: the frames to ~0.05 mm; thresholds 0.2 mm, 0.4 mrad
    table, X, Y = _world(robot, n=20, seed=1, scale=2e-3, noise_mm=0.05, noise_rad=1e-4)
    model = build_model(robot, "registration:scale=true", chebyshev=False,
                        geometry="registration", data=table)
    cal = calibrate(robot, table, model=model, reduce=True, loss="linear")
    eff = {e.name: (e, cal.params[cal.model.slice_of(e.label)]) for e in cal.model.effects}
    e, p = eff["registration"]
    assert abs(e.scale_factor(p) - 1.002) < 2e-5  # 1.3 m lever: 0.05 mm / 1.3 m = 4e-5 per row
    assert np.linalg.norm(e.T_meas_base(p)[:3, 3] - X[:3, 3]) < 0.2
    e, p = eff["tool-frame"]
    T = e.T_K_C(p)
    assert np.linalg.norm(T[:3, 3] - Y[:3, 3]) < 0.2
    assert Rotation.from_matrix(T[:3, :3].T @ Y[:3, :3]).magnitude() < 4e-4
    # without the scale the 2e-3 stretch of 1.3 m cannot be absorbed: mm-level residuals
    plain = calibrate(robot, table, model=build_model(robot, None, chebyshev=False,
                                                      geometry="registration", data=table),
                      reduce=True, loss="linear")
    rms = lambda c: np.sqrt(np.mean(np.sum(c.residuals(table)[:, :3] ** 2, axis=1)))  # noqa: E731
    assert rms(cal) < 0.15 < 0.5 < rms(plain)


def test_jacobians_match_finite_differences(ur10):
    robot, table = ur10
    for geometry in ("registration", "full"):
        model = build_model(robot, "registration:scale=true", chebyshev=False, geometry=geometry,
                            data=table).bind(table)
        p = np.random.default_rng(2).normal(0, 1e-2, model.n_params)
        J = model.twist_jacobian(p, table)
        Jf = fd_pose_jacobian(model, p, table, np.full(p.size, 1e-6))
        # |J| reaches 1.8e3 (mm per rad); central differences of step 1e-6 agree to ~1e-7
        assert np.abs(J - Jf).max() < 1e-5 * np.abs(J).max()


def test_point_table_frame_column_round_trip(ur10, tmp_path):
    robot, table = ur10
    text = point_table_text(table.subset(np.arange(5)), robot)
    assert "frame" in text.splitlines()[0] and text.count(",measuring") == 5
    path = tmp_path / "poses.csv"
    path.write_text(text)
    back = read_point_table(path, robot)
    assert np.all(back.is_measuring_pose) and np.allclose(back.T_0_K, table.T_0_K[:5], atol=1e-6)
    bad = text.replace(",measuring", ",camera", 1)
    path.write_text(bad)
    with pytest.raises(InputError, match="frame 'camera'") as e:
        read_point_table(path, robot)
    assert "row 1" in str(e.value) and "frame" in str(e.value)


def test_ur10_registration_only_reproduces_figaroh(ur10):
    robot, table = ur10
    cv = bench_ur10.cross_validate(robot, table, "registration")
    # FIGAROH: 4.125 mm / 0.570 deg (5 row folds, seed 0); we measure 4.1248 / 0.5697. The
    # acceptance allows 0.3 mm; 0.05 mm / 0.01 deg here so that a change of weighting,
    # start or fold plan shows (the pos/rot weighting alone moves it by 0.1-0.3 mm)
    assert abs(cv["pos_mm"] - 4.125) < 0.05
    assert abs(cv["rot_deg"] - 0.570) < 0.01
    assert set(cv["n_params"]) == {12}


def test_cli_import_poses_and_calibrate(ur10, tmp_path, capsys):
    from elastocal.cli import main

    robot, table = ur10
    out = tmp_path / "poses.csv"
    urdf = UR10 / "ur10_robot.urdf"
    assert main(["-q", "import-poses", str(UR10 / "calibration.csv"), "--robot", str(urdf),
                 "--tip", "wrist_3_link", "--out", str(out)]) == 0
    assert main(["calibrate", "--robot", str(urdf), "--tip", "wrist_3_link", "--points", str(out),
                 "--geometry", "registration", "--no-chebyshev", "--loss", "linear",
                 "--out", str(tmp_path / "cal")]) == 0
    text = capsys.readouterr().out
    assert "tool-frame (6), registration (6)" in text and "tool frame T_K_C" in text
    # the same fit as the library's on the same rows: 3.637 mm training RMS (to the table's
    # 9 written decimals)
    cal = bench_ur10.fit(robot, table, "registration")
    rms = np.sqrt(np.mean(np.sum(cal.residuals(table)[:, :3] ** 2, axis=1)))
    assert f"-> {rms:.3f} mm" in text
    assert main(["import-poses", str(UR10 / "README.md"), "--robot", str(urdf), "--tip",
                 "wrist_3_link", "--out", str(tmp_path / "x.csv")]) != 0
    assert "Traceback" not in capsys.readouterr().err
