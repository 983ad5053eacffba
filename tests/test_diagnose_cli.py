"""`elastocal diagnose` end to end: the JSON contract, the spec round trip through
`calibrate --effects`, the report folder, and bad input."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from calib import Calibration, read_pose_table, save_robot, write_pose_table
from calib.lab.diagnose import diagnose
from elastocal.cli import main
from synthetic_images.planted import planted_dataset

KEYS = {"noise_floor_mm", "heldout_rms_mm", "suggestions"}
SUGGESTION_KEYS = {"effect", "joints", "spec", "heldout_before_mm", "heldout_after_mm", "explanation",
                   "p_value", "q_value", "f_statistic", "absorption"}


@pytest.fixture(scope="module")
def planted(tmp_path_factory):
    d = tmp_path_factory.mktemp("diag")
    ds = planted_dataset("backlash", k=8, joints=5, seed=7, signature_mm=0.15)
    save_robot(d / "robot.toml", ds.robot)
    write_pose_table(d / "poses.csv", ds.poses)
    assert main(["-q", "calibrate", "--robot", str(d / "robot.toml"), "--poses", str(d / "poses.csv"),
                 "--out", str(d / "cal")]) == 0
    return d, ds


def test_diagnose_json_contract_and_spec_round_trip(planted, capsys):
    d, ds = planted
    out = d / "diag.json"
    rc = main(["diagnose", "--model", str(d / "cal" / "model.json"), "--poses", str(d / "poses.csv"),
               "--json", str(out)])
    text = capsys.readouterr().out
    assert rc == 0
    assert "backlash" in text and "joint 5" in text and "noise floor" in text
    js = json.loads(out.read_text())
    assert KEYS <= set(js) and "noise_source" in js  # fixed keys kept; keys are only added
    top = js["suggestions"][0]
    assert SUGGESTION_KEYS <= set(top)
    assert top["effect"] == "backlash" and top["joints"] == [5]
    assert top["heldout_after_mm"] < 0.8 * top["heldout_before_mm"]
    assert top["heldout_after_mm"] <= 1.3 * js["noise_floor_mm"]
    assert js["heldout_rms_mm"] == pytest.approx(top["heldout_before_mm"])
    # the spec is accepted verbatim by calibrate --effects, and the error falls as promised
    assert main(["-q", "calibrate", "--robot", str(d / "robot.toml"), "--poses", str(d / "poses.csv"),
                 "--out", str(d / "cal2"), "--effects", top["spec"]]) == 0
    assert main(["-q", "diagnose", "--model", str(d / "cal2" / "model.json"), "--poses",
                 str(d / "poses.csv"), "--json", str(d / "diag2.json")]) == 0
    js2 = json.loads((d / "diag2.json").read_text())
    assert js2["suggestions"] == []
    assert js2["heldout_rms_mm"] == pytest.approx(top["heldout_after_mm"], rel=0.02)
    cal2 = Calibration.load(d / "cal2" / "model.json")
    assert abs(cal2.value("backlash.j5.offset_rad")) > 5 * cal2.identifiability.std[
        cal2.model.index("backlash.j5.offset_rad")]


def test_report_folder(planted, tmp_path):
    d, _ = planted
    rep = tmp_path / "report"
    assert main(["-q", "diagnose", "--model", str(d / "cal" / "model.json"), "--poses",
                 str(d / "poses.csv"), "--report", str(rep)]) == 0
    pngs = sorted(p.name for p in rep.glob("*.png"))
    for name in ("residual_per_configuration.png", "residual_components.png",
                 "residual_vs_joint_angles.png", "residual_vs_time.png", "residual_vs_load.png",
                 "residual_vs_camera_depth.png"):
        assert name in pngs
    assert any(n.startswith("partial_1_backlash") for n in pngs)
    for p in rep.glob("*.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    full = json.loads((rep / "diagnosis.json").read_text())
    assert full["suggestions"][0]["effect"] == "backlash" and full["candidates"]
    assert "backlash" in (rep / "diagnosis.md").read_text()


def test_diagnose_does_not_change_its_inputs(planted):
    d, _ = planted
    cal = Calibration.load(d / "cal" / "model.json")
    poses = read_pose_table(d / "poses.csv", k=cal.robot.k)
    before = (cal.params.copy(), copy.deepcopy(cal.model.to_dict()), poses.T_0_K.copy(), poses.q_rad.copy())
    res = diagnose(cal, poses)
    assert np.array_equal(cal.params, before[0]) and cal.model.to_dict() == before[1]
    assert np.array_equal(poses.T_0_K, before[2]) and np.array_equal(poses.q_rad, before[3])
    assert res.model is not cal.model or res.params is not cal.params


def test_bad_input_one_line_no_output(planted, tmp_path, capsys):
    d, _ = planted
    out = tmp_path / "x.json"
    model = str(d / "cal" / "model.json")
    poses = str(d / "poses.csv")
    cases = [
        ["diagnose", "--model", str(tmp_path / "missing.json"), "--poses", poses, "--json", str(out)],
        ["diagnose", "--model", model, "--poses", poses, "--json", str(out), "--fdr", "2"],
        ["diagnose", "--model", model, "--poses", poses, "--json", str(out), "--effects-tried", "gears"],
    ]
    bad_cam = tmp_path / "cam.json"
    bad_cam.write_text('{"T_c_0": [[1, 0], [0, 1]]}')
    cases.append(["diagnose", "--model", model, "--poses", poses, "--json", str(out),
                  "--camera", str(bad_cam)])
    # a pose table with the wrong number of joints
    lines = (d / "poses.csv").read_text().splitlines()
    hdr = lines[0].split(",")
    drop = hdr.index("q8_deg")
    wrong = tmp_path / "wrong.csv"
    wrong.write_text("\n".join(",".join(c for i, c in enumerate(ln.split(",")) if i != drop) for ln in lines))
    cases.append(["diagnose", "--model", model, "--poses", str(wrong), "--json", str(out)])
    for argv in cases:
        rc = main(argv)
        err = capsys.readouterr().err.strip()
        assert rc == 2, argv
        assert err.count("\n") == 0 and "error" in err and "Traceback" not in err, err
        assert not out.exists()


def test_known_camera_pose_is_used(tmp_path):
    ds = planted_dataset("camera-scale", k=8, seed=3, signature_mm=0.2)
    save_robot(tmp_path / "robot.toml", ds.robot)
    write_pose_table(tmp_path / "poses.csv", ds.poses)
    (tmp_path / "cam.json").write_text(json.dumps({"T_c_0": ds.T_c_0.tolist()}))
    assert main(["-q", "calibrate", "--robot", str(tmp_path / "robot.toml"), "--poses",
                 str(tmp_path / "poses.csv"), "--out", str(tmp_path / "cal")]) == 0
    assert main(["-q", "diagnose", "--model", str(tmp_path / "cal" / "model.json"), "--poses",
                 str(tmp_path / "poses.csv"), "--json", str(tmp_path / "d.json"),
                 "--camera", str(tmp_path / "cam.json")]) == 0
    top = json.loads((tmp_path / "d.json").read_text())["suggestions"][0]
    assert top["effect"] == "camera-scale" and top["joints"] == []
    assert "camera_mm=" in top["spec"] and "axis=" in top["spec"]
    scale = top["parameters"]["camera-scale.depth_scale"]["value"]
    planted_scale = ds.truth.hidden[0].scale
    assert scale == pytest.approx(planted_scale, rel=0.15)
    assert main(["-q", "calibrate", "--robot", str(tmp_path / "robot.toml"), "--poses",
                 str(tmp_path / "poses.csv"), "--out", str(tmp_path / "cal2"),
                 "--effects", top["spec"]]) == 0
    # without the camera pose the axis is estimated and written into the spec
    assert main(["-q", "diagnose", "--model", str(tmp_path / "cal" / "model.json"), "--poses",
                 str(tmp_path / "poses.csv"), "--json", str(tmp_path / "d2.json")]) == 0
    top2 = json.loads((tmp_path / "d2.json").read_text())["suggestions"][0]
    assert top2["effect"] == "camera-scale" and "axis=" in top2["spec"] and "camera_mm" not in top2["spec"]
    axis = np.array([float(v) for v in top2["spec"].split("axis=")[1].split(":")[0].split("+")])
    T_0_c = np.linalg.inv(ds.T_c_0)
    assert abs(axis @ T_0_c[:3, 2]) > 0.99  # the camera's optical axis, up to sign
    assert main(["-q", "calibrate", "--robot", str(tmp_path / "robot.toml"), "--poses",
                 str(tmp_path / "poses.csv"), "--out", str(tmp_path / "cal3"),
                 "--effects", top2["spec"]]) == 0
