"""The TIAGo URDF as an independent world: its own forward kinematics from the URDF text
(origin xyz/rpy, then the joint motion, joint by joint; scipy's rotations, not calib's
MDH conversion), a perturbed "true" arm, and point rows seen from a measuring frame.
Shared by the URDF, point-table, outlier and command-line tests."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from calib.robot.urdf_convert import load_robot_description
from calib.tables.posetable import PoseTable
from calib.utils import se3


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


TIAGO = Path(__file__).resolve().parents[2] / "tests" / "data" / "tiago" / "tiago_arm.urdf"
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
