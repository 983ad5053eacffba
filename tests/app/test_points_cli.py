"""The command line with a URDF robot and point tables: import-points (and its bad inputs),
calibrate, predict, diagnose, export-urdf and its round trip."""

import json
import os
import re
from pathlib import Path

import numpy as np
import pytest

from calib.calibration import Calibration
from calib.robot.kinematics import forward_kinematics
from calib.robot.urdf_export import rigid_offsets
from elastocal.cli import main
from elastocal.worlds.urdf_world import reference_fk, urdf_q_units

DATA = Path(__file__).parents[1] / "data" / "tiago"
URDF = DATA / "tiago_arm.urdf"
TRAIN = DATA / "qualisys_2021-11-30_static_postures.csv"
CHAIN = ["--robot", str(URDF), "--base", "base_footprint", "--tip", "wrist_ft_tool_link"]


def run(args, capsys):
    rc = main(args)
    out = capsys.readouterr()
    return rc, out.out, out.err


@pytest.fixture(scope="module")
def points(tmp_path_factory):
    path = tmp_path_factory.mktemp("pts") / "train.csv"
    assert main(["-q", "import-points", str(TRAIN), "--format", "figaroh", "--robot", str(URDF),
                 "--out", str(path)]) == 0
    return path


def test_import_figaroh_keeps_the_data(points):
    text = points.read_text().splitlines()
    header = text[0].split(",")
    assert "torso_lift_joint_mm" in header and "arm_7_joint_deg" in header
    assert len(text) == 1 + 37 * 4
    first = dict(zip(header, text[1].split(",")))
    # row 1 of the file: torso 0.2370829857405383 m, arm_1 1.2206228533457346 rad, x1 0.38029... m
    assert float(first["torso_lift_joint_mm"]) == pytest.approx(237.0829857405383, abs=1e-9)
    assert float(first["arm_1_joint_deg"]) == pytest.approx(np.degrees(1.2206228533457346), abs=1e-9)
    assert float(first["x_mm"]) == pytest.approx(380.2958920597143, abs=1e-6)
    assert first["point"] == "1" and first["seq"] == "1"


def test_calibrate_predict_diagnose_export(points, tmp_path, capsys):
    out = tmp_path / "cal"
    rc, text, _ = run(["calibrate", *CHAIN, "--points", str(points), "--geometry", "full",
                       "--no-chebyshev", "--out", str(out)], capsys)
    assert rc == 0
    assert "gauge:" in text and "chebyshev.j1.z0_mm: absorbed by" in text
    assert "registration T_meas_base" in text and "tool points in the measured frame" in text
    pred = tmp_path / "pred.csv"
    rc, _, _ = run(["predict", "--model", str(out / "model.json"), "--configs", str(points),
                    "--out", str(pred)], capsys)
    assert rc == 0
    lines = pred.read_text().splitlines()
    assert lines[0] == "config,point,x_mm,y_mm,z_mm" and len(lines) == 1 + 37 * 4
    rc, text, _ = run(["diagnose", "--model", str(out / "model.json"), "--points", str(points),
                       "--folds", "3"], capsys)
    # the diagnosis screens outliers first (docs/identification.md, "Outliers"): on this
    # real session, with no stated noise, a row is left out only when the model plus its
    # smooth misfit cannot explain it (none here, issue 18); every row is accounted for, and
    # the outlier line is printed only when a row is flagged
    assert rc == 0
    used = re.search(r"(\d+) configurations \((\d+) rows\)", text)
    flagged = re.search(r"outliers: (\d+|none) of 148 rows", text)
    assert used, text[:400]
    n_flagged = 0 if flagged is None or flagged[1] == "none" else int(flagged[1])
    assert int(used[2]) + n_flagged == 148 and n_flagged <= 0.1 * 148
    # export: the calibrated URDF's own FK is the model's rigid FK
    urdf_out = tmp_path / "calibrated.urdf"
    rc, text, _ = run(["export-urdf", "--model", str(out / "model.json"), "--out", str(urdf_out)],
                      capsys)
    assert rc == 0 and "origins of 7 joints corrected" in text
    cal = Calibration.load(out / "model.json")
    robot = cal.robot
    off, left_out = rigid_offsets(cal.model, cal.params)
    assert left_out == []
    q = robot.random_configurations(100, rng=3)
    T_model = forward_kinematics(robot, q, off[None])
    T_urdf = reference_fk(urdf_out.read_text(), "base_footprint", "wrist_ft_tool_link",
                          urdf_q_units(robot, q))
    assert np.abs(T_model[:, :3, 3] - T_urdf[:, :3, 3]).max() < 1e-9
    assert np.abs(T_model[:, :3, :3] - T_urdf[:, :3, :3]).max() < 1e-12
    # everything but the moving joints' origins is untouched
    strip = re.compile(r"<origin\b[^>]*/>")
    before, after = URDF.read_text(), urdf_out.read_text()
    assert strip.sub("", before) == strip.sub("", after)
    changed = [a for a, b in zip(strip.findall(after), strip.findall(before)) if a != b]
    assert len(changed) == 7


