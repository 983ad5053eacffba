"""Motion-capture body poses (one body in another's frame) on a synthetic TALOS left chain.

The world has its own forward kinematics (an XML walk of the URDF with scipy rotations, not
calib's), a mocap frame, a waist body on base_link, an upper-body body on torso_2_link, an
end-effector body on arm_left_7_link (all placements unknown to the importer), per-body
plateau noise drawn from each body's std / sqrt(n), and one row whose end-effector body the
mocap relabelled (its orientation turned 120 deg). The importer and `calibrate` see only the
CSV a mocap export would hold.
"""

import csv
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calib.calibration import build_model, calibrate
from calib.robot.urdf import read_urdf
from calib.robot.urdf_convert import robot_from_urdf
from calib.tables.mocap import read_mocap_bodies
from elastocal.cli import main

URDF = Path(__file__).resolve().parents[4] / "shared" / "data" / "talos" / "talos_torso_arms.urdf"
if not URDF.exists():
    URDF = Path("/work/shared/data/talos/talos_torso_arms.urdf")
CHAIN = ["torso_1_joint", "torso_2_joint"] + [f"arm_left_{i}_joint" for i in range(1, 8)]
RIGHT = [f"arm_right_{i}_joint" for i in range(1, 8)]
BODIES = ("waist", "upper_body", "endeffector")
RELABELLED = 17  # 1-based data row whose end-effector body is relabelled
BODY_RADIUS_MM = 100.0


def _T(R=None, p=None):
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if p is not None:
        T[:3, 3] = p
    return T


def own_fk(link: str, q: dict) -> np.ndarray:
    """Pose (4, 4, metres) of ``link`` in base_link by walking the URDF XML: origin
    (xyz, rpy = Rz Ry Rx), then the joint's rotation about its axis."""
    root = ET.parse(URDF).getroot()
    by_child = {j.find("child").get("link"): j for j in root.findall("joint")}
    T = np.eye(4)
    cur = link
    while cur in by_child:
        j = by_child[cur]
        o = j.find("origin")
        xyz = np.array([float(v) for v in o.get("xyz", "0 0 0").split()])
        rpy = np.array([float(v) for v in o.get("rpy", "0 0 0").split()])
        A = _T(Rotation.from_euler("xyz", rpy).as_matrix(), xyz)
        if j.get("type") in ("revolute", "continuous"):
            axis = np.array([float(v) for v in j.find("axis").get("xyz").split()])
            A = A @ _T(Rotation.from_rotvec(axis / np.linalg.norm(axis) * q[j.get("name")])
                       .as_matrix())
        T = A @ T
        cur = j.find("parent").get("link")
    return T


def _limits():
    root = ET.parse(URDF).getroot()
    return {j.get("name"): (float(j.find("limit").get("lower")), float(j.find("limit").get("upper")))
            for j in root.findall("joint") if j.find("limit") is not None}


def _random_pose(rng, scale_m, angle_rad):
    return _T(Rotation.from_rotvec(rng.normal(size=3) / np.sqrt(3) * angle_rad).as_matrix(),
              rng.normal(size=3) * scale_m)


def write_world(path: Path, n: int = 40, seed: int = 3) -> dict:
    """The mocap export of the synthetic world (module docstring) and its truth (metres)."""
    rng = np.random.default_rng(seed)
    lim = _limits()
    T_W_base = _T(Rotation.from_euler("z", 2.0).as_matrix(), [1.2, -0.4, 0.9])
    mount = {"waist": ("base_link", _random_pose(rng, 0.08, 1.0)),
             "upper_body": ("torso_2_link", _random_pose(rng, 0.1, 1.0)),
             "endeffector": ("arm_left_7_link", _random_pose(rng, 0.06, 1.5))}
    header = ["plateau", "t_start_robot", "t_end_robot"] + CHAIN + RIGHT
    for b in BODIES:
        header += [f"{b}_{f}" for f in ("x", "y", "z", "qx", "qy", "qz", "qw")]
        header += [f"n_{b}", f"{b}_std_mm"]
    rows = []
    for r in range(1, n + 1):
        q = {name: rng.uniform(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo))
             for name, (lo, hi) in lim.items()}
        line = {"plateau": f"p{r:02d}", "t_start_robot": 100.0 + 10 * r,
                "t_end_robot": 105.0 + 10 * r, **q}
        for b in BODIES:
            link, T_L_b = mount[b]
            T = T_W_base @ own_fk(link, q) @ T_L_b
            n_b, std = int(rng.integers(80, 300)), float(rng.uniform(0.1, 0.6))
            se_m = std / np.sqrt(n_b) / 1000.0
            R = T[:3, :3] @ Rotation.from_rotvec(rng.normal(size=3) * se_m / 0.1).as_matrix()
            if b == "endeffector" and r == RELABELLED:
                R = R @ Rotation.from_rotvec([0, 0, np.radians(120)]).as_matrix()
            p = T[:3, 3] + rng.normal(size=3) * se_m
            quat = Rotation.from_matrix(R).as_quat()
            line.update({f"{b}_x": p[0], f"{b}_y": p[1], f"{b}_z": p[2], f"{b}_qx": quat[0],
                         f"{b}_qy": quat[1], f"{b}_qz": quat[2], f"{b}_qw": quat[3],
                         f"n_{b}": n_b, f"{b}_std_mm": std})
        rows.append(line)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=header)
        w.writeheader()
        w.writerows(rows)
    return {"T_base_waist": mount["waist"][1], "T_L7_ee": mount["endeffector"][1]}


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    path = tmp_path_factory.mktemp("mocap") / "export.csv"
    truth = write_world(path)
    return path, truth


