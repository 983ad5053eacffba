"""Row sigmas from motion-capture plateau spreads (FIGAROH's marker_std_mm, or any spread and
sample-count columns): the rule std / sqrt(n), the spread itself without n, and the console
line on what that floor leaves out."""

import csv
from pathlib import Path

import numpy as np

from calib.robot.urdf import read_urdf
from calib.robot.urdf_convert import robot_from_urdf
from calib.tables.importers import plateau_sigma_mm
from calib.tables.pointtable import read_point_table
from elastocal.cli import main

DATA = Path(__file__).parents[2] / "data" / "tiago"
URDF = DATA / "tiago_arm.urdf"
TRAIN = DATA / "qualisys_2021-11-30_static_postures.csv"


def _robot():
    return robot_from_urdf(read_urdf(URDF).chain("base_footprint", "wrist_ft_tool_link"))


def test_rule():
    s, dof = plateau_sigma_mm([0.4, 0.3], [16, 100])
    assert np.allclose(s, [0.1, 0.03]) and np.allclose(dof, [45, 297])
    s, dof = plateau_sigma_mm([0.4])
    assert np.allclose(s, [0.4]) and dof is None


def test_figaroh_marker_spread_becomes_the_rows_sigma(tmp_path, capsys):
    out = tmp_path / "p.csv"
    assert main(["import-points", str(TRAIN), "--format", "figaroh", "--robot", str(URDF),
                 "--sigma-from-spread", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "the spread itself" in text and "systematic error" in text
    assert max(len(s) for s in text.splitlines() if "floor" in s) <= 160  # (the first names the path)
    table = read_point_table(out, _robot())
    spread = np.array([float(r["marker_std_mm"]) for r in csv.DictReader(open(TRAIN))])
    assert np.allclose(table.sigma_pos_mm, np.repeat(spread, 4), rtol=1e-5)
    # the floor printed is the RMS of the row sigmas (per component)
    floor = float(np.sqrt(np.mean(np.repeat(spread, 4) ** 2)))
    assert f"noise floor {floor:.3f} mm" in text


def test_wide_spread_and_count(tmp_path, capsys):
    rows = list(csv.DictReader(open(TRAIN)))
    path = tmp_path / "wide.csv"
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["x1", "y1", "z1", "a1", "std", "n"])
        for i, r in enumerate(rows):
            w.writerow([r["x1"], r["y1"], r["z1"], r["arm_1_joint"], r["marker_std_mm"], 10 + i])
    out = tmp_path / "p.csv"
    assert main(["-q", "import-points", str(path), "--point", "1=x1,y1,z1", "--point-unit", "m",
                 "--joint", "q1=a1:rad", "--spread-column", "std", "--count-column", "n",
                 "--out", str(out)]) == 0
    text = out.read_text().splitlines()
    head = text[0].split(",")
    sig = np.array([float(t.split(",")[head.index("sigma_mm")]) for t in text[1:]])
    dof = np.array([float(t.split(",")[head.index("sigma_dof")]) for t in text[1:]])
    n = 10 + np.arange(len(rows))
    spread = np.array([float(r["marker_std_mm"]) for r in rows])
    assert np.allclose(sig, spread / np.sqrt(n), rtol=1e-5) and np.allclose(dof, 3 * (n - 1))
    bad = tmp_path / "bad.csv"
    bad.write_text(path.read_text().replace(f",{rows[2]['marker_std_mm']},12", ",-1,12"))
    rc = main(["import-points", str(bad), "--point", "1=x1,y1,z1", "--point-unit", "m",
               "--joint", "q1=a1:rad", "--spread-column", "std", "--out", str(tmp_path / "o.csv")])
    err = capsys.readouterr().err
    assert rc != 0 and "row 3" in err and "std" in err and not (tmp_path / "o.csv").exists()