def _wide(tmp_path, rows, header="x1,y1,z1,t,a"):
    path = tmp_path / "wide.csv"
    path.write_text("\n".join([header, *rows]) + "\n")
    return path


GOOD = ["0.1,0.2,0.3,0.10,10", "0.4,0.1,0.2,0.20,20", "0.3,0.5,0.1,0.25,-15"]


@pytest.mark.parametrize("rows, extra, message", [
    (GOOD, ["--joint", "torso_lift_joint=t:m", "--joint", "arm_1_joint=b:rad"],
     "column 'b': missing column"),
    (GOOD, ["--joint", "torso_lift_joint=t:m", "--joint", "arm_1_joint=a:rad"],
     "in rad reaches 20, beyond 2 pi: degrees"),
    ([r.replace(",10", ",400") for r in GOOD], ["--joint", "torso_lift_joint=t:m",
                                               "--joint", "arm_1_joint=a:deg"], "beyond 2 pi"),
    ([",".join(r.split(",")[:3] + ["150", r.split(",")[4]])
      for r in GOOD], ["--joint", "torso_lift_joint=t:m", "--joint", "arm_1_joint=a:deg",
                       "--robot", str(URDF)],
     r"torso_lift_joint' spans 1.5e\+05..1.5e\+05 mm, far outside its limits 0..350: is its "
     "unit m"),
    ([r.replace("0.", "0.000", 3) for r in GOOD], ["--joint", "torso_lift_joint=t:m",
                                                  "--joint", "arm_1_joint=a:deg"],
     "1000x off \\(metres given as mm\\)"),
    (GOOD[:1] + ["0.4,nan,0.2,0.20,20"] + GOOD[2:], ["--joint", "torso_lift_joint=t:m",
                                                    "--joint", "arm_1_joint=a:deg"],
     "row 2, column 'y1': value is nan"),
    (GOOD[:1] + ["0.4,abc,0.2,0.20,20"] + GOOD[2:], ["--joint", "torso_lift_joint=t:m",
                                                    "--joint", "arm_1_joint=a:deg"],
     "'abc' is not a number"),
    (GOOD, ["--joint", "torso_lift_joint=t:furlong"], "unit must be m, mm, rad or deg"),
])
def test_import_wide_bad_inputs_one_line_each(tmp_path, capsys, rows, extra, message):
    path = _wide(tmp_path, rows)
    unit = "mm" if "metres given" in message else "m"
    rc, _, err = run(["import-points", str(path), "--out", str(tmp_path / "p.csv"),
                      "--point", "1=x1,y1,z1", "--point-unit", unit, *extra], capsys)
    assert rc == 2, err
    assert len(err.strip().splitlines()) == 1 and re.search(message, err), err
    assert not (tmp_path / "p.csv").exists()


def test_import_skip_nan_and_figaroh_bad_columns(tmp_path, capsys):
    path = _wide(tmp_path, GOOD[:1] + ["0.4,nan,0.2,0.20,20"] + GOOD[2:])
    rc, text, _ = run(["import-points", str(path), "--out", str(tmp_path / "p.csv"), "--point",
                       "1=x1,y1,z1", "--point-unit", "m", "--joint", "torso_lift_joint=t:m",
                       "--joint", "arm_1_joint=a:deg", "--skip-nan"], capsys)
    assert rc == 0 and "1 row(s) with a NaN left out" in text
    bad = tmp_path / "fig.csv"
    bad.write_text(TRAIN.read_text().replace("marker_std_mm", "colour", 1))
    rc, _, err = run(["import-points", str(bad), "--format", "figaroh", "--robot", str(URDF),
                      "--out", str(tmp_path / "f.csv")], capsys)
    assert rc == 2 and "column 'colour': unknown column" in err
    meters_as_mm = tmp_path / "mm.csv"
    head, *body = TRAIN.read_text().splitlines()
    scaled = []
    for line in body:
        v = line.split(",")
        v[:12] = [repr(float(x) * 1000) for x in v[:12]]
        scaled.append(",".join(v))
    meters_as_mm.write_text("\n".join([head, *scaled]) + "\n")
    rc, _, err = run(["import-points", str(meters_as_mm), "--format", "figaroh", "--robot",
                      str(URDF), "--out", str(tmp_path / "g.csv")], capsys)
    assert rc == 2 and "1000x off (mm given as metres)" in err


