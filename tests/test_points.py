"""Point measurements on a URDF robot: the table format, the registration and tool points,
the identifiable reduction, and a simulated arm that does not share the model's code.

The simulated truth is a *perturbed copy of the URDF XML* (joint origins moved and tilted,
encoder zeros shifted) evaluated by the reference FK of test_urdf (ElementTree + SciPy), seen
from a measuring frame through three tool points. The identifier only gets the nominal URDF.
"""

import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calib import calibrate
from calib.calibration import build_model
from calib.measurement import norm_rmse_mm, point_errors_mm
from calib.robot.urdf_convert import load_robot_description
from calib.tables.pointtable import point_table_text, read_point_table
from calib.tables.posetable import PoseTable
from calib.utils import se3
from calib.utils.errors import InputError

sys.path.insert(0, str(Path(__file__).parent))
from test_urdf import reference_fk, urdf_q_units  # noqa: E402

TIAGO = Path(__file__).parent / "data" / "tiago" / "tiago_arm.urdf"
BASE, TIP = "base_footprint", "wrist_ft_tool_link"
ROBOT = load_robot_description(TIAGO, BASE, TIP)
T_MEAS_BASE = se3.make_T(se3.exp_so3([0.02, -0.05, 2.4]), [1500.0, -300.0, -200.0])
TOOL_M = {"1": [0.06, 0.0, 0.07], "2": [0.08, -0.004, -0.09], "3": [0.17, 0.0, -0.06]}


def perturbed_urdf(seed: int, mm: float = 1.0, mrad: float = 2.0) -> str:
    """The TIAGo URDF with every moving joint's origin moved by ~``mm`` and tilted by
    ~``mrad`` (its zero offset included): a "true" arm."""
    rng = np.random.default_rng(seed)
    root = ET.fromstring(TIAGO.read_text())
    for j in root.findall("joint"):
        if j.get("type") == "fixed":
            continue
        o = j.find("origin")
        xyz = np.array([float(v) for v in o.get("xyz").split()]) + rng.normal(0, mm / 1000, 3)
        R = Rotation.from_euler("xyz", [float(v) for v in o.get("rpy").split()])
        R = R * Rotation.from_rotvec(rng.normal(0, mrad / 1000, 3))
        o.set("xyz", " ".join(repr(float(v)) for v in xyz))
        o.set("rpy", " ".join(repr(float(v)) for v in R.as_euler("xyz")))
    return ET.tostring(root, encoding="unicode")


def simulated_points(text: str, q: np.ndarray, noise_mm: float, seed: int) -> PoseTable:
    """Point rows seen from T_MEAS_BASE: every configuration at every tool point."""
    rng = np.random.default_rng(seed)
    T = reference_fk(text, BASE, TIP, urdf_q_units(ROBOT, q))
    ids = list(TOOL_M)
    t = np.array([np.r_[np.array(TOOL_M[i]) * 1000.0, 1.0] for i in ids])
    y = np.einsum("ij,njk,mk->nmi", T_MEAS_BASE, T, t)[..., :3]
    y = y + rng.normal(0, noise_mm, y.shape)
    n = q.shape[0]
    idx = np.repeat(np.arange(n), len(ids))
    return PoseTable(config=[f"c{i:03d}" for i in idx], seq=idx, q_rad=q[idx],
                     T_0_K=se3.make_T(None, y.reshape(-1, 3)), point=tuple(ids * n))


@pytest.fixture(scope="module")
def world():
    truth = perturbed_urdf(7)
    q = ROBOT.random_configurations(200, rng=1, margin=0.05)
    train = simulated_points(truth, q[:120], 0.05, 2)
    test = simulated_points(truth, q[120:], 0.0, 3)
    return truth, train, test


def test_full_geometry_recovers_a_perturbed_urdf(world):
    _, train, test = world
    model = build_model(ROBOT, None, chebyshev=False, geometry="full", data=train)
    nominal = calibrate(ROBOT, train, model=build_model(ROBOT, None, chebyshev=False,
                                                        geometry="registration", data=train),
                        reduce=True)
    cal = calibrate(ROBOT, train, model=model, reduce=True)
    before = norm_rmse_mm(point_errors_mm(nominal, test))
    after = norm_rmse_mm(point_errors_mm(cal, test))
    # 1 mm / 2 mrad errors put the nominal arm 2.8 mm off; the full identifiable geometry
    # (39 parameters from 360 points with 0.05 mm noise) predicts held-out points to
    # 0.015 mm: 0.03 mm allows twice that
    assert before > 2.0
    assert after < 0.03, after
    ident = cal.identifiability
    assert ident.full_rank
    # the gauge: the torso's offset goes into the registration's z, arm_7's into the points
    gauge = dict(ident.gauge)
    assert "chebyshev.j1.z0_mm" in gauge and "chebyshev.j8.z0_rad" in gauge
    assert any(n == "registration.tz_mm" for _, n in gauge["chebyshev.j1.z0_mm"])
    assert any(n.startswith("tool-points.") for _, n in gauge["chebyshev.j8.z0_rad"])
    # the registration itself is found (to what the gauge leaves free: the z shift and the
    # yaw absorb the torso and arm_1 zeros, so compare a point the arm reaches)
    reg = next(e for e in cal.model.effects if e.name == "registration")
    T_reg = reg.T_meas_base(cal.params[cal.model.slice_of("registration")])
    assert np.abs(se3.log_so3(T_reg[:3, :3].T @ T_MEAS_BASE[:3, :3])[:2]).max() < 5e-3


