"""An eye-in-hand world with truth whose camera pose errors turn about the board.

A camera on the UR10's flange (tests/data/ur10_handeye/ur10_robot.urdf, read here with a
forward kinematics of its own: the URDF joint origins and axes composed with SciPy, not
elastocal's robot code) reads its pose in a board frame. The board reading errs as a board
reading does: a rotation ``w`` (``sigma_turn_rad`` per axis) about a point ``pivot_mm`` of the
camera frame (the board's centre, about 0.45 m ahead), plus ``sigma_pos_mm`` of isotropic
position noise there. The measuring side hands over only the noisy ``T_M_C`` rows; the
truth (the board in the base, the camera on the flange, the noiseless poses) stays here.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from calib.tables.posetable import PoseTable

URDF = Path(__file__).resolve().parents[2] / "tests" / "data" / "ur10_handeye" / "ur10_robot.urdf"
TRUE_PIVOT_MM = (20.0, -30.0, 450.0)


def _T(R, p) -> np.ndarray:
    T = np.zeros(np.shape(R)[:-2] + (4, 4))
    T[..., :3, :3], T[..., :3, 3], T[..., 3, 3] = R, p, 1.0
    return T


def _chain(urdf: Path, base: str, tip: str):
    """[(name, type, origin 4x4 (mm), axis (3,))] from ``base`` to ``tip``."""
    joints = {}
    for j in ET.parse(urdf).getroot().findall("joint"):
        o, ax = j.find("origin"), j.find("axis")
        xyz = [float(v) for v in (o.get("xyz", "0 0 0") if o is not None else "0 0 0").split()]
        rpy = [float(v) for v in (o.get("rpy", "0 0 0") if o is not None else "0 0 0").split()]
        axis = [float(v) for v in (ax.get("xyz") if ax is not None else "1 0 0").split()]
        origin = _T(Rotation.from_euler("xyz", rpy).as_matrix(), 1000.0 * np.array(xyz))
        joints[j.find("child").get("link")] = (j.get("name"), j.get("type"),
                                               j.find("parent").get("link"), origin,
                                               np.array(axis) / np.linalg.norm(axis))
    out, link = [], tip
    while link != base:
        name, kind, parent, origin, axis = joints[link]
        out.append((name, kind, origin, axis))
        link = parent
    return out[::-1]


def forward(q_rad, urdf: Path = URDF, base="base_link", tip="wrist_3_link") -> np.ndarray:
    """Pose (n, 4, 4) mm of ``tip`` in ``base`` for joint angles (n, k) rad, chain order."""
    q = np.atleast_2d(q_rad)
    T = np.tile(np.eye(4), (q.shape[0], 1, 1))
    j = 0
    for _, kind, origin, axis in _chain(urdf, base, tip):
        T = T @ origin
        if kind in ("revolute", "continuous"):
            T = T @ _T(Rotation.from_rotvec(q[:, j, None] * axis).as_matrix(), np.zeros(3))
            j += 1
    return T


@dataclass(frozen=True)
class PivotWorld:
    """The truth and the measured table of one draw."""

    table: PoseTable          # measured rows (frame=measuring)
    T_true: np.ndarray        # (n, 4, 4) noiseless T_M_C
    T_M_base: np.ndarray
    T_K_C: np.ndarray
    pivot_mm: np.ndarray


def make_world(n: int, seed: int, sigma_turn_rad=4e-3, sigma_pos_mm=0.2,
               pivot_mm=TRUE_PIVOT_MM, noise: bool = True) -> PivotWorld:
    """``n`` postures (random joint angles) of the camera reading its pose in the board."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-1, 1, (n, 6)) * np.array([np.pi, 1.2, 1.5, np.pi, np.pi, np.pi])
    T_M_base = _T(Rotation.from_rotvec([0.1, -0.2, 1.0]).as_matrix(), [800.0, 300.0, -200.0])
    T_K_C = _T(Rotation.from_rotvec([-0.5, 0.02, 0.01]).as_matrix(), [30.0, -120.0, 10.0])
    T_true = T_M_base @ forward(q) @ T_K_C
    c = np.asarray(pivot_mm, float)
    w = rng.normal(0, sigma_turn_rad, (n, 3)) * noise
    R = Rotation.from_rotvec(w).as_matrix()
    d = c - np.einsum("nij,j->ni", R, c) + rng.normal(0, sigma_pos_mm, (n, 3)) * noise
    T_meas = T_true @ _T(R, d)  # a rotation about c, then the noise of c's position
    table = PoseTable(config=[f"{i:03d}" for i in range(1, n + 1)], seq=np.arange(1, n + 1),
                      q_rad=q, T_0_K=T_meas, source=f"pivot world (seed {seed})",
                      point=("",) * n, measuring_frame=np.ones(n, bool))
    return PivotWorld(table, T_true, T_M_base, T_K_C, c)


def make_independent_world(n: int, seed: int, sigma_pos_mm=(1.0, 1.0, 3.0),
                           sigma_rot_rad=(4e-3, 4e-3, 1e-3), joint_offsets_rad=None) -> PivotWorld:
    """The null of the pivot test: the same camera with position and rotation noise drawn
    independently (``sigma_pos_mm`` (3,) mm, ``sigma_rot_rad`` (3,) rad, along and about the
    camera axes: depth and tilt worse than roll, as a board reading has), no turn about a
    point. ``joint_offsets_rad`` (6,): the true robot's joint zeros differ from the URDF's
    by that much (robot structure a registration-only model lacks); ``pivot_mm`` is zero."""
    w = make_world(n, seed, noise=False)
    rng = np.random.default_rng(10_000 + seed)
    T_true = w.T_true
    if joint_offsets_rad is not None:
        T_true = w.T_M_base @ forward(w.table.q_rad + np.asarray(joint_offsets_rad)) @ w.T_K_C
    R = Rotation.from_rotvec(rng.normal(0, 1, (n, 3)) * np.asarray(sigma_rot_rad)).as_matrix()
    T_meas = T_true @ _T(R, rng.normal(0, 1, (n, 3)) * np.asarray(sigma_pos_mm))
    table = PoseTable(config=w.table.config, seq=w.table.seq, q_rad=w.table.q_rad, T_0_K=T_meas,
                      source=f"independent-noise world (seed {seed})", point=w.table.point,
                      measuring_frame=w.table.measuring_frame)
    return PivotWorld(table, T_true, w.T_M_base, w.T_K_C, np.zeros(3))
