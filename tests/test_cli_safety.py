"""Issue 10, items 1, 4 and 6, through the command line (``elastocal.cli.main`` in-process).

1. Every destructive case is refused with one line and exit 2, and the whole workspace --
   inputs, links, a user's folder, a previous output -- is byte-identical afterwards (every
   file hashed before and after, nothing created).
4. Every environment error (a file where a folder is expected, a read-only file system, a
   full disk, no permission, an impossible option value, 1e300 in a table) is one line
   naming the path, option or cell, exit 2, never "internal error".
6. The smaller items: 5-decimal quaternions accepted, too few configurations and
   configurations beyond the joint limits warned about, colour frames refused without
   --allow-colour, multiload with one model refused, model.json byte-identical between
   identical runs, outputs with the user's umask.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import shutil
import stat

import numpy as np
import pytest

from calib.calibration import Calibration, calibrate
from calib.robot.nominal import load_robot
from calib.tables.posetable import read_pose_table
from calib.utils.fileio import read_csv_rows
from calib.utils.outputs import MARKER_NAME, output_directory
from elastocal.cli import main


# ------------------------------------------------------------------------ helpers
def _snapshot(root) -> dict:
    """Every entry under ``root``: relative path -> (kind, sha256 of a file / link target)."""
    out = {}
    for d, dirs, files in os.walk(root):
        for name in dirs + files:
            p = os.path.join(d, name)
            rel = os.path.relpath(p, root)
            if os.path.islink(p):
                out[rel] = ("link", os.readlink(p))
            elif os.path.isdir(p):
                out[rel] = ("dir", "")
            else:
                with open(p, "rb") as f:
                    out[rel] = ("file", hashlib.sha256(f.read()).hexdigest())
    return out


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "Traceback" not in err[0] and "internal error" not in err[0], err[0]
    return err[0]


def _rows(path) -> list[list[str]]:
    """Header and data rows of a CSV table (the rows are edited, then written back)."""
    header, data = read_csv_rows(path)
    return [header, *data]


def _write_rows(path, rows) -> None:
    path.write_text("".join(",".join(r) + "\n" for r in rows))


@pytest.fixture(scope="module")
def exp8(examples):
    return examples / "exp8-noisy"


@pytest.fixture(scope="module")
def model_json(exp8, tmp_path_factory):
    """A model.json identified from the exp8 example (through the API, once)."""
    path = tmp_path_factory.mktemp("model") / "model.json"
    calibrate(load_robot(exp8 / "robot.toml"), read_pose_table(exp8 / "poses.csv")).save(path)
    return path


@pytest.fixture
def ws(exp8, model_json, tmp_path):
    """A user's workspace: inputs, links to them, a user's folder, a plain file, a
    previous calibrate output and a dataset folder."""
    w = tmp_path / "ws"
    w.mkdir()
    for name in ("robot.toml", "poses.csv", "test_configs.csv"):
        shutil.copy(exp8 / name, w / name)
    with output_directory(w / "cal", "calibrate") as tmp:  # a previous calibrate output
        shutil.copy(model_json, tmp / "model.json")
    (w / "link.csv").symlink_to("test_configs.csv")
    os.link(w / "test_configs.csv", w / "hard.csv")
    (w / "alias").symlink_to(".", target_is_directory=True)
    (w / "user").mkdir()
    (w / "user" / "notes.txt").write_text("the user's notes\n")
    (w / "plain.txt").write_text("a file\n")
    ds = w / "ds"
    (ds / "images" / "c0000").mkdir(parents=True)
    for name in ("camera.json", "markers.json", "dataset.json", "setup.json"):
        (ds / name).write_text("{}\n")
    shutil.copy(exp8 / "robot.toml", ds / "robot.toml")
    shutil.copy(exp8 / "test_configs.csv", ds / "configs.csv")
    (ds / "tracker").mkdir()
    (ds / "tracker" / "touches.csv").write_text("config,target,feature,x_mm,y_mm,z_mm\n")
    (w / "pc.csv").write_text("config,marker_id,role,x_mm,y_mm,z_mm,qw,qx,qy,qz\n")
    return w


# ------------------------------------------------- item 1: destructive cases refused
MODEL, CONFIGS, POSES = "{w}/cal/model.json", "{w}/test_configs.csv", "{w}/poses.csv"
ROBOT = "{w}/robot.toml"
DIAG = ["diagnose", "--model", MODEL, "--poses", POSES]
LAB = ["lab", "--robot", ROBOT, "--poses", POSES]
CAL = ["calibrate", "--robot", ROBOT, "--poses", POSES, "--order", "1"]  # 96 parameters

DESTRUCTIVE = [
    # (id, argv, words in the one line)
    ("predict-out-is-configs", ["predict", "--model", MODEL, "--configs", CONFIGS, "--out", CONFIGS],
     ["same file", "input"]),
    ("predict-out-is-model", ["predict", "--model", MODEL, "--configs", CONFIGS, "--out", MODEL],
     ["same file"]),
    ("predict-out-symlink-to-input", ["predict", "--model", MODEL, "--configs", CONFIGS,
                                      "--out", "{w}/link.csv"], ["same file"]),
    ("predict-out-hard-link-to-input", ["predict", "--model", MODEL, "--configs", CONFIGS,
                                        "--out", "{w}/hard.csv"], ["same file"]),
    ("predict-out-input-through-symlinked-folder",
     ["predict", "--model", MODEL, "--configs", CONFIGS, "--out", "{w}/alias/test_configs.csv"],
     ["same file"]),
    ("predict-out-is-a-folder", ["predict", "--model", MODEL, "--configs", CONFIGS, "--out",
                                 "{w}/user"], ["is a folder"]),
    ("diagnose-json-is-model", [*DIAG, "--json", MODEL], ["--json", "same file"]),
    ("diagnose-json-is-poses", [*DIAG, "--json", POSES], ["--json", "same file"]),
    ("diagnose-report-user-folder", [*DIAG, "--report", "{w}/user"], ["--report", "not empty"]),
    ("diagnose-report-is-a-file", [*DIAG, "--report", "{w}/plain.txt"],
     ["--report", "not a folder"]),
    ("diagnose-report-cwd", [*DIAG, "--report", "."], ["--report", "not empty"]),
    ("diagnose-report-other-command", [*DIAG, "--report", "{w}/cal"],
     ["elastocal calibrate", "not of 'elastocal diagnose'"]),
    ("lab-out-user-folder", [*LAB, "--out", "{w}/user"], ["not empty"]),
    ("lab-out-holds-inputs", [*LAB, "--out", "{w}"], ["not empty"]),
    ("lab-out-is-a-file", [*LAB, "--out", "{w}/plain.txt"], ["not a folder"]),
    ("calibrate-out-user-folder", [*CAL, "--out", "{w}/user"], ["not empty"]),
    ("calibrate-out-is-a-file", [*CAL, "--out", "{w}/plain.txt"], ["not a folder"]),
    ("design-out-is-robot", ["design", "--robot", ROBOT, "--out", ROBOT], ["same file"]),
    ("multiload-out-is-model", ["multiload", "--models", MODEL, MODEL, "--out", MODEL],
     ["same file"]),
    ("compensate-out-is-targets", ["compensate", "--model", MODEL, "--targets", POSES,
                                   "--out", POSES], ["same file"]),
    ("compensate-status-is-model", ["compensate", "--model", MODEL, "--targets", POSES,
                                    "--out", "{w}/cmd.csv", "--status", MODEL],
     ["--status", "same file"]),
    ("compensate-status-is-out", ["compensate", "--model", MODEL, "--targets", POSES,
                                  "--out", "{w}/cmd.csv", "--status", "{w}/cmd.csv"],
     ["same file"]),
    ("vision-out-is-camera", ["vision", "--dataset", "{w}/ds", "--out", "{w}/ds/camera.json"],
     ["same file"]),
    ("vision-out-in-images", ["vision", "--dataset", "{w}/ds", "--out", "{w}/ds/images/x.csv"],
     ["inside the input folder"]),
    ("handeye-out-is-robot", ["handeye", "--dataset", "{w}/ds", "--poses-cam", "{w}/pc.csv",
                              "--no-classic", "--out", "{w}/ds/robot.toml"], ["same file"]),
    ("handeye-out-is-poses-cam", ["handeye", "--dataset", "{w}/ds", "--poses-cam", "{w}/pc.csv",
                                  "--no-classic", "--out", "{w}/pc.csv"], ["same file"]),
    ("handeye-plot-is-out", ["handeye", "--dataset", "{w}/ds", "--poses-cam", "{w}/pc.csv",
                             "--no-classic", "--out", "{w}/he.json", "--plot", "{w}/he.json"],
     ["same file"]),
    ("poses-out-is-configs", ["poses", "--dataset", "{w}/ds", "--poses-cam", "{w}/pc.csv",
                              "--out", "{w}/ds/configs.csv"], ["same file"]),
    ("poses-out-in-tracker", ["poses", "--dataset", "{w}/ds", "--poses-cam", "{w}/pc.csv",
                              "--out", "{w}/ds/tracker/touches.csv"], ["inside the input folder"]),
    ("synth-out-user-folder", ["synth", "--out", "{w}/user"], ["not empty"]),
    ("synth-force-user-folder", ["synth", "--out", "{w}/user", "--force"], ["not empty"]),
    ("synth-out-other-command", ["synth", "--out", "{w}/cal", "--force"], ["elastocal calibrate"]),
    ("run-out-user-folder", ["run", "--dataset", "{w}/ds", "--out", "{w}/user"], ["not empty"]),
    ("run-out-is-a-file", ["run", "--dataset", "{w}/ds", "--out", "{w}/plain.txt"],
     ["not a folder"]),
    ("run-out-inside-dataset", ["run", "--dataset", "{w}/ds", "--out", "{w}/ds/run"],
     ["inside the input folder"]),
    ("paper-sim-out-user-folder", ["paper-sim", "--out", "{w}/user"], ["not empty"]),
    ("demo-out-user-folder", ["demo", "--out", "{w}/user"], ["not empty"]),
]


@pytest.mark.parametrize("argv,words", [c[1:] for c in DESTRUCTIVE],
                         ids=[c[0] for c in DESTRUCTIVE])
def test_destructive_output_is_refused_and_nothing_changes(ws, monkeypatch, capsys, argv, words):
    monkeypatch.chdir(ws)
    before = _snapshot(ws)
    rc = main(["-q", *[a.format(w=ws) for a in argv]])
    line = _one_line(capsys)
    assert rc == 2, line
    for word in words:
        assert word in line, (word, line)
    assert _snapshot(ws) == before  # inputs byte-identical, nothing created or removed


def test_previous_output_is_replaced_and_the_users_files_stay(ws, capsys):
    out = ws / "out"
    argv = ["-q", *[a.format(w=ws) for a in CAL], "--out", str(out)]
    assert main(argv) == 0
    first = (out / "model.json").read_bytes()
    (out / "mine.txt").write_text("kept")
    os.utime(out / "model.json", (0, 0))
    assert main(argv) == 0  # the same command replaces its previous output ...
    assert (out / "model.json").stat().st_mtime > 0 and (out / "model.json").read_bytes() == first
    assert (out / "mine.txt").read_text() == "kept"  # ... and only that
    marker = json.loads((out / MARKER_NAME).read_text())
    assert marker["command"] == "calibrate"
    assert marker["entries"] == ["model.json", "timing.json"]
    assert sorted(p.name for p in out.iterdir()) == [MARKER_NAME, "mine.txt", "model.json",
                                                     "timing.json"]
    capsys.readouterr()
    before = _snapshot(ws)  # another command may not take the folder over
    assert main(["-q", "diagnose", "--model", str(out / "model.json"), "--poses",
                 str(ws / "poses.csv"), "--report", str(out)]) == 2
    assert "elastocal calibrate" in _one_line(capsys)
    assert _snapshot(ws) == before


def test_an_empty_folder_is_fine_and_keeps_its_identity(ws):
    out = ws / "empty"
    out.mkdir()
    ino = out.stat().st_ino
    assert main(["-q", *[a.format(w=ws) for a in CAL], "--out", str(out)]) == 0
    assert out.stat().st_ino == ino and (out / "model.json").is_file()


# -------------------------------------------- item 4: environment errors, one line each
def test_a_file_where_a_folder_is_expected(ws, capsys):
    for argv in ([*[a.format(w=ws) for a in CAL], "--out", f"{ws}/plain.txt/sub"],
                 ["predict", "--model", f"{ws}/cal/model.json", "--configs",
                  f"{ws}/test_configs.csv", "--out", f"{ws}/plain.txt/p.csv"]):
        assert main(["-q", *argv]) == 2
        line = _one_line(capsys)
        assert "plain.txt" in line and "not a folder" in line, line


def _failing(real, err: int, under):
    """``real`` (os.replace / os.mkdir) raising OSError ``err`` for paths under ``under``."""
    def fake(src, *rest, **kw):
        if str(src).startswith(str(under)):
            raise OSError(err, os.strerror(err), str(src))
        return real(src, *rest, **kw)

    return fake


@pytest.mark.parametrize("err", [errno.EROFS, errno.EACCES, errno.EDQUOT])
def test_a_folder_that_cannot_be_created(ws, monkeypatch, capsys, err):
    """As root, chmod 0555 stops nothing: the system's refusal is simulated in-process."""
    monkeypatch.setattr(os, "mkdir", _failing(os.mkdir, err, ws / "ro"))
    rc = main(["-q", *[a.format(w=ws) for a in CAL], "--out", f"{ws}/ro/cal"])
    line = _one_line(capsys)
    assert rc == 2 and str(ws / "ro") in line and os.strerror(err) in line, line