def _import(path):
    urdf = read_urdf(URDF)
    res = read_mocap_bodies(path, urdf, "base_link", "arm_left_7_link", "endeffector", "waist",
                            links={"waist": "base_link", "upper_body": "torso_2_link",
                                   "endeffector": "arm_left_7_link"})
    return urdf, res


def test_relabelled_row_is_flagged_by_name(world):
    path, _ = world
    _, res = _import(path)
    assert [(f.row, f.body) for f in res.flags] == [(RELABELLED, "endeffector")]
    # a 120 deg turn about the body's z reads as 120 deg (up to the noise) from the medoid
    assert abs(res.flags[0].angle_deg - 120.0) < 15.0
    assert "row 17" in res.flags[0].text() and "p17" in res.flags[0].text()
    assert res.table.n == 40 and np.all(res.table.is_measuring_pose)


def test_frames_recovered_and_sigmas_match_the_scatter(world):
    path, truth = world
    urdf, res = _import(path)
    table = res.table.subset(np.flatnonzero(res.rows != RELABELLED))
    robot = robot_from_urdf(urdf.chain("base_link", "arm_left_7_link"))
    model = build_model(robot, None, chebyshev=False, geometry="registration", data=table)
    cal = calibrate(robot, table, model=model, reduce=True, loss="linear")
    p = {e.name: (e, cal.params[cal.model.slice_of(e.label)]) for e in cal.model.effects}
    e, v = p["tool-frame"]
    T_K_C = e.T_K_C(v)
    e, v = p["registration"]
    T_M_base = e.T_meas_base(v)
    T_true = truth["T_L7_ee"]
    # the plateau noise is 0.01-0.07 mm and 0.1-0.7 mrad per row; measured: the tool frame
    # within 0.042 mm / 0.15 mrad, the registration 0.056 mm / 0.11 mrad; thresholds
    # 0.2 mm and 0.5 mrad (about 4x margin)
    assert np.linalg.norm(T_K_C[:3, 3] - 1000 * T_true[:3, 3]) < 0.2
    dR = Rotation.from_matrix(T_K_C[:3, :3].T @ T_true[:3, :3]).magnitude()
    assert dR < 5e-4
    T_true_M = np.linalg.inv(truth["T_base_waist"])
    assert np.linalg.norm(T_M_base[:3, 3] - 1000 * T_true_M[:3, 3]) < 0.2
    assert Rotation.from_matrix(T_M_base[:3, :3].T @ T_true_M[:3, :3]).magnitude() < 5e-4
    # the rows' sigmas (std/sqrt(n), orientation over the 100 mm radius, the waist's lever
    # arm) describe the scatter: normalised chi-square per dof 1.14 measured, held within
    # 0.75..1.45 (for 39 x 6 - 12 = 222 dof its 2-sigma band is 0.81..1.19; a little wider
    # for the lever-arm term averaged over the components)
    err = cal.residuals(table)
    sig = np.column_stack([np.repeat(table.sigma_pos_mm[:, None], 3, 1),
                           np.repeat(table.sigma_rot_rad[:, None], 3, 1)])
    chi2 = float(np.sum((err / sig) ** 2)) / (err.size - cal.model.n_params)
    assert 0.75 < chi2 < 1.45, chi2


def test_cli_import_and_calibrate(world, tmp_path, capsys):
    path, _ = world
    out = tmp_path / "poses.csv"
    assert main(["import-mocap", str(path), "--robot", str(URDF), "--base", "base_link",
                 "--tip", "arm_left_7_link", "--measure", "endeffector", "--in", "waist",
                 "--body", "endeffector=arm_left_7_link", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "row 17 (config p17)" in text and "1 left out" in text
    assert "systematic error" in text and max(len(s) for s in text.splitlines()) <= 160
    assert main(["-q", "calibrate", "--robot", str(URDF), "--base", "base_link", "--tip",
                 "arm_left_7_link", "--points", str(out), "--geometry", "registration",
                 "--no-chebyshev", "--out", str(tmp_path / "cal")]) == 0


def test_bad_inputs_name_row_and_column(world, tmp_path, capsys):
    path, _ = world
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    bad = lines[3].split(",")
    bad[header.index("endeffector_qw")] = "7"
    p = tmp_path / "bad.csv"
    p.write_text("\n".join([lines[0], lines[1], lines[2], ",".join(bad)]) + "\n")
    rc = main(["import-mocap", str(p), "--robot", str(URDF), "--base", "base_link", "--tip",
               "arm_left_7_link", "--measure", "endeffector", "--in", "waist",
               "--out", str(tmp_path / "o.csv")])
    err = capsys.readouterr().err
    assert rc != 0 and "row 3" in err and "endeffector_qw" in err and "Traceback" not in err
    rc = main(["import-mocap", str(path), "--robot", str(URDF), "--base", "base_link", "--tip",
               "arm_left_7_link", "--measure", "hand", "--in", "waist",
               "--out", str(tmp_path / "o.csv")])
    assert rc != 0 and "no body 'hand'" in capsys.readouterr().err
    assert not (tmp_path / "o.csv").exists()
