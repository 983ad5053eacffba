"""`elastocal intrinsics` on real cameras: OpenCV's own sample images (../shared/data:
opencv_chessboard, 13 left images of a 9 x 6 chessboard, and opencv_charuco, the 4 ChArUco
tutorial photographs), against the calibrations OpenCV published from them."""

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from elastocal.cli import main
from vision.board import Board
from vision.intrinsics import (
    calibrate_from_corners,
    find_chessboard,
    frame_corners,
    list_images,
    read_frame,
)

DATA = Path(os.environ.get("ELASTOCAL_SHARED_DATA",
                           Path(__file__).resolve().parents[3] / "shared" / "data"))
CHESS = DATA / "opencv_chessboard"
CHARUCO = DATA / "opencv_charuco"
CHESS_BOARD = {"type": "chessboard", "inner_corners_x": 9, "inner_corners_y": 6, "square_mm": 25.0}
CHARUCO_BOARD = {"type": "charuco", "squares_x": 5, "squares_y": 7, "square_mm": 40.0,
                 "marker_mm": 20.0, "dictionary": "DICT_6X6_250"}
SIZE = (640, 480)
# the 13 frames' corners take ~6 s on an idle core (20 s measured at load 4), the CLI test ~8 s
pytestmark = pytest.mark.slow


def _need(d: Path):
    if not d.is_dir():
        pytest.skip(f"shared data {d} not found (set ELASTOCAL_SHARED_DATA)")


def _yml(path: Path) -> dict:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    out = {"K": fs.getNode("camera_matrix").mat(), "dist": fs.getNode("distortion_coefficients").mat(),
           "flags": int(fs.getNode("flags").real())}
    fs.release()
    return out


def _left_images():
    return [p for p in list_images(CHESS) if p.name.startswith("left")]


@pytest.fixture(scope="module")
def chess_frames():
    _need(CHESS)
    board = Board.from_dict(CHESS_BOARD)
    files = _left_images()
    return board, [frame_corners(p.name, read_frame(p), board) for p in files]


def test_all_13_chessboards_found_sb_first(chess_frames):
    """13 of 13 (the SB detector alone finds 11: left04 and left05 need the fallback)."""
    board, frames = chess_frames
    assert len(frames) == 13 and all(f is not None and len(f.ids) == 54 for f in frames)
    for name in ("left04.jpg", "left05.jpg"):
        img = read_frame(CHESS / name)
        ok, _ = cv2.findChessboardCornersSB(img, (9, 6), cv2.CALIB_CB_NORMALIZE_IMAGE
                                            | cv2.CALIB_CB_EXHAUSTIVE)
        assert not ok  # the fallback is what finds these two
        assert find_chessboard(img, board) is not None


def _opencv_reference_corners(window: int):
    """OpenCV's own chain: findChessboardCorners + cornerSubPix with a (2 window + 1) px
    window, as its calibration sample does (window 11)."""
    out = []
    for p in _left_images():
        g = read_frame(p)
        ok, c = cv2.findChessboardCorners(g, (9, 6), cv2.CALIB_CB_ADAPTIVE_THRESH
                                          | cv2.CALIB_CB_NORMALIZE_IMAGE)
        assert ok
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 1e-4)
        out.append(cv2.cornerSubPix(g, c, (window, window), (-1, -1), crit))
    obj = Board.from_dict(CHESS_BOARD).corners_mm().astype(np.float32)
    rms, K, *_ = cv2.calibrateCamera([obj] * len(out), out, SIZE, np.eye(3), None,
                                     flags=cv2.CALIB_FIX_ASPECT_RATIO)
    return rms, K