def test_a_full_disk(ws, monkeypatch, capsys):
    real = os.fdopen

    class Full:
        def __init__(self, fd, *a, **kw):
            self.f = real(fd, *a, **kw)

        def write(self, data):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

    monkeypatch.setattr(os, "fdopen", Full)
    before = _snapshot(ws)
    rc = main(["-q", "predict", "--model", f"{ws}/cal/model.json", "--configs",
               f"{ws}/test_configs.csv", "--out", f"{ws}/pred.csv"])
    line = _one_line(capsys)
    assert rc == 2 and "pred.csv" in line and "No space left" in line, line
    assert _snapshot(ws) == before  # no half-written output, no temporary file left


def test_no_permission_to_replace(ws, monkeypatch, capsys):
    monkeypatch.setattr(os, "replace", _failing(os.replace, errno.EACCES, ws))
    rc = main(["-q", "predict", "--model", f"{ws}/cal/model.json", "--configs",
               f"{ws}/test_configs.csv", "--out", f"{ws}/p.csv"])
    line = _one_line(capsys)
    assert rc == 2 and "p.csv" in line and "Permission denied" in line, line
    assert not (ws / "p.csv").exists()


BAD_OPTIONS = [
    (["calibrate", "--robot", ROBOT, "--poses", POSES, "--out", "{w}/o", "--sigma-pos-mm", "-1"],
     "--sigma-pos-mm"),
    (["calibrate", "--robot", ROBOT, "--poses", POSES, "--out", "{w}/o", "--sigma-rot-rad", "nan"],
     "--sigma-rot-rad"),
    (["calibrate", "--robot", ROBOT, "--poses", POSES, "--out", "{w}/o", "--max-iter", "0"],
     "--max-iter"),
    ([*LAB, "--out", "{w}/o", "--sigma-pos-mm", "0"], "--sigma-pos-mm"),
    ([*DIAG, "--sigma-rot-rad", "-1e-4"], "--sigma-rot-rad"),
    (["design", "--robot", ROBOT, "--out", "{w}/o.csv", "--n", "0"], "--n"),
    (["design", "--robot", ROBOT, "--out", "{w}/o.csv", "--sigma-pos-mm", "inf"], "--sigma-pos-mm"),
    (["compensate", "--model", MODEL, "--targets", POSES, "--out", "{w}/o.csv", "--load-kg", "-1"],
     "--load-kg"),
    (["synth", "--out", "{w}/o", "--scale", "-1"], "--scale"),
    (["synth", "--out", "{w}/o", "--blur-px", "nan"], "--blur-px"),
    (["vision", "--dataset", "{w}/ds", "--out", "{w}/o.csv", "--workers", "0"], "--workers"),
    (["run", "--dataset", "{w}/ds", "--out", "{w}/o", "--workers", "-2"], "--workers"),
    (["handeye", "--dataset", "{w}/ds", "--out", "{w}/o.json", "--vision-floor-mm", "-1"],
     "--vision-floor-mm"),
    (["calibrate", "--robot", ROBOT, "--poses", POSES, "--out", "{w}/o", "--order", "two"],
     "--order"),
]


