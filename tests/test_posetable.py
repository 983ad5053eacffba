"""Pose-table reading: the example files, round trips, and every bad input by name."""

import numpy as np
import pytest

from calib import InputError, read_pose_table, write_pose_table
from calib.robot.nominal import load_robot, robot_toml_text, save_robot

HEADER = "config,seq,q1_deg,q2_deg,x_mm,y_mm,z_mm,qw,qx,qy,qz\n"
GOOD = "a,0,10,20,1,2,3,1,0,0,0\nb,1,-10,5,1,2,3,0,1,0,0\n"


def write(tmp_path, text, name="t.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_reads_examples_and_roundtrips(examples, tmp_path):
    robot = load_robot(examples / "exp8-noisy" / "robot.toml")
    t = read_pose_table(examples / "exp8-noisy" / "poses.csv", k=robot.k)
    assert t.n == 40 and t.k == 8 and t.time_s is not None
    out = write_pose_table(tmp_path / "rt.csv", t)
    t2 = read_pose_table(out, k=8)
    np.testing.assert_allclose(t2.q_rad, t.q_rad, atol=1e-12)
    np.testing.assert_allclose(t2.T_0_K, t.T_0_K, atol=1e-9)
    assert t2.config == t.config


def test_robot_toml_roundtrip(examples, tmp_path):
    r = load_robot(examples / "paper12-noise-free" / "robot.toml")
    save_robot(tmp_path / "r.toml", r)
    r2 = load_robot(tmp_path / "r.toml")
    np.testing.assert_array_equal(r2.alpha_rad, r.alpha_rad)
    np.testing.assert_array_equal(r2.max_rad, r.max_rad)
    assert "[[joint]]" in robot_toml_text(r)


@pytest.mark.parametrize(
    "text, match",
    [
        (HEADER.replace(",z_mm", "") + "a,0,1,2,1,2,1,0,0,0\n", "column 'z_mm'"),
        (HEADER.replace("qz", "qz,foo") + "a,0,1,2,1,2,3,1,0,0,0,7\n", "column 'foo'"),
        (HEADER + "a,0,nan,20,1,2,3,1,0,0,0\n", "row 1, column 'q1_deg'"),
        (HEADER + "a,0,10,20,1,2,3,1,0.5,0,0\n", "row 1, column 'qw'.*norm"),
        (HEADER + "a,0,10,20,1,2,3,1,0,0,0\nb,0,1,2,1,2,3,1,0,0,0\n", "row 2, column 'seq'"),
        (HEADER + "a,0,10,20,1,2,3,1,0,0,0\na,1,1,2,1,2,3,1,0,0,0\n", "duplicate config"),
        (HEADER + "a,x,10,20,1,2,3,1,0,0,0\n", "column 'seq'"),
        (HEADER, "no data rows"),
        ("", "empty"),
    ],
)
def test_bad_tables_are_named(tmp_path, text, match):
    with pytest.raises(InputError, match=match):
        read_pose_table(write(tmp_path, text), k=2)


def test_joint_count_mismatch(tmp_path):
    with pytest.raises(InputError, match="2 joint columns.*robot has 3"):
        read_pose_table(write(tmp_path, HEADER + GOOD), k=3)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_pose_table(tmp_path / "nope.csv")


def test_approach_direction_follows_seq():
    from calib import PoseTable

    q = np.radians([[10.0, 0.0], [5.0, 5.0], [20.0, 5.0]])
    t = PoseTable(config=["x", "y", "z"], seq=[2, 0, 1], q_rad=q)
    # visiting order y (from home), z, x
    np.testing.assert_array_equal(t.approach_direction(), [[-1, -1], [1, 1], [1, 0]])


@pytest.mark.parametrize(
    "joint, match",
    [
        ("alpha_deg = 0\na_mm = 1\ntheta_deg = 0\nd_mm = 0\nmin_deg = -1\n", "missing key 'max_deg'"),
        ("alpha_deg = 0\na_mm = 1\ntheta_deg = 0\nd_mm = 0\nmin_deg = 1\nmax_deg = -1\n", "max_deg"),
        ("alpha_deg = 'x'\na_mm = 1\ntheta_deg = 0\nd_mm = 0\nmin_deg = -1\nmax_deg=1\n", "alpha_deg"),
        ("alpha_deg = 0\nlength = 1\n", "unknown key"),
    ],
)
def test_bad_robot_toml(tmp_path, joint, match):
    p = tmp_path / "r.toml"
    p.write_text("[[joint]]\n" + joint)
    with pytest.raises(InputError, match=match):
        load_robot(p)
