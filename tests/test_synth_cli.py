"""``elastocal synth`` and ``write_dataset``: folder layout, ground truth that matches the
pixels, determinism across workers, bad input, atomicity."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from calib.robot.nominal import load_robot, paper8_robot
from calib.tables.posetable import PoseTable, read_pose_table
from calib.utils.errors import InputError
from elastocal import cli
from synthetic_images import dataset as D
from synthetic_images.truth import HIDDEN_EFFECTS, HiddenEffect, register_hidden
from synthetic_images.world import default_world
from vision.camera import Camera
from vision.markers import MarkerSet

TINY = ["--scale", "0.125", "--configs", "3", "--frames", "2", "--validation", "1",
        "--design", "random", "--calibration-frames", "0", "--workers", "1"]


def _synth(out, *extra):
    return cli.main(["-q", "synth", "--out", str(out), *TINY, *extra])


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth") / "ds"
    assert _synth(out, "--loads", "0,1") == 0
    return out


def test_layout(tiny):
    man = json.loads((tiny / "dataset.json").read_text())
    assert man["format"] == "elastocal-dataset" and man["version"] == 1
    assert man["frames_per_config"] == 2 and man["synthetic"] is True
    for key in ("robot", "camera", "markers", "setup", "configs", "validation_configs", "images"):
        assert (tiny / man[key]).exists(), key
    assert isinstance(man["tracker_files_written"], bool)
    assert man["tracker_files_written"] == (tiny / "tracker").is_dir()
    robot = load_robot(tiny / "robot.toml")
    np.testing.assert_allclose(robot.a_mm, paper8_robot().a_mm)
    cam = Camera.load(tiny / "camera.json")  # the datasheet: 15.96 mm / 20 um pixels
    assert (cam.width, cam.height) == (640, 640) and cam.fx == pytest.approx(798.0)
    assert (cam.cx, cam.cy) == (319.5, 319.5) and not any(cam.dist)
    true_cam = Camera.load(tiny / "truth" / "camera.json")  # what rendered the pictures
    assert true_cam.width == 640 and true_cam.fx != cam.fx and any(true_cam.dist)
    assert MarkerSet.load(tiny / "markers.json").family == "aruco"
    setup = json.loads((tiny / "setup.json").read_text())
    assert np.shape(setup["T_m2_0"]) == (4, 4) and np.shape(setup["T_K_m1_nominal"]) == (4, 4)
    cfg = read_pose_table(tiny / "configs.csv", k=8, require_poses=False, allow_pose_columns=False)
    val = read_pose_table(tiny / "validation_configs.csv", k=8, require_poses=False,
                          allow_pose_columns=False)
    assert cfg.config == ("c001-0kg", "c002-0kg", "c003-0kg", "c001-1kg", "c002-1kg", "c003-1kg")
    np.testing.assert_allclose(cfg.load_kg, [0, 0, 0, 1, 1, 1])
    np.testing.assert_allclose(cfg.q_rad[:3], cfg.q_rad[3:])
    assert val.config == ("v001-0kg", "v001-1kg")
    setup = ()
    if "setup_configs" in man:  # the tracker job's camera configurations get images too
        setup = read_pose_table(tiny / man["setup_configs"], k=8, require_poses=False).config
        assert man["tracker_files_written"]
    folders = sorted(p.name for p in (tiny / "images").iterdir())
    assert folders == sorted(cfg.config + val.config + setup)
    for f in folders:
        names = sorted(p.name for p in (tiny / "images" / f).iterdir())
        assert names == ["000.png", "001.png"]
        img = cv2.imread(str(tiny / "images" / f / "000.png"), cv2.IMREAD_UNCHANGED)
        assert img.shape == (640, 640) and img.dtype == np.uint8
    for name in ("truth.json", "poses_true.csv", "validation_poses_true.csv",
                 "marker_poses_true.csv", "corners_true.csv", "visibility.csv"):
        assert (tiny / "truth" / name).is_file(), name


def test_truth_matches_the_world_and_the_pixels(tiny):
    world = default_world(0)
    cfg = read_pose_table(tiny / "configs.csv", require_poses=False)
    assert json.loads((tiny / "markers.json").read_text())["markers"][0]["size_mm"] == 50.0
    true = read_pose_table(tiny / "truth" / "poses_true.csv")
    assert true.config == cfg.config
    np.testing.assert_allclose(true.T_0_K, world.T_0_8(cfg), atol=1e-6)
    truth = json.loads((tiny / "truth" / "truth.json").read_text())
    np.testing.assert_allclose(truth["world"]["T_K_m1"], world.T_K_m1)
    assert truth["truth"]["parameters_at_zero_load"]["mdh.j2.d_a_mm"] == pytest.approx(
        world.truth.d_a_mm[1])
    # per-frame corners: dark just inside each corner, bright just outside, and a plain
    # detector finds the marker there
    rows = np.genfromtxt(tiny / "truth" / "corners_true.csv", delimiter=",", names=True,
                         dtype=None, encoding="utf-8")
    cam = Camera.load(tiny / "truth" / "camera.json")
    det = cv2.aruco.ArucoDetector(MarkerSet.load(tiny / "markers.json").cv_dictionary())
    checked = 0
    for config in cfg.config:
        sel = rows[(rows["config"] == config) & (rows["frame"] == 0) & (rows["marker_id"] == 1)]
        if sel.size == 0:
            continue
        uv = np.column_stack([sel["u_px"], sel["v_px"]])
        img = cv2.imread(str(tiny / "images" / config / "000.png"), cv2.IMREAD_UNCHANGED)
        centre = uv.mean(axis=0)
        for p in uv:
            d = (centre - p) / np.linalg.norm(centre - p)
            inside = np.round(p + 4 * d).astype(int)
            outside = np.round(p - 4 * d).astype(int)
            assert img[inside[1], inside[0]] < 60 < 140 < img[outside[1], outside[0]]
        corners, ids, _ = det.detectMarkers(img)
        got = {int(i): c.reshape(4, 2) for i, c in zip(np.ravel(ids), corners)} if ids is not None else {}
        assert 1 in got and np.abs(got[1] - uv).max() < 1.5
        checked += 1
    assert checked >= 2 and cam.width == 640
    # independent noise per frame, same scene
    c = cfg.config[0]
    a = cv2.imread(str(tiny / "images" / c / "000.png"), -1).astype(float)
    b = cv2.imread(str(tiny / "images" / c / "001.png"), -1).astype(float)
    assert 0.5 < np.std(a - b) < 5 and abs(np.mean(a - b)) < 0.1


def test_same_seed_same_dataset_with_two_workers(tmp_path, tiny):
    out = tmp_path / "ds2"
    assert cli.main(["-q", "synth", "--out", str(out), *TINY[:-2], "--workers", "2",
                     "--loads", "0,1"]) == 0
    for rel in ("images/c002-1kg/001.png", "images/v001-0kg/000.png", "configs.csv",
                "truth/corners_true.csv", "truth/poses_true.csv"):
        assert (out / rel).read_bytes() == (tiny / rel).read_bytes(), rel


def test_bad_input(tmp_path, capsys):
    out = tmp_path / "x"
    assert _synth(out, "--robot", str(tmp_path / "missing.toml")) == 2
    assert "missing.toml" in capsys.readouterr().err
    assert cli.main(["-q", "synth", "--out", str(out), "--frames", "0"]) == 2
    assert "--frames" in capsys.readouterr().err
    assert _synth(out, "--loads", "0,heavy") == 2
    assert "--loads" in capsys.readouterr().err
    assert _synth(out, "--hidden", "no-such-effect:x=1") == 2
    assert "no-such-effect" in capsys.readouterr().err
    assert _synth(out, "--scale", "0.001") == 2
    assert not out.exists()
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "keep.txt").write_text("mine")
    assert _synth(busy) == 2
    assert "not empty" in capsys.readouterr().err
    assert sorted(p.name for p in busy.iterdir()) == ["keep.txt"]
    # --force replaces only a previous synthetic dataset, never a user's folder
    assert _synth(busy, "--force") == 2
    assert "not empty" in capsys.readouterr().err
    assert sorted(p.name for p in busy.iterdir()) == ["keep.txt"]
    ds = tmp_path / "ds"
    assert _synth(ds) == 0
    (ds / "keep.txt").write_text("mine")
    assert _synth(ds) == 2
    assert "--force" in capsys.readouterr().err
    assert _synth(ds, "--force") == 0  # the dataset is replaced, the user's file stays
    assert (ds / "keep.txt").read_text() == "mine" and (ds / "dataset.json").is_file()
    leftovers = [p.name for p in [*tmp_path.iterdir(), *ds.iterdir()]
                 if p.name.startswith(".") and p.name != ".elastocal-output.json"]
    assert leftovers == []


def test_hidden_effect_reaches_the_truth(tmp_path):
    @register_hidden
    class _Offset(HiddenEffect):
        name = "_test-synth-offset"

        def __init__(self, joints=2, offset_rad=0.003):
            self.joints, self.offset_rad = joints, offset_rad

        def joint_offsets(self, ctx):
            out = np.zeros_like(ctx.q_rad)
            out[:, self.joints - 1] = self.offset_rad
            return out

    try:
        out = tmp_path / "h"
        assert _synth(out, "--hidden", "_test-synth-offset:joints=3:offset_rad=0.002") == 0
        truth = json.loads((out / "truth" / "truth.json").read_text())
        # after the lab world's own (gravity, backlash, backlash, friction, friction)
        assert truth["truth"]["hidden_effects"][-1] == {
            "name": "_test-synth-offset", "joints": 3, "offset_rad": 0.002}
        assert [h["name"] for h in truth["truth"]["hidden_effects"][:5]] == [
            "gravity", "backlash", "backlash", "friction", "friction"]
        cfg = read_pose_table(out / "configs.csv", require_poses=False)
        plain = default_world(0).T_0_8(cfg)
        planted = read_pose_table(out / "truth" / "poses_true.csv").T_0_K
        assert np.abs(planted[:, :3, 3] - plain[:, :3, 3]).max() > 0.1
    finally:
        HIDDEN_EFFECTS.pop("_test-synth-offset", None)


def test_write_dataset_is_atomic_and_checks_ids(tmp_path, monkeypatch):
    world = default_world(0)
    from synthetic_images.render import scaled_camera
    from synthetic_images.visibility import visible_pool

    q = visible_pool(world, 2, rng=0)
    t = PoseTable(("a", "b"), [1, 2], q)
    cam = scaled_camera(world.camera, 0.0625)
    bad = PoseTable(("a/b", "c"), [1, 2], q)
    with pytest.raises(InputError, match="folder name"):
        D.write_dataset(world, bad, tmp_path / "bad", camera=cam, workers=1, progress=False)
    with pytest.raises(InputError, match="used twice"):
        D.write_dataset(world, t, tmp_path / "dup", validation=t, camera=cam, workers=1,
                        progress=False)
    with pytest.raises(InputError, match="frames"):
        D.write_dataset(world, t, tmp_path / "f0", frames=0, camera=cam, progress=False)

    calls = []

    def boom(task):
        calls.append(task["config"])
        if len(calls) == 2:
            raise RuntimeError("disk on fire")
        return real(task)

    real = D._render_config
    monkeypatch.setattr(D, "_render_config", boom)
    with pytest.raises(RuntimeError, match="disk on fire"):
        D.write_dataset(world, t, tmp_path / "atomic", camera=cam, workers=1, progress=False)
    assert not (tmp_path / "atomic").exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_summary_and_estimate(tmp_path):
    world = default_world(1)
    from synthetic_images.render import RenderSettings, scaled_camera
    from synthetic_images.visibility import visible_pool

    q = visible_pool(world, 1, rng=2)
    cam = scaled_camera(world.camera, 0.0625)
    s = D.write_dataset(world, PoseTable(("only",), [1], q), tmp_path / "one", frames=3,
                        camera=cam, workers=2, progress=False, seed=4, tracker=False)
    assert not s.tracker_written and s.n_setup == 0
    man = json.loads((tmp_path / "one" / "dataset.json").read_text())
    assert man["tracker_files_written"] is False and "setup_configs" not in man
    assert s.n_images == 3 and s.bytes_written > 0 and "1 configurations" in s.describe()
    assert sorted(p.name for p in (tmp_path / "one" / "images" / "only").iterdir()) == [
        "000.png", "001.png", "002.png"]
    qv = visible_pool(world, 1, rng=3)
    D.write_dataset(world, PoseTable(("only",), [1], q), tmp_path / "noval", frames=1,
                    validation=PoseTable(("held",), [1], qv), render_validation=False,
                    camera=cam, workers=1, progress=False, tracker=False)
    man = json.loads((tmp_path / "noval" / "dataset.json").read_text())
    assert man["validation_images"] is False
    assert [p.name for p in (tmp_path / "noval" / "images").iterdir()] == ["only"]
    assert read_pose_table(tmp_path / "noval" / "truth" / "validation_poses_true.csv").config == ("held",)
    est = D.estimate_bytes(cam, 3, RenderSettings())
    assert est > s.bytes_written
    assert Path(s.path) == tmp_path / "one"


def test_charuco_and_vibration(tmp_path):
    out = tmp_path / "ch"
    assert cli.main(["-q", "synth", "--out", str(out), "--scale", "0.125", "--configs", "2",
                     "--frames", "2", "--validation", "0", "--design", "random", "--workers", "1",
                     "--marker", "charuco", "--jitter-um", "30", "--jitter-urad", "50"]) == 0
    assert MarkerSet.load(out / "markers.json").family == "charuco"
    poses = np.genfromtxt(out / "truth" / "marker_poses_true.csv", delimiter=",", names=True,
                          dtype=None, encoding="utf-8")
    corners = np.genfromtxt(out / "truth" / "corners_true.csv", delimiter=",", names=True,
                            dtype=None, encoding="utf-8")
    cfg = read_pose_table(out / "configs.csv", require_poses=False).config
    checked = set()
    for mid, moves in ((1, True), (2, False)):
        sel = poses[(poses["config"] == cfg[0]) & (poses["marker_id"] == mid)]
        if sel.size < 2:
            continue
        checked.add(mid)
        d = np.hypot(sel["x_mm"][0] - sel["x_mm"][1], sel["y_mm"][0] - sel["y_mm"][1])
        assert (d > 1e-3) == moves
        n = np.sum((corners["config"] == cfg[0]) & (corners["marker_id"] == mid)
                   & (corners["frame"] == 0))
        assert n == 9  # inner chessboard corners of a 4 x 4 board
    assert 1 in checked  # marker-1 is visible in every designed configuration


def test_calibration_pictures_of_the_true_camera(tmp_path):
    """A lab-world dataset ships board pictures of the true camera (the datasheet is in
    camera.json): the views' exact corners lie on the board's corners in the images, and
    the pictures do not depend on the number of workers."""
    outs = []
    for workers in ("1", "2"):
        out = tmp_path / f"cal{workers}"
        args = [a for a in TINY if a not in ("--calibration-frames", "0")]
        args[args.index("--workers") + 1] = workers
        assert cli.main(["-q", "synth", "--out", str(out), *args, "--calibration-frames", "3"]) == 0
        outs.append(out)
    man = json.loads((outs[0] / "dataset.json").read_text())
    assert man["calibration"] == {"board": "calibration/board.json",
                                  "images": "calibration/images", "n_frames": 3}
    names = sorted(p.name for p in (outs[0] / "calibration" / "images").iterdir())
    assert names == ["000.png", "001.png", "002.png"]
    for n in names:
        assert (outs[0] / "calibration" / "images" / n).read_bytes() == \
            (outs[1] / "calibration" / "images" / n).read_bytes()
    views = json.loads((outs[0] / "truth" / "calibration_views.json").read_text())
    true_cam = Camera.load(outs[0] / "truth" / "camera.json")
    assert views["camera"]["fx"] == pytest.approx(true_cam.fx)
    from vision.board import Board
    from vision.intrinsics import detect_board

    board = Board.load(outs[0] / "calibration" / "board.json")
    v = views["views"][0]
    img = cv2.imread(str(outs[0] / "calibration" / "images" / v["name"]), cv2.IMREAD_UNCHANGED)
    ids, uv = detect_board(img, board)
    truth = dict(zip(v["corner_ids"], np.asarray(v["corners_px"])))
    d = [np.linalg.norm(p - truth[i]) for i, p in zip(ids, uv) if i in truth]
    assert len(d) >= 8 and np.median(d) < 0.5  # OpenCV's coarse corners, within half a pixel


def test_hidden_option_misspelt_is_named(tmp_path, capsys):
    """`--hidden backlash:joint=4` (the model's spelling is `joints`) is one clear line that
    names the accepted options, exit 2, nothing written."""
    out = tmp_path / "ds"
    assert _synth(out, "--hidden", "backlash:joint=4") == 2
    err = capsys.readouterr().err
    assert "unknown option(s) joint" in err and "accepted: joints" in err
    assert "Traceback" not in err and not out.exists()