@pytest.mark.parametrize("argv,option", BAD_OPTIONS, ids=[f"{a[0]}{o}" for a, o in BAD_OPTIONS])
def test_an_impossible_option_value_is_one_line(ws, capsys, argv, option):
    before = _snapshot(ws)
    rc = main(["-q", *[a.format(w=ws) for a in argv]])
    line = _one_line(capsys)
    assert rc == 2 and f"argument {option}" in line, line
    assert _snapshot(ws) == before


@pytest.mark.parametrize("table,row,column,value", [
    ("poses", 3, "x_mm", "1e300"),
    ("poses", 5, "q4_deg", "-1e300"),
    ("poses", 7, "time_s", "1e300"),
    ("configs", 2, "q1_deg", "1e300"),
])
def test_a_huge_value_is_named_by_row_and_column(ws, capsys, table, row, column, value):
    name = "poses.csv" if table == "poses" else "test_configs.csv"
    rows = _rows(ws / name)
    rows[row][rows[0].index(column)] = value
    _write_rows(ws / name, rows)
    argv = ([*CAL, "--out", "{w}/o"] if table == "poses" else
            ["predict", "--model", MODEL, "--configs", CONFIGS, "--out", "{w}/o.csv"])
    rc = main(["-q", *[a.format(w=ws) for a in argv]])
    line = _one_line(capsys)
    assert rc == 2 and f"{name}, row {row}, column '{column}'" in line and "plausible" in line, line


