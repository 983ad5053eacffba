"""Closed-form start for point measurements: the measuring frame and the tool points.

With the nominal kinematics ``T_r = (R_r, p_r)`` of each point row r, a measured point obeys
``y_r = R_m (R_r t_{id(r)} + p_r) + c_m``: the registration ``(R_m, c_m)`` of the measuring
frame to the base and the tool point ``t_id`` (in the measured frame K) are unknown. They
are found by alternating two exact sub-problems from ``t = 0``: the best rotation and
translation for given tool points (Kabsch, :meth:`scipy.spatial.transform.Rotation.align_vectors`),
and the best tool points for a given registration (linear least squares). The nonlinear
identification then refines both together with the robot's parameters.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from calib.robot.kinematics import forward_kinematics
from calib.utils import se3
from calib.utils.errors import IdentifiabilityError

MAX_ITER = 200
TOL_MM = 1e-9


def point_ids(data) -> tuple[str, ...]:
    """The tool point ids of a table, in order of first appearance."""
    seen: dict = {}
    for p in data.point or ():
        if p and p not in seen:
            seen[p] = None
    return tuple(seen)


def initial_point_frames(robot, data) -> tuple[np.ndarray, dict]:
    """``(T_meas_base (4, 4), {point id: t (3,) mm in frame K})`` for the point rows of
    ``data`` with ``robot``'s nominal kinematics."""
    rows = np.flatnonzero(data.is_point)
    if rows.size < 3:
        raise IdentifiabilityError(f"{data.source}: {rows.size} point rows cannot register the "
                                   "measuring frame (at least 3 needed)")
    T = forward_kinematics(robot, data.q_rad[rows])
    y = data.T_0_K[rows, :3, 3]
    ids = [data.point[r] for r in rows]
    names = point_ids(data)
    which = np.array([names.index(i) for i in ids])
    t = np.zeros((len(names), 3))
    R_m, c_m = np.eye(3), np.zeros(3)
    for _ in range(MAX_ITER):
        x = np.einsum("nij,nj->ni", T[:, :3, :3], t[which]) + T[:, :3, 3]
        xm, ym = x.mean(axis=0), y.mean(axis=0)
        rot, _ = Rotation.align_vectors(y - ym, x - xm)
        R_m = rot.as_matrix()
        c_m = ym - R_m @ xm
        t_new = np.empty_like(t)
        for k in range(len(names)):
            sel = which == k
            A = (R_m @ T[sel, :3, :3]).reshape(-1, 3)
            b = (y[sel] - c_m - T[sel, :3, 3] @ R_m.T).reshape(-1)
            t_new[k] = np.linalg.lstsq(A, b, rcond=None)[0]
        step = float(np.abs(t_new - t).max())
        t = t_new
        if step < TOL_MM:
            break
    return se3.make_T(R_m, c_m), {n: t[k] for k, n in enumerate(names)}
