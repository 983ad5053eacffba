"""The everyday hand-eye (handeye.everyday, ``elastocal handeye --setup eye-in-hand``) on the
independent world of elastocal.worlds.eye_in_hand_world, its pose files, and the real UR10 set."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import chi2 as chi2_dist

from calib.utils.errors import InputError
from elastocal.cli import main
from elastocal.worlds.eye_in_hand_world import default_eye_in_hand_world
from handeye.everyday import solve_everyday
from handeye.everyday_io import read_camera_poses, read_robot_poses

pytest.importorskip("cv2")

UR10 = Path(__file__).resolve().parents[1] / "data" / "ur10_handeye"
#: an X error beyond the reported covariance at p = 1e-3 (chi-square, 6 dof) is "wrong"
WRONG = chi2_dist.isf(1e-3, 6)


def _error(T, T_true):
    """[dp mm, dw rad]: the convention of the reported covariance (parent-frame axes)."""
    dw = Rotation.from_matrix(T[:3, :3] @ T_true[:3, :3].T).as_rotvec()
    return np.concatenate([T[:3, 3] - T_true[:3, 3], dw])


def _solve(sample, folder, setup="eye-in-hand"):
    p = sample.write(folder)
    cam, rob = read_camera_poses(p["camera"]), read_robot_poses(p["robot"])
    return solve_everyday(setup, cam.ids, rob.T, rob.cov, cam.T, cam.cov,
                          noise={"camera": cam.sigma_source, "robot": rob.sigma_source})


def _mahalanobis(res, s):
    e = _error(res.X, s.X_true)
    return float(e @ np.linalg.solve(res.cov[:6, :6], e))


@pytest.mark.slow
def test_eye_in_hand_accuracy_and_uncertainty_match_monte_carlo(tmp_path):
    """20 poses, 30 noise draws on one geometry: X's RMS position error (norm) is within the
    acceptance 0.1 mm and every rotation component's RMS within 0.2 mrad (the benchmark
    measures 0.077 mm and at most 0.17 mrad per component at 200 draws; the rotation
    *norm* is ~0.2 mrad, asserted below 0.25), and per component the spread over the mean
    reported sigma is 1 within 35 % (30 draws give the spread to +/-13 % at 1 sigma: the
    margin is 2.7 of those; the benchmark's 200 draws hold the 20 % of the acceptance)."""
    world = default_eye_in_hand_world(0)
    poses = world.true_poses(20, np.random.default_rng(12345))
    errs, sig = [], []
    for seed in range(30):
        s = world.sample(20, np.random.default_rng(seed), poses=poses)
        res = _solve(s, tmp_path / f"s{seed}")
        assert res.trusted
        errs.append(_error(res.X, s.X_true))
        sig.append(res.sigma("X") * [1, 1, 1, 1e-3, 1e-3, 1e-3])
    e = np.array(errs)
    assert np.sqrt(np.mean(np.sum(e[:, :3] ** 2, 1))) < 0.1
    assert np.all(1e3 * np.sqrt(np.mean(e[:, 3:] ** 2, 0)) < 0.2)
    assert 1e3 * np.sqrt(np.mean(np.sum(e[:, 3:] ** 2, 1))) < 0.25
    ratio = e.std(axis=0) / np.mean(sig, axis=0)
    assert np.all(np.abs(ratio - 1) < 0.35), ratio


@pytest.mark.slow
def test_corrupted_pair_is_named_and_no_result_is_trusted_while_wrong(tmp_path):
    """1 of 20 pairs (5 %) with a gross robot-pose error (3-30 mm, 0.5-5 deg): it is named as
    the outlier, no good pair is, and a trusted X is within its covariance (chi2_6 < 22.5)."""
    for seed in range(8):
        world = default_eye_in_hand_world(300 + seed)
        s = world.sample(20, np.random.default_rng(seed), corrupt=1)
        res = _solve(s, tmp_path / f"c{seed}")
        assert res.outliers == s.corrupted
        assert not res.trusted or _mahalanobis(res, s) < WRONG
        assert res.trusted  # one outlier of 20 is within what the checks allow


@pytest.mark.slow
def test_reported_covariance_carries_an_undetected_small_corruption(tmp_path):
    """12 poses, 1 pair's robot pose off by 0.1-0.4 mm / 0.01-0.04 deg (2-8 robot sigmas,
    near the outlier test's limit: about 2 in 3 are not named), 60 seeds. With few poses the
    fit absorbs much of such an error (high leverage) and X moves by more than its model
    covariance admits; the leave-one-pose-out (jackknife) spread carries it. X's chi2_6
    against the reported covariance must look like an honest covariance's (mean 6, 5 %
    beyond p 0.05): measured mean 5.44 and 3 of 60 beyond p 0.05 (0.05); the code before
    the jackknife inflation gave 6.94 and 9 of 60 (0.15), failing both bounds. Bounds:
    mean <= 6.4 (honest 6 + 0.9 of its standard error 0.45 at 60 seeds) and at most 6 of 60
    beyond p 0.05 (honest 3 +/- 1.7). The price on good data: on 20 clean twins the 1-sigma
    of X is inflated by 1.061 on average (12 poses; 1.03 at 20), bound 1.10."""
    maha, infl = [], []
    for seed in range(60):
        world = default_eye_in_hand_world(300 + seed, corrupt_mm=(0.1, 0.4),
                                          corrupt_deg=(0.01, 0.04))
        s = world.sample(12, np.random.default_rng(seed), corrupt=1)
        res = _solve(s, tmp_path / f"u{seed}")
        if res.trusted:
            maha.append(_mahalanobis(res, s))
        if seed < 20:
            clean = _solve(world.sample(12, np.random.default_rng(seed)), tmp_path / f"c{seed}")
            infl.append(clean.factor)
    maha = np.array(maha)
    assert len(maha) >= 55
    assert maha.mean() <= 6.4, maha.mean()
    assert np.sum(maha > chi2_dist.isf(0.05, 6)) <= 6
    assert np.mean(infl) <= 1.10, np.mean(infl)  # the clean inflation stays small (a factor is >= 1)


def test_eye_to_hand_world_is_solved_within_its_covariance(tmp_path):
    world = default_eye_in_hand_world(5, setup="eye-to-hand")
    s = world.sample(20, np.random.default_rng(1), corrupt=1)
    res = _solve(s, tmp_path, setup="eye-to-hand")
    assert res.trusted and res.outliers == s.corrupted
    assert _mahalanobis(res, s) < WRONG
    assert res.names == ("T_flange_board", "T_base_cam")


def test_wrong_setup_is_not_trusted(tmp_path):
    """Eye-in-hand data solved as eye-to-hand cannot fit: refused, not a confident X."""
    s = default_eye_in_hand_world(7).sample(20, np.random.default_rng(2))
    res = _solve(s, tmp_path, setup="eye-to-hand")
    assert not res.trusted
    assert any("pose" in r or "outliers" in r for r in res.untrusted_reasons)


def test_too_large_corruption_share_is_refused(tmp_path):
    """6 of 20 pairs corrupted (30 %): more than the 20 % the checks accept."""
    s = default_eye_in_hand_world(8).sample(20, np.random.default_rng(3), corrupt=6)
    res = _solve(s, tmp_path)
    assert not res.trusted


def test_pose_file_units_rotations_and_directions_agree(tmp_path):
    """The same poses as mm + quaternion (board in camera) and as m + roll-pitch-yaw (camera
    in board) read to the same T_cam_board and the same covariance."""
    rng = np.random.default_rng(0)
    R = Rotation.random(3, random_state=1)
    p = (rng.uniform(-300, 300, (3, 3)) + [0, 0, 500]).tolist()
    q = R.as_quat().tolist()
    a = tmp_path / "a.csv"
    a.write_text("pose,x_mm,y_mm,z_mm,qw,qx,qy,qz,sigma_pos_mm,sigma_rot_mrad\n" + "".join(
        f"p{i},{p[i][0]!r},{p[i][1]!r},{p[i][2]!r},{q[i][3]!r},{q[i][0]!r},{q[i][1]!r},"
        f"{q[i][2]!r},0.1,0.5\n" for i in range(3)))
    Rinv = R.inv()
    pinv = (-Rinv.apply(p) / 1e3).tolist()
    rpy = Rinv.as_euler("xyz")  # extrinsic x, y, z: R = Rz Ry Rx
    b = tmp_path / "b.csv"
    b.write_text("pose,x_m,y_m,z_m,roll_deg,pitch_deg,yaw_deg,sigma_pos_mm,sigma_rot_mrad\n"
                 + "".join(f"p{i},{pinv[i][0]!r},{pinv[i][1]!r},{pinv[i][2]!r},"
                           + ",".join(repr(float(v)) for v in np.degrees(rpy[i])) + ",0.1,0.5\n"
                           for i in range(3)))
    ra, rb = read_camera_poses(a), read_camera_poses(b, "camera-in-board")
    np.testing.assert_allclose(ra.T, rb.T, atol=1e-9)
    np.testing.assert_allclose(ra.cov, rb.cov, atol=1e-15)
    assert ra.sigma_source == "file" and ra.ids == ["p0", "p1", "p2"]


@pytest.mark.parametrize("text, where", [
    ("pose,x_mm,y_mm,z_mm,qw,qx,qy,qz\na,1,2,3,1,0,0,0.5\n", "row 1, column 'qw'"),
    ("pose,x_mm,y_mm,z_mm,qw,qx,qy,qz,colour\na,1,2,3,1,0,0,0\n", "column 'colour'"),
    ("pose,x_mm,y_mm,z_mm,qw,qx,qy,qz\na,1,2,3,1,0,0,0\na,1,2,3,1,0,0,0\n", "row 2"),
    ("pose,x_mm,y_mm,z_mm,qw,qx,qy,qz\na,1,x,3,1,0,0,0\n", "row 1, column 'y_mm'"),
    ("pose,x_mm,y_mm,z_mm,x_m,y_m,z_m,qw,qx,qy,qz\na,1,2,3,1,2,3,1,0,0,0\n", "several"),
    ("pose,x_mm,y_mm,z_mm,qw,qx,qy,qz,sigma_pos_mm\na,1,2,3,1,0,0,0,-1\n", "sigma must be > 0"),
])
def test_bad_pose_file_is_named(tmp_path, text, where):
    f = tmp_path / "cam.csv"
    f.write_text(text)
    with pytest.raises(InputError) as e:
        read_camera_poses(f)
    assert str(f) in str(e.value) and where in str(e.value)


def test_cli_writes_the_result_and_names_the_outlier(tmp_path, capsys):
    s = default_eye_in_hand_world(3).sample(20, np.random.default_rng(4), corrupt=1)
    p = s.write(tmp_path)
    out = tmp_path / "he.json"
    rc = main(["handeye", "--setup", "eye-in-hand", "--camera-poses", str(p["camera"]),
               "--robot-poses", str(p["robot"]), "--out", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert all(len(line) <= 160 for line in text.splitlines())
    assert s.corrupted[0] in text and "verdict: trusted" in text
    d = json.loads(out.read_text())
    assert d["trusted"] and d["outliers"] == s.corrupted
    assert len(d["poses"]) == 20 and d["X"]["name"] == "T_flange_cam"
    e = _error(np.array(d["X"]["T"]), s.X_true)
    assert np.all(np.abs(e[:3]) < 5 * np.array(d["X"]["sigma_mm"]))


def test_cli_refuses_an_untrusted_result_and_writes_nothing(tmp_path, capsys):
    s = default_eye_in_hand_world(3).sample(20, np.random.default_rng(4))
    p = s.write(tmp_path)
    out = tmp_path / "he.json"
    args = ["handeye", "--setup", "eye-to-hand", "--camera-poses", str(p["camera"]),
            "--robot-poses", str(p["robot"]), "--out", str(out)]
    assert main(args) == 2
    assert "cannot be trusted" in capsys.readouterr().err and not out.exists()
    assert main([*args, "--force"]) == 0
    assert json.loads(out.read_text())["trusted"] is False


@pytest.mark.parametrize("extra, message", [
    ([], "needs --camera-poses"),
    (["--camera-poses", "c.csv"], "needs --robot-poses or --joints"),
    (["--camera-poses", "c.csv", "--joints", "j.csv"], "--joints needs --robot"),
])
def test_cli_everyday_argument_errors(tmp_path, capsys, extra, message):
    rc = main(["handeye", "--setup", "eye-in-hand", "--out", str(tmp_path / "o.json"), *extra])
    assert rc == 2 and message in capsys.readouterr().err


def test_cli_tracker_route_refuses_everyday_options(tmp_path, capsys):
    assert main(["handeye", "--out", str(tmp_path / "o.json")]) == 2
    assert "needs --dataset" in capsys.readouterr().err
    assert main(["handeye", "--dataset", str(tmp_path), "--camera-poses", "c.csv",
                 "--out", str(tmp_path / "o.json")]) == 2
    assert "--camera-poses belongs to --setup" in capsys.readouterr().err


@pytest.mark.skipif(not (UR10 / "calibration.csv").is_file(), reason="no UR10 data")
def test_ur10_real_set_through_joints_and_urdf(tmp_path, capsys):
    """The real UR10 set as eye-in-hand (camera in the board frame, joints + URDF): the camera
    position residual is about 4 mm (FIGAROH's registration-only 4.1 mm held-out; 3.70 mm
    here in-sample on the kept poses), far beyond the default 0.1 mm / 0.2 mrad robot sigma,
    so the result is refused, and with --force it is written marked untrusted."""
    import csv

    rows = list(csv.DictReader((UR10 / "calibration.csv").open()))
    joints = [k for k in rows[0] if k.endswith("_joint")]
    cam, jt = tmp_path / "camera.csv", tmp_path / "joints.csv"
    cam.write_text("pose,x_m,y_m,z_m,roll_rad,pitch_rad,yaw_rad\n" + "".join(
        f"u{i},{r['x1']},{r['y1']},{r['z1']},{r['phix1']},{r['phiy1']},{r['phiz1']}\n"
        for i, r in enumerate(rows)))
    jt.write_text("pose," + ",".join(f"{j}_rad" for j in joints) + "\n" + "".join(
        f"u{i}," + ",".join(r[j] for j in joints) + "\n" for i, r in enumerate(rows)))
    out = tmp_path / "he.json"
    args = ["handeye", "--setup", "eye-in-hand", "--camera-poses", str(cam),
            "--camera-pose-direction", "camera-in-board", "--joints", str(jt),
            "--robot", str(UR10 / "ur10_robot.urdf"), "--tip", "wrist_3_link", "--out", str(out)]
    assert main(args) == 2 and not out.exists()
    assert main([*args, "--force"]) == 0
    d = json.loads(out.read_text())
    kept = [p["pos_mm"] for p in d["poses"] if not p["outlier"]]
    rms = float(np.sqrt(np.mean(np.square(kept))))
    assert 3.0 < rms < 4.5 and d["trusted"] is False
    assert len(d["outliers"]) <= 4


@pytest.mark.slow
def test_cli_from_board_images(tmp_path, capsys):
    """The folder route: 8 views of a ChArUco board rendered by synthetic_images'
    renderer at the world's true camera poses (robot poses with the world's noise), one
    image per pose id plus one without the board; X is within its covariance (chi2_6 <
    22.5) and the empty image is named and left out."""
    import cv2

    from synthetic_images import board_render as br
    from vision.board import Board
    from vision.camera import Camera

    cam = Camera(640, 480, 720.0, 720.0, 321.0, 239.0, (-0.05, 0.02, 0.0, 0.0, 0.0))
    spec = {"type": "charuco", "squares_x": 8, "squares_y": 6, "square_mm": 30.0,
            "marker_mm": 15.0, "dictionary": "DICT_5X5_100"}
    board = Board.from_dict(spec)
    (tmp_path / "camera.json").write_text(json.dumps(cam.to_dict()))
    (tmp_path / "board.json").write_text(json.dumps(spec))
    world = default_eye_in_hand_world(0)
    A, C = world.true_poses(8, np.random.default_rng(1))
    s = world.sample(8, np.random.default_rng(2), poses=(A, C))
    img_dir = tmp_path / "img"
    img_dir.mkdir()
    for i, pid in enumerate(s.ids):
        img = br.render_board_image(cam, board, C[i], np.random.default_rng(100 + i),
                                    blur_sigma_px=0.8)
        assert cv2.imwrite(str(img_dir / f"{pid}.png"), img)
    assert cv2.imwrite(str(img_dir / "empty.png"), np.full((480, 640), 90, np.uint8))
    p = s.write(tmp_path)
    out = tmp_path / "he.json"
    assert main(["handeye", "--setup", "eye-in-hand", "--camera-images", str(img_dir),
                 "--camera", str(tmp_path / "camera.json"), "--board", str(tmp_path / "board.json"),
                 "--robot-poses", str(p["robot"]), "--out", str(out)]) == 0
    assert "empty.png" in capsys.readouterr().err
    d = json.loads(out.read_text())
    assert d["trusted"] and len(d["poses"]) == 8
    e = _error(np.array(d["X"]["T"]), s.X_true)
    cov = np.array(d["X"]["cov_mm_mrad"]) / np.outer(*(2 * [[1, 1, 1, 1e3, 1e3, 1e3]]))
    assert float(e @ np.linalg.solve(cov, e)) < WRONG