def test_a_huge_value_in_camera_poses_is_named(tmp_path):
    from calib.utils.errors import InputError
    from handeye.poses_cam import read_poses_cam

    p = tmp_path / "pc.csv"
    p.write_text("config,marker_id,role,x_mm,y_mm,z_mm,qw,qx,qy,qz\n"
                 "c1,1,marker-1,1e300,0,400,1,0,0,0\n")
    with pytest.raises(InputError, match=r"row 1, column 'x_mm'.*plausible"):
        read_poses_cam(p)


# --------------------------------------------------------------- item 6: smaller items
def _round_quaternions(path, decimals: int, bump: float = 0.0):
    rows = _rows(path)
    iq = [rows[0].index(c) for c in ("qw", "qx", "qy", "qz")]
    for r in rows[1:]:
        for i in iq:
            r[i] = f"{float(r[i]):.{decimals}f}"
        r[iq[0]] = f"{float(r[iq[0]]) + bump:.{decimals + 3}f}"
    _write_rows(path, rows)


def test_quaternions_with_five_decimals_are_accepted(ws, capsys):
    _round_quaternions(ws / "poses.csv", 5)  # norm off by up to 1e-5 (was refused at 1e-6)
    assert main(["-q", *[a.format(w=ws) for a in CAL], "--out", f"{ws}/o"]) == 0
    capsys.readouterr()
    _round_quaternions(ws / "poses.csv", 5, bump=3e-4)  # norm off by ~3e-4: a wrong cell
    assert main(["-q", *[a.format(w=ws) for a in CAL], "--out", f"{ws}/o2"]) == 2
    line = _one_line(capsys)
    assert "row 1, column 'qw'" in line and "norm" in line, line