def test_lab_with_points_and_validation(points, tmp_path, capsys):
    other = tmp_path / "val.csv"
    assert main(["-q", "import-points", str(DATA / "qualisys_2021-11-26_static_postures.csv"),
                 "--format", "figaroh", "--robot", str(URDF), "--out", str(other)]) == 0
    out = tmp_path / "lab"
    rc, text, _ = run(["lab", *CHAIN, "--points", str(points), "--validate", str(other),
                       "--geometry", "offsets", "--no-chebyshev", "--max-steps", "0",
                       "--out", str(out)], capsys)
    assert rc == 0
    # the 4-point offsets fit scored on all points of the other session: bench_tiago's
    # least-squares fit gives 4.845 mm; the default Huber screen leaves out one point row of
    # the training session here (014/3), measured 4.873 mm; 0.05 mm margin
    val = re.search(r"validation (\d+\.\d+) mm", text)
    assert val and abs(float(val[1]) - 4.845) < 0.05, text[:300]
    assert "validation RMS (mm)" in (out / "lab.md").read_text()


def test_lab_chooses_on_validation(points, tmp_path, capsys):
    """--validate chooses: one step among the load-friction candidates (a short search, the
    bench runs the whole library) names arm_6's lost motion, about 35 mrad (FIGAROH's guess
    for arm_6 play: 40 mrad), and the files record the choice."""
    other = tmp_path / "val.csv"
    assert main(["-q", "import-points", str(DATA / "qualisys_2021-11-26_static_postures.csv"),
                 "--format", "figaroh", "--robot", str(URDF), "--out", str(other)]) == 0
    out = tmp_path / "lab"
    rc, text, _ = run(["lab", *CHAIN, "--points", str(points), "--validate", str(other),
                       "--geometry", "full", "--effects-tried", "load-friction", "--max-steps", "1",
                       "--out", str(out)], capsys)
    assert rc == 0, text
    words = re.search(r"load-friction on joint 7 \(arm_6_joint\): coulomb_rad (-?\d\.\d+)", text)
    assert words and 0.025 < abs(float(words[1])) < 0.045, text[:600]
    assert "chosen on" in text and "--effects load-friction:joints=7" in text
    lab = json.loads((out / "lab.json").read_text())
    assert lab["selection"]["chosen"] == ("--geometry full --no-chebyshev --effects "
                                          "load-friction:joints=7")
    assert "Chosen on the validation session" in (out / "lab.md").read_text()


def test_design_on_a_urdf_chain(tmp_path, capsys):
    """design takes the URDF chain like calibrate: the model is reduced to what poses at the
    candidates determine (the torso's offset and the next joint's d are one direction), so
    log det is finite; the table names the URDF joints (mm for the torso) and reads back
    as the configurations of a point table."""
    from calib.robot.urdf_convert import load_robot_description
    from calib.tables.robot_tables import read_measurements

    out = tmp_path / "design.csv"
    rc, text, _ = run(["design", *CHAIN, "--n", "60", "--pool", "800", "--random-trials", "2",
                       "--out", str(out)], capsys)
    assert rc == 0 and "inf" not in text.split("DETMAX lowers")[0].split("selection")[1]
    header = out.read_text().splitlines()[0].split(",")
    assert "torso_lift_joint_mm" in header and "arm_7_joint_deg" in header
    robot = load_robot_description(URDF, "base_footprint", "wrist_ft_tool_link")
    table = read_measurements(robot, configs=out, require=False)
    assert table.n == 60 and np.all(robot.within_limits(table.q_rad, tol_rad=1e-6))


@pytest.mark.parametrize("command", ["import-points", "import-poses"])
def test_importers_never_write_over_their_input_through_a_hard_link(tmp_path, capsys, command):
    # the importers use the project's output rule (same file by device and inode), not a
    # path comparison: a hard link to the input is refused and the input stays as it was
    src = Path(__file__).resolve().parents[1] / "data" / "ur10_handeye"
    inp = tmp_path / "in.csv"
    inp.write_bytes((src / "calibration.csv").read_bytes())
    os.link(inp, tmp_path / "hard.csv")
    args = [command, str(inp), "--robot", str(src / "ur10_robot.urdf"), "--out",
            str(tmp_path / "hard.csv")]
    if command == "import-points":
        args += ["--format", "wide"]
    rc, _, err = run(args, capsys)
    assert rc == 2 and "same file as the input" in err
    assert inp.read_bytes() == (src / "calibration.csv").read_bytes()
