"""``elastocal handeye`` and ``elastocal poses``: good runs, and bad input that is refused
with one clear line and leaves no output behind."""

from __future__ import annotations

import json
import shutil
import sys

import numpy as np
import pytest

from calib.tables.posetable import PoseTable, read_pose_table
from elastocal.cli import main
from handeye import load_handeye
from synthetic_images.tracker import TrackerSettings, setup_configurations, write_handeye_dataset
from synthetic_images.world import default_world


@pytest.fixture(scope="module")
def world():
    return default_world(0, kind="clean")


@pytest.fixture(scope="module")
def ds(world, tmp_path_factory):
    from synthetic_images.visibility import visible_pool

    d = tmp_path_factory.mktemp("cli")
    q = visible_pool(world, 12, np.random.default_rng(4), margin=0.05)
    cfg = PoseTable([f"c{i:02d}" for i in range(len(q))], np.arange(len(q)), q)
    write_handeye_dataset(world, d, cfg, np.random.default_rng(8), plan=setup_configurations(world))
    return d


@pytest.fixture(scope="module")
def handeye_json(ds, tmp_path_factory):
    out = tmp_path_factory.mktemp("out") / "handeye.json"
    assert main(["-q", "handeye", "--dataset", str(ds), "--poses-cam", str(ds / "poses_cam.csv"),
                 "--out", str(out), "--plot", str(out.with_suffix(".png"))]) == 0
    return out


def _run(argv, capsys):
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_handeye_and_poses(ds, handeye_json, tmp_path, capsys):
    he = load_handeye(handeye_json)
    assert he.K == 8 and he.trusted and he.method == "combined"
    d = json.loads(handeye_json.read_text())
    assert {"T_c_0", "T_K_m1", "axes", "consistency", "classic_solvers"} <= set(d)
    out = tmp_path / "poses.csv"
    rc, text, err = _run(["poses", "--dataset", str(ds), "--handeye", str(handeye_json),
                          "--poses-cam", str(ds / "poses_cam.csv"), "--out", str(out)], capsys)
    assert rc == 0, err
    t = read_pose_table(out, k=8)
    assert t.n == 12 and t.sigma_pos_mm is not None and np.all(t.sigma_pos_mm > 0)
    assert "12 configuration(s) in the pose table" in text
    # without --handeye the transforms are computed on the fly: same poses
    out2 = tmp_path / "poses2.csv"
    rc, _, err = _run(["-q", "poses", "--dataset", str(ds), "--poses-cam",
                       str(ds / "poses_cam.csv"), "--out", str(out2)], capsys)
    assert rc == 0, err
    assert np.allclose(read_pose_table(out2).T_0_K, t.T_0_K, atol=1e-9)


def test_without_opencv(ds, handeye_json, tmp_path, capsys, monkeypatch):
    # a core install (no vision extra): the classic solvers cannot run, the rest can
    monkeypatch.setitem(sys.modules, "cv2", None)
    out = tmp_path / "he.json"
    argv = ["handeye", "--dataset", str(ds), "--poses-cam", str(ds / "poses_cam.csv"),
            "--out", str(out)]
    rc, _, err = _run(argv, capsys)
    assert rc == 2 and err.count("\n") == 1 and not out.exists()
    assert "without --no-classic needs the vision extra (cv2 is not installed)" in err
    rc, _, err = _run(["-q", *argv, "--no-classic"], capsys)
    assert rc == 0 and not err
    assert np.allclose(load_handeye(out).T_c_0, load_handeye(handeye_json).T_c_0, atol=1e-9)
    rc, _, err = _run(["-q", "poses", "--dataset", str(ds), "--handeye", str(out),
                       "--poses-cam", str(ds / "poses_cam.csv"), "--out",
                       str(tmp_path / "poses.csv")], capsys)
    assert rc == 0 and read_pose_table(tmp_path / "poses.csv", k=8).n == 12


def _bad_copy(ds, tmp_path, edit):
    d = tmp_path / "bad"
    shutil.copytree(ds, d)
    edit(d)
    return d


def _drop_sweep7(d):
    p = d / "tracker" / "tracker.json"
    m = json.loads(p.read_text())
    m["sweeps"] = [s for s in m["sweeps"] if s["joint"] != 7]
    p.write_text(json.dumps(m))


def _few_touches(d):
    p = d / "tracker" / "touches.csv"
    lines = p.read_text().splitlines()
    face = [i for i, l in enumerate(lines) if l.startswith("trk-setup,marker-1,face")]
    p.write_text("\n".join(l for i, l in enumerate(lines) if i not in face[1:]) + "\n")


def _swap_labels(d):
    p = d / "tracker" / "touches.csv"
    text = p.read_text().replace("trk-j8-p12,marker-1", "TMP").replace(
        "trk-j8-p24,marker-1", "trk-j8-p12,marker-1").replace("TMP", "trk-j8-p24,marker-1")
    p.write_text(text)


def _bad_feature(d):
    p = d / "tracker" / "touches.csv"
    lines = p.read_text().splitlines()
    lines[3] = lines[3].replace(",face,", ",top,").replace(",edge+x,", ",top,")
    p.write_text("\n".join(lines) + "\n")


def _shift_marker2(d):
    p = d / "tracker" / "touches.csv"
    out = []
    for l in p.read_text().splitlines():
        f = l.split(",")
        if f[1] == "marker-2":
            f[3] = f"{float(f[3]) + 0.3:.6f}"
        out.append(",".join(f))
    p.write_text("\n".join(out) + "\n")