def test_too_few_configurations_are_warned_about(ws, capsys):
    rows = _rows(ws / "poses.csv")
    _write_rows(ws / "p27.csv", rows[:28])
    base = ["-q", "calibrate", "--robot", str(ws / "robot.toml")]  # order 2: 160 parameters
    assert main([*base, "--poses", str(ws / "p27.csv"), "--out", str(ws / "a")]) == 0
    err = capsys.readouterr().err
    # 160 parameters: 6n >= 2P needs n >= 54
    assert "27 configurations for 160 parameters: at least 54" in err, err
    assert main([*base, "--poses", str(ws / "poses.csv"), "--out", str(ws / "b"),
                 "--order", "1"]) == 0  # 40 configurations for 96 parameters: enough (32)
    assert "recommended" not in capsys.readouterr().err


def test_predict_beyond_the_joint_limits_is_warned_about(ws, capsys):
    robot = load_robot(ws / "robot.toml")
    rows = _rows(ws / "test_configs.csv")
    j = rows[0].index("q3_deg")
    over = np.degrees(robot.max_rad[2]) + 12.5
    rows[4][j], rows[9][j] = f"{over:.6f}", f"{over - 5:.6f}"
    _write_rows(ws / "c.csv", rows)
    argv = ["-q", "predict", "--model", str(ws / "cal" / "model.json"), "--out", str(ws / "p.csv")]
    assert main([*argv, "--configs", str(ws / "c.csv")]) == 0
    line = _one_line(capsys)
    assert "2 of" in line and "row 4, joint 3" in line and "12.5 deg beyond" in line, line
    assert main([*argv, "--configs", str(ws / "test_configs.csv")]) == 0
    assert capsys.readouterr().err == ""


