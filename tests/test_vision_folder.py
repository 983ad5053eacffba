"""Folder processing, poses_cam.csv, `elastocal vision` and every bad-input case, on a small
hand-made dataset (reduced-scale camera); frame rejection in the averaging."""

import csv
import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from calib.utils import se3
from handeye.poses_cam import read_poses_cam  # the consumer's reader of the format
from synthetic_images.render import RenderSettings, render_frame
from vision.average import FrameCorners, average_marker
from vision.camera import paper_camera
from vision.folder import process_dataset
from vision.markers import MarkerDef, MarkerSet, default_markers
from vision.pose import ideal_corners

CAM = paper_camera().scaled(0.25)  # 1280 x 1280
MK = default_markers()
T1 = se3.make_T(se3.rot_z(0.3) @ se3.rot_x(np.pi + np.radians(25)), [15.0, -10.0, 380.0])
T2 = se3.make_T(se3.rot_x(np.pi - np.radians(15)), [-70.0, 40.0, 450.0])


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    d = tmp_path_factory.mktemp("ds")
    CAM.save(d / "camera.json")
    MK.save(d / "markers.json")
    (d / "dataset.json").write_text(json.dumps({"format": "elastocal-dataset", "version": 1}))
    rows = ["config,seq,q1_deg,q2_deg"] + [f"{c},{i},0,0" for i, c in
                                             enumerate(["good", "bad", "missing", "dead"], 1)]
    (d / "configs.csv").write_text("\n".join(rows) + "\n")
    rng = np.random.default_rng(0)
    st = RenderSettings()
    img = d / "images"
    (img / "good").mkdir(parents=True)
    for i in range(4):
        cv2.imwrite(str(img / "good" / f"{i:03d}.png"), render_frame(CAM, MK, {1: T1, 2: T2}, rng, st))
    (img / "bad").mkdir()
    cv2.imwrite(str(img / "bad" / "000.png"), render_frame(CAM, MK, {1: T1, 2: T2}, rng, st))
    cv2.imwrite(str(img / "bad" / "001.png"), render_frame(CAM, MK, {1: T1, 2: T2}, rng, st))
    data = (img / "bad" / "001.png").read_bytes()
    (img / "bad" / "002.png").write_bytes(data[: len(data) // 3])  # truncated
    cv2.imwrite(str(img / "bad" / "003.png"), np.full((640, 640), 120, np.uint8))  # wrong size
    cv2.imwrite(str(img / "bad" / "004.png"), np.full((CAM.height, CAM.width), 120, np.uint8))
    stranger = MarkerSet("aruco", "DICT_4X4_50", (MarkerDef("x", 9, 50.0),))
    cv2.imwrite(str(img / "bad" / "005.png"), render_frame(CAM, stranger, {9: T1}, rng, st))
    (img / "dead").mkdir()
    (img / "dead" / "000.png").write_bytes(b"not a png")
    (img / "extra").mkdir()  # a folder in no table
    cv2.imwrite(str(img / "extra" / "000.png"), render_frame(CAM, MK, {2: T2}, rng, st))
    return d


def _rows(path):
    with open(path, newline="") as f:
        return {(r["config"], r["role"]): r for r in csv.DictReader(f)}


def test_process_dataset_reports_every_bad_input(dataset):
    res = process_dataset(dataset, workers=1, progress=False)
    assert [c.config for c in res.configs] == ["good", "bad", "missing", "dead", "extra"]
    by = {(r["config"], r["role"]): r for r in res.rows()}
    g = by[("good", "marker-1")]
    assert g["flags"] == "ok" and g["frames_used"] == 4
    T = se3.make_T(se3.matrix_from_quat_wxyz([g["qw"], g["qx"], g["qy"], g["qz"]]),
                   [g["x_mm"], g["y_mm"], g["z_mm"]])
    assert np.abs(T[:3, 3] - T1[:3, 3]).max() < 0.02  # 1280 px camera: ~5 um noise
    b = by[("bad", "marker-1")]
    assert b["frames_found"] == 2 and "partial" in b["flags"]
    for flag in ("unreadable-image", "wrong-size", "wrong-id"):
        assert flag in b["flags"]
    assert "missing-folder" in by[("missing", "marker-1")]["flags"]
    assert "x_mm" not in by[("missing", "marker-2")]
    dead = by[("dead", "marker-1")]["flags"].split(";")
    assert "no-marker" in dead and "no-readable-frame" in dead and "unreadable-image" in dead
    assert "not-in-table" in by[("extra", "marker-2")]["flags"]
    assert "no-marker" in by[("extra", "marker-1")]["flags"]
    issues = {(i.kind, i.where) for i in res.all_issues()}
    for kind, where in [("unreadable-image", "bad/002.png"), ("wrong-size", "bad/003.png"),
                        ("no-marker", "bad/004.png"), ("wrong-id", "bad/005.png"),
                        ("missing-folder", "missing"), ("unreadable-image", "dead/000.png"),
                        ("not-in-table", "extra")]:
        assert (kind, where) in issues, (kind, where)
    assert res.unusable() == ["missing", "dead"]
    text = res.summary()
    assert "bad/002.png" in text and "no usable frame in 2: missing, dead" in text


def test_cli_writes_csv_in_parallel_and_reads_back(dataset, tmp_path):
    out = tmp_path / "poses_cam.csv"
    p = subprocess.run([sys.executable, "-m", "elastocal", "vision", "--dataset", str(dataset),
                        "--out", str(out), "--workers", "2"], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr and "bad/003.png" in p.stderr and "wrong-size" in p.stderr
    rows = _rows(out)
    assert len(rows) == 10
    pc = read_poses_cam(out)
    good = pc.get("good", "marker-2")
    assert np.abs(good.T_c_m[:3, 3] - T2[:3, 3]).max() < 0.05
    assert sum(r.ok for r in pc.rows) == 5  # good x2, bad x2, extra: marker-2 only
    assert pc.get("missing", "marker-1").flags[0] == "no-marker"
    # --strict turns skipped input into a failing exit status; bad arguments are one line
    p = subprocess.run([sys.executable, "-m", "elastocal", "vision", "--dataset", str(dataset),
                        "--out", str(tmp_path / "x.csv"), "--workers", "1", "--strict"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 1
    p = subprocess.run([sys.executable, "-m", "elastocal", "vision", "--images", str(dataset),
                        "--out", str(tmp_path / "y.csv")], capture_output=True, text=True)
    assert p.returncode == 2 and "--camera" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "y.csv").exists()


def test_images_and_camera_form(dataset, tmp_path):
    out = tmp_path / "p.csv"
    p = subprocess.run([sys.executable, "-m", "elastocal", "-q", "vision", "--images",
                        str(dataset / "images"), "--camera", str(dataset / "camera.json"),
                        "--markers", str(dataset / "markers.json"), "--out", str(out),
                        "--workers", "1"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert {c for c, _ in _rows(out)} == {"good", "bad", "dead", "extra"}


def _corner_frames(n, sigma, rng, T=T1, shift_frame=None, shift_px=0.0, jitter_px=0.0):
    from synthetic_images.render import marker_corners_px

    gt = ideal_corners(CAM, marker_corners_px(CAM, T, 50.0))
    frames = []
    for i in range(n):
        c = gt + rng.normal(scale=sigma, size=gt.shape) + rng.normal(scale=jitter_px, size=2)
        if i == shift_frame:
            c = c + shift_px
        frames.append(FrameCorners(f"{i:03d}.png", c, np.eye(8) * sigma**2))
    return frames


def test_disturbed_frame_is_rejected_and_reported():
    rng = np.random.default_rng(5)
    frames = _corner_frames(20, 0.01, rng, shift_frame=7, shift_px=0.15)
    av = average_marker(CAM, 50.0, frames)
    assert av.frames_rejected == ("007.png",) and "rejected-frames" in av.flags
    clean = average_marker(CAM, 50.0, [f for f in frames if f.frame != "007.png"])
    assert np.allclose(av.T_c_m, clean.T_c_m)
    assert "pose-mean-mismatch" not in av.flags


def test_common_vibration_rejects_nothing_and_widens_the_spread():
    rng = np.random.default_rng(6)
    frames = _corner_frames(30, 0.01, rng, jitter_px=0.05)  # every frame shakes
    av = average_marker(CAM, 50.0, frames)
    assert not av.frames_rejected
    assert np.all(av.std[:3] > av.predicted_std[:3])  # scatter-based spread sees the jitter


def test_two_frames_use_the_model_spread():
    av = average_marker(CAM, 50.0, _corner_frames(2, 0.01, np.random.default_rng(1)))
    assert "spread-from-model" in av.flags and np.allclose(av.std, av.predicted_std)
    assert average_marker(CAM, 50.0, []).flags == ("no-marker",)
