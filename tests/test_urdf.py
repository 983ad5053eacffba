"""URDF robots: the converted MDH model's FK equals the URDF's own chain.

The reference FK here is written from the XML directly (ElementTree + SciPy rotations, in
metres), independently of calib.robot.urdf and calib.robot.urdf_convert.
"""

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calib.robot.urdf import parse_urdf, read_urdf
from calib.robot.urdf_convert import load_robot_description, robot_from_urdf
from calib.utils.errors import InputError

TIAGO = Path(__file__).parent / "data" / "tiago" / "tiago_arm.urdf"
#: FK parity of the issue: 1e-9 mm (the conversion reaches ~1e-12 mm)
FK_TOL_MM = 1e-9


def reference_fk(text: str, base: str, tip: str, q: np.ndarray) -> np.ndarray:
    """Tip pose (n, 4, 4) in mm from the URDF text: origin xyz/rpy then the joint motion,
    joint by joint from base to tip (q: rad, m for prismatic joints)."""
    root = ET.fromstring(text)
    by_child = {j.find("child").get("link"): j for j in root.findall("joint")}
    path, link = [], tip
    while link != base:
        j = by_child[link]
        path.append(j)
        link = j.find("parent").get("link")
    path.reverse()
    out = []
    for qi in np.atleast_2d(q):
        T, i = np.eye(4), 0
        for j in path:
            o = j.find("origin")
            xyz = [float(v) for v in (o.get("xyz", "0 0 0") if o is not None else "0 0 0").split()]
            rpy = [float(v) for v in (o.get("rpy", "0 0 0") if o is not None else "0 0 0").split()]
            A = np.eye(4)
            A[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()  # extrinsic x, y, z
            A[:3, 3] = xyz
            T = T @ A
            if j.get("type") != "fixed":
                ax_el = j.find("axis")
                axis = np.array([float(v) for v in (ax_el.get("xyz") if ax_el is not None
                                                    else "1 0 0").split()])
                axis = axis / np.linalg.norm(axis)
                M = np.eye(4)
                if j.get("type") == "prismatic":
                    M[:3, 3] = axis * qi[i]
                else:
                    M[:3, :3] = Rotation.from_rotvec(axis * qi[i]).as_matrix()
                T = T @ M
                i += 1
        T = T.copy()
        T[:3, 3] *= 1000.0
        out.append(T)
    return np.array(out)


def urdf_q_units(robot, q):
    """Robot values (rad, mm) -> URDF values (rad, m)."""
    return np.where(robot.prismatic, q / 1000.0, q)


def test_tiago_fk_equals_the_urdf_chain():
    text = TIAGO.read_text()
    robot = load_robot_description(TIAGO, "base_footprint", "wrist_ft_tool_link")
    assert robot.k == 8 and robot.joint_types[0] == "prismatic"
    assert robot.joint_names[1] == "arm_1_joint"
    q = robot.random_configurations(300, rng=4)
    T_ref = reference_fk(text, "base_footprint", "wrist_ft_tool_link", urdf_q_units(robot, q))
    T = robot.fk(q)
    assert np.abs(T[:, :3, 3] - T_ref[:, :3, 3]).max() < FK_TOL_MM
    assert np.abs(T[:, :3, :3] - T_ref[:, :3, :3]).max() < 1e-12
    # limits in the robot's units: the torso lifts 0..350 mm, arm_1 0..2.749 rad
    assert robot.min_rad[0] == 0.0 and robot.max_rad[0] == pytest.approx(350.0)
    assert robot.max_rad[1] == pytest.approx(2.74889357189)


def test_tiago_inertials_sum_the_links_moved_by_each_joint():
    robot = load_robot_description(TIAGO, "base_footprint", "wrist_ft_tool_link")
    # torso_lift_link; arm_7 carries arm_7_link, the wrist and the gripper with its fingers
    assert robot.link_mass_kg[0] == pytest.approx(6.93198)
    assert robot.link_mass_kg[-1] == pytest.approx(0.234252 + 0.1 * 3 + 0.0001 + 0.63871
                                                  + 2 * 0.06286 + 2e-6 + 0.0001)
    # the centre of mass of torso_lift_link, seen from the base, is where the URDF says
    robot_fk_frames = __import__("calib.robot.kinematics", fromlist=["frames_of"]).frames_of
    F = robot_fk_frames(robot, np.zeros((1, 8)))[0]
    com_base = F[1, :3, :3] @ robot.link_com_mm[0] + F[1, :3, 3]
    # base_footprint -> base_link 98.5 -> torso_fixed (-62, 0, 193) -> lift 597 -> com
    np.testing.assert_allclose(com_base, [-62 + 43.61, -1.16, 98.5 + 193 + 597 - 173.34],
                               atol=1e-9)


def _random_urdf(rng, n_joints: int, parallel_pairs: bool) -> str:
    """A chain of random joints: axis-aligned, negative, tilted axes; fixed joints between;
    revolute/continuous/prismatic; optionally exactly or nearly parallel consecutive axes."""
    parts = ['<robot name="rand">', '<link name="l0"/>']
    link = 0
    for i in range(n_joints):
        kind = rng.choice(["revolute", "continuous", "prismatic", "revolute"])
        if rng.random() < 0.3:  # a fixed joint in between
            parts.append(f'<link name="l{link + 1}"/>')
            xyz = " ".join(f"{v:.6f}" for v in rng.uniform(-0.2, 0.2, 3))
            rpy = " ".join(f"{v:.6f}" for v in rng.uniform(-3, 3, 3))
            parts.append(f'<joint name="f{i}" type="fixed"><parent link="l{link}"/>'
                         f'<child link="l{link + 1}"/><origin xyz="{xyz}" rpy="{rpy}"/></joint>')
            link += 1
        choice = rng.integers(4)
        axis = ([["1 0 0", "0 1 0", "0 0 1", "0 0 -1"][rng.integers(4)], "0.3 -0.4 0.866",
                 "0 0 1", "-1 0 0"][choice])
        if parallel_pairs and i % 2 == 1:
            # same axis direction as the previous joint: rpy about the axis only, or a tiny tilt
            rpy = ["0 0 1.2", "0 0 0", "1e-7 0 0.3", "0.004 0 0"][rng.integers(4)]
            axis = "0 0 1"
        else:
            rpy = " ".join(f"{v:.6f}" for v in rng.uniform(-3, 3, 3))
        xyz = " ".join(f"{v:.6f}" for v in rng.uniform(-0.3, 0.3, 3))
        if parallel_pairs and rng.random() < 0.3:
            xyz = "0 0 0.1"  # coincident axes
        parts.append(f'<link name="l{link + 1}"/>')
        limit = ('<limit lower="-0.1" upper="0.25"/>' if kind == "prismatic"
                 else '<limit lower="-2.5" upper="2.0"/>' if kind == "revolute" else "")
        parts.append(f'<joint name="j{i}" type="{kind}"><parent link="l{link}"/>'
                     f'<child link="l{link + 1}"/><origin xyz="{xyz}" rpy="{rpy}"/>'
                     f'<axis xyz="{axis}"/>{limit}</joint>')
        link += 1
    parts.append(f'<link name="tip"/><joint name="tool" type="fixed"><parent link="l{link}"/>'
                 '<child link="tip"/><origin xyz="0.05 -0.02 0.1" rpy="0.1 0.2 0.3"/></joint>')
    parts.append("</robot>")
    return "\n".join(parts)


@pytest.mark.parametrize("seed", range(12))
def test_random_chains_convert_exactly(seed):
    rng = np.random.default_rng(seed)
    text = _random_urdf(rng, n_joints=int(rng.integers(1, 9)), parallel_pairs=seed % 2 == 1)
    robot = robot_from_urdf(parse_urdf(text).chain())
    q = robot.random_configurations(50, rng=seed)
    T_ref = reference_fk(text, "l0", "tip", urdf_q_units(robot, q))
    T = robot.fk(q)
    assert np.abs(T[:, :3, 3] - T_ref[:, :3, 3]).max() < FK_TOL_MM
    assert np.abs(T[:, :3, :3] - T_ref[:, :3, :3]).max() < 1e-12


def test_nearly_parallel_axes_use_hayati_beta():
    text = """<robot name="p"><link name="l0"/><link name="l1"/><link name="l2"/>
      <joint name="j1" type="revolute"><parent link="l0"/><child link="l1"/>
        <origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-1" upper="1"/></joint>
      <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
        <origin xyz="0.2 0.1 0.05" rpy="0.003 0 0"/><axis xyz="0 0 1"/><limit lower="-1" upper="1"/>
      </joint></robot>"""
    robot = robot_from_urdf(parse_urdf(text).chain())
    # the second axis is 3 mrad off the first: Hayati's angles carry it, no huge common normal
    assert np.all(np.abs(robot.d_mm) < 1000) and np.all(np.abs(robot.a_mm) < 1000)
    assert np.hypot(robot.alpha_rad[1], robot.beta_rad[1]) == pytest.approx(0.003, rel=1e-6)
    q = robot.random_configurations(20, rng=1)
    T_ref = reference_fk(text, "l0", "l2", urdf_q_units(robot, q))
    assert np.abs(robot.fk(q)[:, :3, 3] - T_ref[:, :3, 3]).max() < FK_TOL_MM


def test_default_tip_is_refused_with_the_candidate_leaves():
    with pytest.raises(InputError, match="several leaf links.*gripper_tool_link.*--tip"):
        load_robot_description(TIAGO)
    with pytest.raises(InputError, match="no link 'wrist'.*leaves below"):
        load_robot_description(TIAGO, tip="wrist")
    with pytest.raises(InputError, match="not below --base 'arm_3_link'"):
        load_robot_description(TIAGO, base="arm_3_link", tip="torso_lift_link")


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace('type="revolute"', 'type="floating"', 1), "type 'floating'"),
    (lambda t: t.replace('<limit lower="0.0" upper="2.74889357189"', '<limit', 1),
     "needs <limit lower"),
    (lambda t: t.replace('<axis xyz="0 0 1"/>', '<axis xyz="0 0 0"/>', 1), "axis is zero"),
    (lambda t: t.replace('rpy="0 0 -1.57079632679"', 'rpy="0 0"', 1), "not 3 finite numbers"),
    (lambda t: t.replace("</robot>", ""), "not valid XML"),
    (lambda t: t.replace('<child link="arm_1_link"/>', '<child link="arm_one"/>', 1),
     "child link 'arm_one' is not defined"),
])
def test_bad_urdf_gives_one_clear_error(tmp_path, edit, message):
    path = tmp_path / "bad.urdf"
    path.write_text(edit(TIAGO.read_text()))
    with pytest.raises(InputError, match=message):
        robot_from_urdf(read_urdf(path).chain("base_footprint", "wrist_ft_tool_link"))