def test_multiload_of_one_model_is_refused(ws, capsys):
    rc = main(["-q", "multiload", "--models", str(ws / "cal" / "model.json"), "--out",
               str(ws / "ml.json")])
    line = _one_line(capsys)
    assert rc == 2 and "at least two" in line and not (ws / "ml.json").exists()


def test_model_json_is_identical_between_identical_runs(ws):
    for out in ("r1", "r2"):
        assert main(["-q", *[a.format(w=ws) for a in CAL], "--out", str(ws / out)]) == 0
    assert (ws / "r1" / "model.json").read_bytes() == (ws / "r2" / "model.json").read_bytes()
    timing = json.loads((ws / "r1" / "timing.json").read_text())
    assert timing["elapsed_s"] > 0 and len(timing["iteration_elapsed_s"]) > 1
    cal = Calibration.load(ws / "r1" / "model.json")  # loads without the timings
    assert len(cal.history) == len(timing["iteration_elapsed_s"])


def test_vision_refuses_colour_frames_unless_allowed(tmp_path, capsys):
    cv2 = pytest.importorskip("cv2")
    from vision.camera import paper_camera
    from vision.markers import default_markers

    cam = paper_camera().scaled(0.05)
    cam.save(tmp_path / "camera.json")
    default_markers().save(tmp_path / "markers.json")
    rng = np.random.default_rng(0)
    grey = rng.integers(0, 255, (cam.height, cam.width), dtype=np.uint8)
    for cfg, img in (("colour", rng.integers(0, 255, (cam.height, cam.width, 3), np.uint8)),
                     ("grey-as-rgb", np.dstack([grey] * 3)), ("grey", grey)):
        (tmp_path / "images" / cfg).mkdir(parents=True)
        cv2.imwrite(str(tmp_path / "images" / cfg / "000.png"), img)
    argv = ["-q", "vision", "--images", str(tmp_path / "images"), "--camera",
            str(tmp_path / "camera.json"), "--workers", "1", "--out"]
    assert main([*argv, str(tmp_path / "a.csv")]) == 0
    err = capsys.readouterr().err
    flagged = [ln for ln in err.splitlines() if "colour-image" in ln and "/000.png" in ln]
    assert len(flagged) == 1 and "colour/000.png" in flagged[0], err
    assert main([*argv, str(tmp_path / "b.csv"), "--allow-colour"]) == 0
    assert "colour-image" not in capsys.readouterr().err


@pytest.fixture
def umask():
    old = os.umask(0o027)
    yield 0o027
    os.umask(old)


def test_outputs_follow_the_umask(ws, umask):
    cal = ws / "c"
    assert main(["-q", *[a.format(w=ws) for a in CAL], "--out", str(cal)]) == 0
    assert main(["-q", "predict", "--model", str(cal / "model.json"), "--configs",
                 str(ws / "test_configs.csv"), "--out", str(ws / "p.csv")]) == 0
    rep = ws / "rep"
    assert main(["-q", "diagnose", "--model", str(cal / "model.json"), "--poses",
                 str(ws / "poses.csv"), "--effects-tried", "harmonic", "--folds", "2",
                 "--report", str(rep), "--json", str(ws / "d.json")]) == 0
    files = [*cal.iterdir(), *rep.iterdir(), ws / "p.csv", ws / "d.json"]
    assert len(files) > 8
    for p in files:
        assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~umask, p
    for d in (cal, rep):
        assert stat.S_IMODE(d.stat().st_mode) == 0o777 & ~umask, d
