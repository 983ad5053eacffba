"""`elastocal intrinsics` end to end on independent renders (synthetic_images/board_render.py)
of a small camera (1280 x 1024, the paper's lens on 10 um pixels), and its bad input."""

import json

import cv2
import numpy as np
import pytest

from elastocal.cli import main
from synthetic_images import board_render as br
from vision.board import Board
from vision.camera import Camera
from vision.intrinsics import calibrate_intrinsics

TRUE = Camera(1280, 1024, 1596.0, 1598.0, 641.3, 509.2, (-0.08, 0.05, 0.0003, -0.0002, 0.0))
BOARD = {"type": "charuco", "squares_x": 14, "squares_y": 10, "square_mm": 28.0,
         "marker_mm": 20.0, "dictionary": "DICT_5X5_100"}
N_GOOD = 16
# ~2 min on an idle 2-core machine (17 renders and three calibrations); 15 min measured at load 15
pytestmark = pytest.mark.timeout(2400)


def _write(path, img):
    assert cv2.imwrite(str(path), img)


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    """16 good frames at 250-600 mm (names in no capture order) plus one whose board moved
    by 1.5 mm halfway through a rolling-shutter readout; calibrated once (Brown model)."""
    d = tmp_path_factory.mktemp("board_views")
    board = Board.from_dict(BOARD)
    br.render_board_views(TRUE, board, N_GOOD, d, seed=3)
    for p in sorted(d.glob("*.png")):
        p.rename(d / f"view_{(int(p.stem) * 7) % N_GOOD:02d}_{p.stem}.png")
    rng = np.random.default_rng(11)
    T = br.board_poses(TRUE, board, 5, rng=rng)[4]
    T2 = T.copy()
    T2[:3, 3] += [1.5, 0.0, 0.0]
    a = br.render_board_image(TRUE, board, T, rng, blur_sigma_px=0.8)
    b = br.render_board_image(TRUE, board, T2, rng, blur_sigma_px=0.8)
    a[TRUE.height // 2:] = b[TRUE.height // 2:]
    _write(d / "moved.png", a)
    return d, calibrate_intrinsics(d, board, "brown")


def _projection_difference_px(est: Camera, true: Camera, n=41):
    """|estimated projection - pixel| of the true rays through an n x n pixel grid (true rays
    from the renderer's own lens inversion)."""
    u, v = np.meshgrid(np.linspace(0, true.width - 1, n), np.linspace(0, true.height - 1, n))
    x, y = br.undistort((u - true.cx) / true.fx, (v - true.cy) / true.fy, true.dist)
    uv = est.project(np.stack([x, y, np.ones_like(x)], -1))
    return np.linalg.norm(uv - np.stack([u, v], -1), axis=-1)


def test_parameters_within_3_sigma_of_truth(calibrated):
    _, res = calibrated
    truth = dict(zip(res.bundle.names, [TRUE.fx, TRUE.fy, TRUE.cx, TRUE.cy, *TRUE.dist]))
    z = {k: (float(p) - truth[k]) / res.std[k] for k, p in zip(res.bundle.names, res.bundle.params)}
    assert all(abs(v) < 3 for v in z.values()), z
    # sigmas are real numbers, not the few-percent OpenCV ones: fx known to ~0.05 px here
    assert 0.005 < res.std["fx"] < 0.2


def test_projection_matches_truth_everywhere(calibrated):
    """The estimated camera projects every true ray within 3 predicted sigmas (worst
    direction, at that pixel) of the true pixel, and within 0.15 px anywhere (measured:
    0.135 px max, 2.7 sigma, 16 frames on 10 um pixels with the corner frames of
    board_poses; 0.12 px with the earlier plan on this seed)."""
    _, res = calibrated
    d = _projection_difference_px(res.camera, TRUE, n=33)
    u, v, sigma = res.uncertainty
    assert sigma.shape == d.shape
    assert np.all(d < 3 * sigma), float((d / sigma).max())
    assert d.max() < 0.15


def test_outlier_frame_is_flagged_and_dropped(calibrated):
    _, res = calibrated
    status = {f.name: f.status for f in res.frames}
    assert status["moved.png"] == "outlier"
    # the rule flags 3x the median RMS (vision/bundle.py); the moved frame must be far
    # beyond it for the rule to mean anything
    rms = {f.name: f.rms_px for f in res.frames if f.rms_px is not None}
    med = float(np.median(list(rms.values())))
    assert rms["moved.png"] > 10 * med, (rms["moved.png"], med)
    assert sum(s == "used" for s in status.values()) >= N_GOOD - 1
    assert any("moved.png" in n for n in res.notes)


def test_xcorner_corners_beat_cornersubpix(calibrated):
    """Reprojection RMS with our corners vs cornerSubPix on the same frames (measured 0.014
    vs 0.031 px); require at least 1.5x."""
    _, res = calibrated
    r = res.refinement
    assert r["reprojection_rms_px"] * 1.5 < r["subpix_reprojection_rms_px"]


def test_cli_writes_camera_json_and_plot(calibrated, tmp_path):
    """The command on 7 of the frames (6 good ones and the moved one), rational model."""
    d, _ = calibrated
    imgs = tmp_path / "imgs"
    imgs.mkdir()
    for p in sorted(d.glob("view_*.png"))[:6] + [d / "moved.png"]:
        (imgs / p.name).write_bytes(p.read_bytes())
    (tmp_path / "board.json").write_text(json.dumps(BOARD))
    out, plot = tmp_path / "camera.json", tmp_path / "unc.png"
    assert main(["-q", "intrinsics", "--images", str(imgs), "--board", str(tmp_path / "board.json"),
                 "--out", str(out), "--plot", str(plot), "--model", "rational"]) == 0
    cam = Camera.load(out)  # vision reads it as before
    j = json.loads(out.read_text())
    assert j["distortion_model"] == "rational" and len(j["dist"]) == 8
    assert set(j["std"]) == {"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"}
    assert "moved.png" in j["frames_flagged"] and len(j["frames_used"]) == 6
    assert j["projection_uncertainty"]["max_px"] > 0 and cam.width == 1280
    assert plot.stat().st_size > 10_000 and plot.read_bytes()[:4] == b"\x89PNG"


# --------------------------------------------------------------------------- bad input


def _run(tmp_path, images, board, *extra):
    out = tmp_path / "camera.json"
    rc = main(["-q", "intrinsics", "--images", str(images), "--board", str(board),
               "--out", str(out), *extra])
    return rc, out


@pytest.fixture()
def board_file(tmp_path):
    p = tmp_path / "board.json"
    p.write_text(json.dumps(BOARD))
    return p


def test_cli_no_images(tmp_path, board_file, capsys):
    (tmp_path / "imgs").mkdir()
    rc, out = _run(tmp_path, tmp_path / "imgs", board_file)
    assert rc == 2 and not out.exists()
    err = capsys.readouterr().err.strip()
    assert "no images" in err and len(err.splitlines()) == 1


def test_cli_unreadable_image(tmp_path, board_file, capsys):
    (tmp_path / "imgs").mkdir()
    (tmp_path / "imgs" / "a.png").write_bytes(b"not a png at all")
    rc, out = _run(tmp_path, tmp_path / "imgs", board_file)
    err = capsys.readouterr().err.strip()
    assert rc == 2 and not out.exists() and "a.png" in err and "unreadable" in err


@pytest.mark.parametrize("change,words", [
    ({"marker_mm": None}, "marker_mm"), ({"type": "circles"}, "type"),
    ({"marker_mm": 30.0}, "marker_mm"), ({"dictionary": "DICT_9X9_1"}, "dictionary"),
    ({"squares_x": 3.5}, "squares_x"), ({"square_mm": -2}, "square_mm")])
def test_cli_bad_board(tmp_path, change, words, capsys):
    b = dict(BOARD)
    for k, v in change.items():
        if v is None:
            b.pop(k)
        else:
            b[k] = v
    p = tmp_path / "board.json"
    p.write_text(json.dumps(b))
    (tmp_path / "imgs").mkdir()
    _write(tmp_path / "imgs" / "a.png", np.zeros((64, 64), np.uint8))
    rc, out = _run(tmp_path, tmp_path / "imgs", p)
    err = capsys.readouterr().err.strip()
    assert rc == 2 and not out.exists() and "board.json" in err and words.split()[0] in err.lower()
    assert len(err.splitlines()) == 1


def test_cli_too_few_frames_and_mixed_sizes(tmp_path, board_file, calibrated, capsys):
    d, _ = calibrated
    few = tmp_path / "few"
    few.mkdir()
    for p in sorted(d.glob("view_*.png"))[:2]:
        (few / p.name).write_bytes(p.read_bytes())
    rc, out = _run(tmp_path, few, board_file)
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert rc == 2 and not out.exists() and "frame(s) with a detected board" in err
    img = cv2.imread(str(sorted(d.glob("view_*.png"))[0]), cv2.IMREAD_UNCHANGED)
    _write(few / "small.png", cv2.cvtColor(img[:500, :600], cv2.COLOR_GRAY2BGR))
    rc, out = _run(tmp_path, few, board_file)
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert rc == 2 and not out.exists() and "small.png" in err and "differs" in err


def test_sixteen_bit_colour_frames_are_read(tmp_path):
    """16-bit colour frames are converted to grey with a note and give the same corners as
    the 8-bit grey frame."""
    from vision.intrinsics import frame_corners, read_grey

    board = Board.from_dict(BOARD)
    T = br.board_poses(TRUE, board, 1, rng=np.random.default_rng(5))[0]
    s16 = br.BoardRenderSettings(bit_depth=16)
    img = br.render_board_image(TRUE, board, T, np.random.default_rng(6), s16, 0.8)
    _write(tmp_path / "c.png", cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    g = read_grey(tmp_path / "c.png")
    fc = frame_corners("c", g, board)
    ids, truth = br.true_corners(TRUE, board, T)
    t = dict(zip(ids, truth))
    err = np.linalg.norm(fc.uv - np.array([t[i] for i in fc.ids]), axis=1)
    assert len(fc.ids) > 20 and np.median(err) < 0.02
