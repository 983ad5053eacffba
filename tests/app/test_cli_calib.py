"""`elastocal calibrate` / `predict` / `paper-sim` through the command line: good runs, and
every bad input of issue 2 gets one line naming the file/row/column, a non-zero exit and
no output file."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from calib.tables.posetable import read_pose_table
from elastocal.cli import main


def _rows(path):
    with open(path, newline="") as f:
        return [list(r) for r in csv.reader(f)]


def _write(path, rows):
    with open(path, "w", newline="") as f:
        csv.writer(f).writerows(rows)
    return path


@pytest.fixture(scope="module")
def p12(examples):
    return examples / "paper12-noise-free"


def _one_error_line(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "Traceback" not in err[0] and "internal error" not in err[0]
    return err[0]


def test_calibrate_then_predict_in_process(p12, tmp_path, capsys):
    out = tmp_path / "cal"
    rc = main(["calibrate", "--robot", str(p12 / "robot.toml"), "--poses", str(p12 / "poses.csv"),
               "--out", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "converged" in text and "model.json" in text
    d = json.loads((out / "model.json").read_text())
    assert d["format"] == "elastocal-model" and len(d["parameters"]) == 336
    assert {"name", "unit", "value", "std"} <= set(d["parameters"][0])
    assert d["history"] and d["identifiability"]["rank"] == 336 and d["first_step"]
    pred = tmp_path / "pred.csv"
    rc = main(["predict", "--model", str(out / "model.json"), "--configs",
               str(p12 / "test_configs.csv"), "--out", str(pred)])
    assert rc == 0
    got = read_pose_table(pred, k=12)
    truth = read_pose_table(p12 / "test_truth.csv", k=12)
    assert got.config == truth.config
    assert np.allclose(got.q_rad, truth.q_rad)
    dp = np.linalg.norm(got.T_0_K[:, :3, 3] - truth.T_0_K[:, :3, 3], axis=1)
    assert np.median(dp) < 1e-6


def test_calibrate_subprocess_and_method_option(p12, tmp_path):
    out = tmp_path / "m1"
    proc = subprocess.run(
        [sys.executable, "-m", "elastocal", "calibrate", "--robot", str(p12 / "robot.toml"),
         "--poses", str(p12 / "poses.csv"), "--out", str(out), "--method", "adaptive",
         "--option", "preset=experiment"],
        capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "method adaptive" in proc.stdout
    d = json.loads((out / "model.json").read_text())
    assert d["method"] == "adaptive" and d["converged"]
    assert d["settings"]["method_options"]["preset"] == "experiment"
    bad = subprocess.run(
        [sys.executable, "-m", "elastocal", "calibrate", "--robot", str(p12 / "robot.toml"),
         "--poses", str(tmp_path / "nope.csv"), "--out", str(tmp_path / "x")],
        capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2
    assert bad.stderr.count("\n") == 1 and "nope.csv" in bad.stderr
    assert not (tmp_path / "x").exists()


def _mutate(p12, tmp_path, name, fn):
    rows = _rows(p12 / "poses.csv")
    rows = fn(rows[0], rows)
    return _write(tmp_path / name, rows)


def _drop(col):
    def f(h, rows):
        i = h.index(col)
        return [r[:i] + r[i + 1:] for r in rows]
    return f


def _extra(h, rows):
    return [rows[0] + ["temperature_c"]] + [r + ["20"] for r in rows[1:]]


def _set(row, col, value):
    def f(h, rows):
        rows[row][h.index(col)] = value
        return rows
    return f


def _dup_seq(h, rows):
    rows[7][h.index("seq")] = rows[2][h.index("seq")]
    return rows


def _few(h, rows):
    return rows[:41]


def _constant_joint(h, rows):
    for r in rows[1:]:
        r[h.index("q12_deg")] = "10.0"
    return rows


BAD = [
    # name, mutation, words that must appear in the one-line message
    ("missing_column", _drop("qz"), ["missing_column.csv", "row 0", "'qz'"]),
    ("missing_joint", _drop("q5_deg"), ["missing_joint.csv", "'q5_deg'"]),
    ("extra_column", _extra, ["extra_column.csv", "row 0", "'temperature_c'", "unknown"]),
    ("nan", _set(5, "x_mm", "nan"), ["nan.csv", "row 5", "'x_mm'"]),
    ("text", _set(9, "q3_deg", "abc"), ["text.csv", "row 9", "'q3_deg'"]),
    ("quaternion", _set(3, "qw", "0.9"), ["quaternion.csv", "row 3", "'qw'", "norm"]),
    ("duplicate_seq", _dup_seq, ["duplicate_seq.csv", "row 7", "'seq'", "duplicate"]),
    ("few_rows", _few, ["few_rows.csv", "40 configurations", "at least 56"]),
    ("unidentifiable", _constant_joint,
     ["unidentifiable.csv", "not identifiable", "rank", "joint 12"]),
]


@pytest.mark.parametrize("name,mutation,words", BAD, ids=[b[0] for b in BAD])
def test_calibrate_bad_poses(p12, tmp_path, capsys, name, mutation, words):
    poses = _mutate(p12, tmp_path, f"{name}.csv", mutation)
    before = poses.read_bytes()
    out = tmp_path / "out"
    rc = main(["calibrate", "--robot", str(p12 / "robot.toml"), "--poses", str(poses),
               "--out", str(out)])
    assert rc != 0
    line = _one_error_line(capsys)
    for w in words:
        assert w in line, (w, line)
    assert not out.exists()
    assert poses.read_bytes() == before  # input never changed


def test_calibrate_joint_count_mismatch(p12, examples, tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(["calibrate", "--robot", str(p12 / "robot.toml"), "--poses",
               str(examples / "exp8-noisy" / "poses.csv"), "--out", str(out)])
    assert rc == 2
    line = _one_error_line(capsys)
    assert "poses.csv" in line and "8 joint" in line and "12 joints" in line
    assert not out.exists()


@pytest.mark.parametrize("args,words", [
    (["--method", "magic"], ["unknown method", "magic"]),
    (["--method", "adaptive", "--option", "preset=lab"], ["unknown preset", "lab"]),
    (["--method", "lm", "--option", "foo=1"], ["no option", "foo"]),
    (["--option", "noequals"], ["KEY=VALUE"]),
    (["--order", "-1"], ["--order"]),
])
def test_calibrate_bad_options(p12, tmp_path, capsys, args, words):
    out = tmp_path / "out"
    rc = main(["calibrate", "--robot", str(p12 / "robot.toml"), "--poses",
               str(p12 / "poses.csv"), "--out", str(out), *args])
    assert rc == 2
    line = _one_error_line(capsys)
    for w in words:
        assert w in line, (w, line)
    assert not out.exists()


def test_calibrate_out_is_a_file(p12, tmp_path, capsys):
    f = tmp_path / "taken"
    f.write_text("keep me")
    rc = main(["calibrate", "--robot", str(p12 / "robot.toml"), "--poses",
               str(p12 / "poses.csv"), "--out", str(f)])
    assert rc == 2 and "taken" in _one_error_line(capsys)
    assert f.read_text() == "keep me"


def test_predict_bad_inputs(p12, examples, tmp_path, capsys):
    pred = tmp_path / "pred.csv"
    rc = main(["predict", "--model", str(tmp_path / "missing.json"), "--configs",
               str(p12 / "test_configs.csv"), "--out", str(pred)])
    assert rc == 2 and "missing.json" in _one_error_line(capsys)
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    rc = main(["predict", "--model", str(bad), "--configs", str(p12 / "test_configs.csv"),
               "--out", str(pred)])
    assert rc == 2 and "bad.json" in _one_error_line(capsys)
    cal = tmp_path / "cal"
    assert main(["calibrate", "--robot", str(p12 / "robot.toml"), "--poses",
                 str(p12 / "poses.csv"), "--out", str(cal)]) == 0
    capsys.readouterr()
    rc = main(["predict", "--model", str(cal / "model.json"), "--configs",
               str(examples / "exp8-noisy" / "test_configs.csv"), "--out", str(pred)])
    assert rc == 2 and "test_configs.csv" in _one_error_line(capsys)
    rows = _rows(p12 / "test_configs.csv")
    rows[4][rows[0].index("q2_deg")] = "inf"
    cfg = _write(tmp_path / "inf.csv", rows)
    rc = main(["predict", "--model", str(cal / "model.json"), "--configs", str(cfg),
               "--out", str(pred)])
    line = _one_error_line(capsys)
    assert rc == 2 and "inf.csv" in line and "row 4" in line and "'q2_deg'" in line
    assert not pred.exists()


def test_paper_sim_bad_options(tmp_path, capsys):
    out = tmp_path / "ps"
    for args, word in ((["--noise", "0.06"], "--noise"),
                       (["--noisy-configs", "60,x"], "--noisy-configs"),
                       (["--methods", "default,nope"], "nope"),
                       (["--candidates", "50"], "--candidates")):
        rc = main(["paper-sim", "--out", str(out), *args])
        assert rc == 2
        assert word in _one_error_line(capsys)
        assert not out.exists()


def test_calibrate_says_what_a_physical_effect_found(tmp_path, capsys):
    """A planted compliance of joint 3, fitted with ``--effects gravity:joints=3``: the
    summary gives it in physical units with its 1-sigma (not only in model.json), clearly
    positive. (Its size is not compared with the plant's: the plant's link masses are not the
    default 1 kg links of the fit, so only the product of compliance and torque is shared.)"""
    import re

    from calib import save_robot, write_pose_table
    from synthetic_images.planted import planted_dataset

    ds = planted_dataset("compliance", k=8, joints=3, n=80, seed=2, signature_mm=0.5)
    save_robot(tmp_path / "robot.toml", ds.robot)
    write_pose_table(tmp_path / "poses.csv", ds.poses)
    capsys.readouterr()
    assert main(["calibrate", "--robot", str(tmp_path / "robot.toml"), "--poses", str(tmp_path / "poses.csv"),
                 "--geometry", "full", "--no-chebyshev", "--effects", "gravity:joints=3",
                 "--out", str(tmp_path / "cal")]) == 0
    out = capsys.readouterr().out
    m = re.search(r"gravity:joints=3: joint 3 yields ([-0-9.e]+) mrad \+/- ([0-9.e]+) mrad per N\*m", out)
    assert m, out
    assert float(m.group(1)) > 3 * float(m.group(2))  # a clear, positive compliance
