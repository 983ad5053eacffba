"""Camera file and OpenCV <-> COLMAP conventions; pose from corners, pycolmap cross-check,
covariance against Monte Carlo, flip handling."""

import json

import numpy as np
import pytest

from calib.utils import se3
from calib.utils.errors import InputError
from vision.camera import Camera, paper_camera, pixels_colmap_to_opencv, pixels_opencv_to_colmap
from vision.pose import ideal_corners, project_ideal, solve_pycolmap, solve_square

H = 25.0
X_M = np.array([[-H, H, 0.0], [H, H, 0.0], [H, -H, 0.0], [-H, -H, 0.0]])


def _pose(tilt_deg=30.0, dist=400.0, x=20.0, y=-15.0, spin=0.3):
    R = se3.rot_z(spin) @ se3.rot_x(np.pi + np.radians(tilt_deg))
    return se3.make_T(R, [x, y, dist])


def test_camera_json_round_trip(tmp_path):
    cam = paper_camera()
    cam.save(tmp_path / "camera.json")
    back = Camera.load(tmp_path / "camera.json")
    assert back == cam
    d = json.loads((tmp_path / "camera.json").read_text())
    assert d["fx"] == pytest.approx(6384.0) and d["cx"] == pytest.approx(2559.5)


@pytest.mark.parametrize("bad, word", [
    ({"fx": -1.0}, "positive"), ({"dist": [0, 0, 0]}, "coefficients"),
    ({"width": "wide"}, "bad value"), ({"model": "fisheye"}, "unsupported"),
])
def test_camera_json_errors_name_the_file(tmp_path, bad, word):
    d = paper_camera().to_dict()
    d.update(bad)
    p = tmp_path / "camera.json"
    p.write_text(json.dumps(d))
    with pytest.raises(InputError, match=word) as e:
        Camera.load(p)
    assert "camera.json" in str(e.value)


@pytest.mark.parametrize("dist", [(-0.05, 0.02, 0.0, 0.0, 0.0), (-0.08, 0.03, 1e-3, -5e-4, 0.01),
                                  (0.1, -0.02, 0, 0, 0.005, 0.01, 0.002, 0.001)])
def test_pycolmap_projection_is_opencv_plus_half_pixel(dist):
    cam = Camera.from_sensor(5120, 5120, 2.5, 15.96, dist)
    pc = cam.to_pycolmap()
    rng = np.random.default_rng(0)
    P = np.column_stack([rng.uniform(-150, 150, 50), rng.uniform(-150, 150, 50),
                         rng.uniform(300, 700, 50)])
    uv_cv = cam.project(P)
    uv_colmap = np.asarray(pc.img_from_cam(P))
    assert np.abs(uv_colmap - (uv_cv + 0.5)).max() < 1e-7
    assert np.abs(pixels_colmap_to_opencv(uv_colmap) - uv_cv).max() < 1e-7
    # and back: the COLMAP description gives the same OpenCV camera
    d = cam.to_colmap()
    back = Camera.from_colmap(d["model"], d["width"], d["height"], d["params"])
    assert back.cx == pytest.approx(cam.cx) and np.allclose(back.project(P), uv_cv, atol=1e-9)


def test_colmap_rejects_thin_prism():
    cam = Camera(100, 100, 100, 100, 49.5, 49.5, (0, 0, 0, 0, 0, 0, 0, 0, 1e-3, 0, 0, 0))
    with pytest.raises(InputError, match="thin-prism"):
        cam.to_colmap()


def test_scaled_camera_keeps_the_view():
    cam = paper_camera()
    small = cam.scaled(0.25)
    P = np.array([[30.0, -40.0, 400.0], [-100.0, 80.0, 550.0]])
    uv, uvs = cam.project(P), small.project(P)
    # a point seen at pixel u (centre convention) is at (u + 0.5) * s - 0.5 on the small sensor
    assert np.allclose((uv + 0.5) * 0.25 - 0.5, uvs, atol=1e-9)