def _no_tracker(d):
    shutil.rmtree(d / "tracker")


@pytest.mark.parametrize("edit, message", [
    (_drop_sweep7, "no sweep of joint 7"),
    (_few_touches, "1 face touch"),
    (_swap_labels, "labelled with another configuration"),
    (_bad_feature, "feature 'top' does not fit marker target"),
    (_no_tracker, "tracker folder not found"),
    (_shift_marker2, "disagree.*use --force"),
])
def test_bad_input_writes_nothing(ds, tmp_path, capsys, edit, message):
    d = _bad_copy(ds, tmp_path, edit)
    out = tmp_path / "res" / "handeye.json"
    rc, _, err = _run(["handeye", "--dataset", str(d), "--poses-cam", str(d / "poses_cam.csv"),
                       "--out", str(out), "--no-classic"], capsys)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("elastocal handeye: error:")
    import re

    assert re.search(message, lines[0]), lines[0]
    assert "Traceback" not in err
    assert not out.exists()


def test_short_arc_refused_then_forced(world, tmp_path, capsys):
    st = TrackerSettings(sweep_k_deg=(-12, -6, 0, 6, 12))
    plan = setup_configurations(world, st)
    from synthetic_images.visibility import visible_pool

    q = visible_pool(world, 4, np.random.default_rng(5), margin=0.05)
    write_handeye_dataset(world, tmp_path, PoseTable([f"c{i}" for i in range(4)], np.arange(4), q),
                          3, st, plan)
    out = tmp_path / "he.json"
    argv = ["handeye", "--dataset", str(tmp_path), "--poses-cam", str(tmp_path / "poses_cam.csv"),
            "--out", str(out), "--no-classic"]
    rc, _, err = _run(argv, capsys)
    assert rc == 2 and "< 30 deg" in err and not out.exists()
    rc, text, err = _run(argv + ["--force"], capsys)
    assert rc == 0 and out.exists() and "< 30 deg" in text


def test_poses_refuses_untrusted_handeye(ds, tmp_path, capsys):
    d = _bad_copy(ds, tmp_path, _shift_marker2)
    he = tmp_path / "he.json"
    rc, _, err = _run(["-q", "handeye", "--dataset", str(d), "--poses-cam",
                       str(d / "poses_cam.csv"), "--out", str(he), "--force", "--no-classic"],
                      capsys)
    assert rc == 0 and he.exists() and "written with --force" in err
    out = tmp_path / "poses.csv"
    rc, _, err = _run(["poses", "--dataset", str(d), "--handeye", str(he), "--poses-cam",
                       str(d / "poses_cam.csv"), "--out", str(out)], capsys)
    assert rc == 2 and "not trusted" in err and not out.exists()


def test_poses_bad_camera_file(ds, handeye_json, tmp_path, capsys):
    pc = tmp_path / "poses_cam.csv"
    text = (ds / "poses_cam.csv").read_text().splitlines()
    text[2] = text[2].replace(",ok", ",ok").split(",")
    text[2][9] = "2.0"  # qw: no longer a unit quaternion
    text[2] = ",".join(text[2])
    pc.write_text("\n".join(text) + "\n")
    out = tmp_path / "poses.csv"
    rc, _, err = _run(["poses", "--dataset", str(ds), "--handeye", str(handeye_json),
                       "--poses-cam", str(pc), "--out", str(out)], capsys)
    assert rc == 2 and "row 2" in err and "quaternion" in err and not out.exists()
    rc, _, err = _run(["poses", "--dataset", str(ds), "--handeye", str(handeye_json),
                       "--poses-cam", str(tmp_path / "none.csv"), "--out", str(out)], capsys)
    assert rc == 2 and "not found" in err and not out.exists()


def test_no_camera_poses_and_no_images(ds, tmp_path, capsys):
    d = _bad_copy(ds, tmp_path, lambda d: None)
    out = tmp_path / "he.json"
    rc, _, err = _run(["handeye", "--dataset", str(d), "--out", str(out)], capsys)
    assert rc == 2 and "no images/ folder" in err and not out.exists()


def test_plot_is_written(handeye_json):
    png = handeye_json.with_suffix(".png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


def test_images_are_processed_when_no_poses_cam(world, tmp_path, capsys):
    """A small rendered dataset (reduced camera, one frame): handeye runs the vision first
    and keeps its poses_cam.csv next to the output."""
    from synthetic_images.dataset import write_dataset
    from synthetic_images.render import scaled_camera
    from synthetic_images.visibility import visible_pool

    q = visible_pool(world, 3, np.random.default_rng(6), margin=0.05)
    cfg = PoseTable([f"c{i}" for i in range(3)], np.arange(3), q)
    d = tmp_path / "ds"
    write_dataset(world, cfg, d, frames=1, camera=scaled_camera(world.camera, 0.25), workers=1,
                  progress=False)
    out = tmp_path / "res" / "he.json"
    rc, _, err = _run(["-q", "handeye", "--dataset", str(d), "--out", str(out), "--no-classic"],
                      capsys)
    assert rc == 0, err
    assert out.is_file() and (out.parent / "poses_cam.csv").is_file()
    he = load_handeye(out)
    e = np.linalg.norm(he.T_c_0[:3, 3] - world.T_c_0[:3, 3])
    assert e < 0.5  # a 1280-pixel camera and one frame: still well under a millimetre