def test_fixed_aspect_ratio_against_opencv(chess_frames):
    """left_intrinsics.yml is OpenCV's sample with flags 2 (CALIB_FIX_ASPECT_RATIO, k3 free:
    our brown model). cx and cy agree within 3 of our sigmas (the lens's misfit included;
    measured 0.2 and 1.3), fx does not (533.33 +/- 0.54 vs 535.92, 4.8 sigma) because
    OpenCV's 23 px cornerSubPix window reaches past the quiet area of these 33-45 px
    squares: its own chain gives 536.1 with that window and 532.4-533.1 px with 7-19 px
    windows; its reprojection RMS doubles (0.41 vs 0.16-0.20 px). Asserted: that
    explanation, and agreement with OpenCV's chain on windows that fit the squares (15 px:
    fx 532.9, cx 342.3, cy 233.8; measured 0.7, 0.2, 0.3 sigma)."""
    board, frames = chess_frames
    ref = _yml(CHESS / "left_intrinsics.yml")
    assert ref["flags"] == cv2.CALIB_FIX_ASPECT_RATIO
    res = calibrate_from_corners(frames, board, SIZE, "brown", fix_aspect_ratio=True)
    cam, s = res.camera, res.std
    assert sum(f.status == "used" for f in res.frames) == 13
    assert cam.fx == pytest.approx(cam.fy, abs=1e-9) and "fy" in res.to_dict()["fixed_parameters"]
    assert abs(cam.cx - ref["K"][0, 2]) < 3 * s["cx"] and abs(cam.cy - ref["K"][1, 2]) < 3 * s["cy"]
    rms_big, K_big = _opencv_reference_corners(11)
    assert abs(K_big[0, 0] - ref["K"][0, 0]) < 0.5 and abs(K_big[1, 2] - ref["K"][1, 2]) < 0.3
    assert rms_big > 2 * res.reprojection_rms_px
    rms_ok, K_ok = _opencv_reference_corners(7)
    assert rms_ok < 1.3 * res.reprojection_rms_px
    for k, want in (("fx", K_ok[0, 0]), ("cx", K_ok[0, 2]), ("cy", K_ok[1, 2])):
        assert abs(getattr(cam, k) - want) < 3 * s[k], (k, getattr(cam, k), want, s[k])


def test_principal_point_and_tangential_flags(chess_frames):
    board, frames = chess_frames
    res = calibrate_from_corners(frames, board, SIZE, "brown", fix_principal_point=True,
                                 zero_tangent_dist=True)
    cam = res.camera
    assert (cam.cx, cam.cy) == (319.5, 239.5) and cam.dist[2:4] == (0.0, 0.0)
    assert all(res.std[k] == 0.0 for k in ("cx", "cy", "p1", "p2")) and res.std["fx"] > 0
    import cv2 as _cv

    obj = [board.corners_mm()[f.ids].astype(np.float32) for f in frames]
    img = [f.uv.astype(np.float32) for f in frames]
    _, K, d, *_ = _cv.calibrateCamera(obj, img, SIZE, None, None,
                                      flags=_cv.CALIB_FIX_PRINCIPAL_POINT | _cv.CALIB_ZERO_TANGENT_DIST)
    # the same corners, the same flags: OpenCV's least squares and ours land together
    assert abs(K[0, 0] - cam.fx) < 0.1 * res.std["fx"] and (K[0, 2], K[1, 2]) == (319.5, 239.5)
    assert res.reprojection_rms_px > calibrate_from_corners(frames, board, SIZE).reprojection_rms_px


def test_cli_flags_and_bad_flag(tmp_path, capsys):
    _need(CHESS)
    imgs = tmp_path / "imgs"
    imgs.mkdir()
    for p in _left_images()[:4]:
        (imgs / p.name).write_bytes(p.read_bytes())
    (tmp_path / "board.json").write_text(json.dumps(CHESS_BOARD))
    out = tmp_path / "camera.json"
    args = ["-q", "intrinsics", "--images", str(imgs), "--board", str(tmp_path / "board.json"),
            "--out", str(out)]
    assert main(args + ["--fix-aspect-ratio", "--zero-tangent-dist",
                        "--fix-principal-point", "320,240"]) == 0
    j = json.loads(out.read_text())
    assert j["flags"] == {"fix_aspect_ratio": 1.0, "fix_principal_point": [320.0, 240.0],
                          "zero_tangent_dist": True}
    assert j["fx"] == j["fy"] and (j["cx"], j["cy"]) == (320.0, 240.0)
    out.unlink()
    capsys.readouterr()
    assert main(args + ["--fix-principal-point", "700,240"]) == 2 and not out.exists()
    err = capsys.readouterr().err.strip()
    assert "--fix-principal-point" in err and len(err.splitlines()) == 1


def test_charuco_tutorial_within_2_sigma():
    """OpenCV's 4 tutorial photographs (flags 0, brown): every parameter within 2 of our
    sigmas of OpenCV's published values (measured at most 1.65 sigma, fx)."""
    _need(CHARUCO)
    from vision.intrinsics import calibrate_intrinsics

    res = calibrate_intrinsics(CHARUCO, Board.from_dict(CHARUCO_BOARD))
    ref = _yml(CHARUCO / "tutorial_camera_charuco.yml")
    assert ref["flags"] == 0 and sum(f.status == "used" for f in res.frames) == 4
    K, d = ref["K"], ref["dist"].ravel()
    want = dict(zip(res.bundle.names, [K[0, 0], K[1, 1], K[0, 2], K[1, 2], *d[:5]]))
    z = {k: (float(v) - want[k]) / res.std[k] for k, v in zip(res.bundle.names, res.bundle.params)}
    assert all(abs(v) < 2 for v in z.values()), z