@pytest.mark.parametrize("tilt", [0.0, 25.0, 50.0])
def test_square_pose_exact_and_pycolmap_agree(tilt):
    cam = paper_camera()
    T = _pose(tilt)
    uv = cam.project(X_M @ T[:3, :3].T + T[:3, 3])
    sq = solve_square(cam, ideal_corners(cam, uv), 50.0, np.eye(8) * 0.01**2)
    assert np.abs(sq.T_c_m[:3, 3] - T[:3, 3]).max() < 1e-8
    assert np.linalg.norm(se3.log_so3(sq.T_c_m[:3, :3] @ T[:3, :3].T)) < 1e-11
    assert not sq.ambiguous
    T2, _ = solve_pycolmap(cam, uv, X_M)
    assert np.abs(T2[:3, 3] - sq.T_c_m[:3, 3]).max() < 1e-6  # mm
    assert np.linalg.norm(se3.log_so3(T2[:3, :3] @ sq.T_c_m[:3, :3].T)) < 1e-9


def test_pycolmap_covariance_matches_ours():
    cam = Camera.from_sensor(5120, 5120, 2.5, 15.96)  # no distortion: identical noise models
    T = _pose(35.0)
    uv = cam.project(X_M @ T[:3, :3].T + T[:3, 3])
    sig = 0.05
    sq = solve_square(cam, uv, 50.0, np.eye(8) * sig**2)
    _, cov = solve_pycolmap(cam, uv, X_M, sigma_px=sig)
    assert np.allclose(cov, sq.best.cov, rtol=1e-3, atol=1e-12 * np.abs(cov).max())


def test_pose_covariance_matches_monte_carlo():
    cam = paper_camera()
    T = _pose(40.0, 450.0)
    uv = ideal_corners(cam, cam.project(X_M @ T[:3, :3].T + T[:3, 3]))
    rng = np.random.default_rng(1)
    A = rng.normal(size=(8, 8))
    cov8 = (A @ A.T / 8 + np.eye(8)) * 0.02**2  # correlated corner noise
    Lc = np.linalg.cholesky(cov8)
    dev = []
    for _ in range(800):
        sq = solve_square(cam, uv + (Lc @ rng.normal(size=8)).reshape(4, 2), 50.0, cov8)
        dev.append(np.concatenate([sq.T_c_m[:3, 3] - T[:3, 3],
                                   se3.log_so3(sq.T_c_m[:3, :3] @ T[:3, :3].T)]))
    emp = np.std(dev, axis=0)
    pred = sq.best.std
    assert np.all(np.abs(emp / pred - 1) < 0.12), (emp, pred)


def test_flip_is_detected_and_resolved_by_other_frames():
    from vision.average import FrameCorners, average_marker

    # small, nearly fronto-parallel marker in a low-resolution camera: single frames flip
    cam = Camera.from_sensor(640, 640, 20.0, 15.96)
    T = _pose(8.0, 900.0, 10.0, 5.0)
    h = 25.0
    X = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0.0]])
    uv = project_ideal(cam, T, X)
    rng = np.random.default_rng(3)
    sig = 0.1
    frames, wrong = [], 0
    for i in range(40):
        c = uv + rng.normal(scale=sig, size=uv.shape)
        sq = solve_square(cam, c, 50.0, np.eye(8) * sig**2)
        if np.linalg.norm(se3.log_so3(sq.T_c_m[:3, :3] @ T[:3, :3].T)) > 0.05:
            wrong += 1
        frames.append(FrameCorners(f"{i:03d}.png", c, np.eye(8) * sig**2))
    assert wrong > 0  # the view is ambiguous: some frames alone pick the flipped pose
    av = average_marker(cam, 50.0, frames)
    assert np.linalg.norm(se3.log_so3(av.T_c_m[:3, :3] @ T[:3, :3].T)) < 0.02
    assert "flip-corrected" in av.flags
    # the flipped solution is 2 x 8 deg away: no frame keeps it
    assert all(np.linalg.norm(se3.log_so3(Tf[:3, :3] @ T[:3, :3].T)) < 0.14
               for Tf in av.frame_poses)


def test_pixel_convention_helpers():
    uv = np.array([[0.0, 0.0], [10.25, 3.5]])
    assert np.allclose(pixels_opencv_to_colmap(uv), uv + 0.5)
    assert np.allclose(pixels_colmap_to_opencv(pixels_opencv_to_colmap(uv)), uv)
