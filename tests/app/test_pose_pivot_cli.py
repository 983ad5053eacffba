"""``calibrate --pose-pivot-mm`` on the real UR10 session (tests/data/ur10_handeye): the
summary names the point the pose errors turn about, model.json keeps the noise model, a
model.json hands its pivot on, and bad values are one line with exit 2."""

import json
from pathlib import Path

import pytest

from elastocal.cli import main

UR10 = Path(__file__).parents[1] / "data" / "ur10_handeye"
CHAIN = ["--robot", str(UR10 / "ur10_robot.urdf"), "--tip", "wrist_3_link"]
FIT = ["--geometry", "full", "--no-chebyshev", "--loss", "linear"]


@pytest.fixture(scope="module")
def points(tmp_path_factory):
    path = tmp_path_factory.mktemp("ur10") / "points.csv"
    assert main(["-q", "import-poses", str(UR10 / "calibration.csv"), *CHAIN,
                 "--out", str(path)]) == 0
    return path


def _calibrate(points, out, capsys, *extra):
    rc = main(["calibrate", *CHAIN, "--points", str(points), *FIT, *extra, "--out", str(out)])
    return rc, capsys.readouterr()


def test_summary_names_the_pivot_and_model_json_keeps_it(points, tmp_path, capsys):
    rc, cap = _calibrate(points, tmp_path / "plain", capsys)
    assert rc == 0
    # measured: 431 +/- 38 mm ahead of the camera, 5.8 mrad; found without being asked
    assert "measuring side: pose errors turn about a point" in cap.out
    assert "--pose-pivot-mm estimate weighs the rows there" in cap.out
    assert all(len(line) <= 160 for line in cap.out.splitlines())
    rc, cap = _calibrate(points, tmp_path / "piv", capsys, "--pose-pivot-mm", "estimate")
    assert rc == 0 and "pose noise: turning about the pivot" in cap.out
    entry = json.loads((tmp_path / "piv" / "model.json").read_text())["settings"]["pose_noise"]
    model, first = entry["model"], entry["first_fit"]
    assert model["model"] == "pivot" and model["estimated"]
    assert 350 < first["distance_mm"] < 520 and first["pivot_mm"][2] > 0.9 * first["distance_mm"]
    assert 2e-3 < model["sigma_turn_rad"] < 6e-3  # measured 3.36 mrad per axis
    # a given pivot (from that model.json) is used as given, with the given sigmas
    rc, cap = _calibrate(points, tmp_path / "given", capsys, "--pose-pivot-mm",
                         str(tmp_path / "piv" / "model.json"), "--sigma-pos-mm", "1")
    assert rc == 0
    given = json.loads((tmp_path / "given" / "model.json").read_text())["settings"]["pose_noise"]
    assert given["model"]["pivot_mm"] == model["pivot_mm"] and not given["model"]["estimated"]


@pytest.mark.parametrize("value", ["1,2", "1,2,nan", "a,b,c"])
def test_bad_pivot_is_one_line(points, tmp_path, capsys, value):
    says = "--pose-pivot-mm: expected X,Y,Z in mm"
    rc, cap = _calibrate(points, tmp_path / "bad", capsys, "--pose-pivot-mm", value)
    assert rc == 2 and says in cap.err and "Traceback" not in cap.err
    assert not (tmp_path / "bad").exists()


def test_model_json_without_pivot_is_one_line(points, tmp_path, capsys):
    bad = tmp_path / "old.json"
    bad.write_text(json.dumps({"format": "elastocal-model", "settings": {}}))
    rc, cap = _calibrate(points, tmp_path / "out", capsys, "--pose-pivot-mm", str(bad))
    assert rc == 2 and "no pose pivot" in cap.err and "Traceback" not in cap.err