def test_offsets_level_and_the_figaroh_parameter_count(world):
    _, train, _ = world
    bl = train.subset(np.flatnonzero(np.array(train.point) == "1"))
    cal = calibrate(ROBOT, bl, model=build_model(ROBOT, None, chebyshev=False, geometry="offsets",
                                                 data=bl), reduce=True)
    # FIGAROH's "joint offsets (14)": base 6 + tool point 3 + arm_2..arm_6 offsets
    assert cal.model.n_params == 14
    assert [n for n in cal.param_names if ".z0_" in n] == [
        f"chebyshev.j{j}.z0_rad" for j in range(3, 8)]


def test_point_residual_jacobian_matches_finite_differences(world):
    _, train, _ = world
    data = train.subset(np.arange(30))
    model = build_model(ROBOT, "backlash:joints=1+6", order=1, geometry="full",
                        data=data).bind(data)
    rng = np.random.default_rng(0)
    h = np.array([1e-4 if u.startswith("mm") else 1e-7 for u in model.param_units])
    p = rng.normal(size=model.n_params) * h * 30
    err, dE = model.residuals_and_jacobian(p, data)
    assert np.all(err[:, 3:] == 0)
    for i in rng.choice(model.n_params, 25, replace=False):
        d = np.zeros_like(p)
        d[i] = h[i]
        fd = (model.residuals(p + d, data) - model.residuals(p - d, data)) / (2 * h[i])
        scale = max(np.abs(fd).max(), 1e-9)
        assert np.abs(dE[:, :, i] - fd).max() / scale < 1e-5, model.param_names[i]


def test_point_table_round_trip_and_mixed_pose_rows(tmp_path, world):
    _, train, _ = world
    data = train.subset(np.arange(12))
    path = tmp_path / "points.csv"
    path.write_text(point_table_text(data, ROBOT))
    back = read_point_table(path, ROBOT)
    assert back.point == data.point and back.n_configurations == 4
    np.testing.assert_allclose(back.q_rad, data.q_rad, atol=1e-12)
    np.testing.assert_allclose(back.T_0_K[:, :3, 3], data.T_0_K[:, :3, 3], atol=1e-9)
    # a pose row (empty point, quaternion given) mixed in: read as a pose row
    lines = path.read_text().splitlines()
    header = lines[0] + ",qw,qx,qy,qz"
    body = [ln + ",,,," for ln in lines[1:]]
    pose = body[0].split(",")
    pose[0], pose[1], pose[header.split(",").index("point")] = "pose1", "99", ""
    pose[-4:] = ["1", "0", "0", "0"]
    path.write_text("\n".join([header, *body, ",".join(pose)]) + "\n")
    mixed = read_point_table(path, ROBOT)
    assert mixed.is_point.sum() == 12 and not mixed.is_point[-1]
    assert mixed.observed[-1].all() and not mixed.observed[0, 3:].any()


def _bad(tmp_path, text):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    return path


@pytest.mark.parametrize("edit, message", [
    (lambda h, r: (h.replace("torso_lift_joint_mm", "torso_lift_joint_deg"), r),
     "prismatic: give its value in mm"),
    (lambda h, r: (h.replace(",arm_3_joint_deg", ""), [",".join(x.split(",")[:6] + x.split(",")[7:])
                                                      for x in r]), "missing column for joint 4"),
    (lambda h, r: (h + ",colour", [x + ",red" for x in r]), "unknown column"),
    (lambda h, r: (h, [r[0], r[1].replace(r[1].split(",")[5], "12.5", 1)] + r[2:]),
     "joint values differ from row 1"),
    (lambda h, r: (h, r[:2] + [r[1]] + r[2:]), "has point '2' twice"),
    (lambda h, r: (h, [r[0].replace(r[0].split(",")[-1], "nan")] + r[1:]), "must be finite"),
    (lambda h, r: (h, [",".join([r[0].split(",")[0], "1.5"] + r[0].split(",")[2:])] + r[1:]),
     "'1.5' is not an integer"),
])
def test_bad_point_tables_give_one_clear_error(tmp_path, world, edit, message):
    _, train, _ = world
    lines = point_table_text(train.subset(np.arange(6)), ROBOT).splitlines()
    h, r = edit(lines[0], lines[1:])
    with pytest.raises(InputError, match=message):
        read_point_table(_bad(tmp_path, "\n".join([h, *r]) + "\n"), ROBOT)
