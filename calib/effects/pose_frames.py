"""Closed-form start for pose rows measured in a measuring frame: ``A_r = X B_r Y``.

``A_r`` is the measured pose of the tool frame C in the measuring frame M of row r, ``B_r``
the nominal pose of frame K in the base (forward kinematics), ``X = T_M_base`` (the
registration) and ``Y = T_K_C`` (the tool frame) are unknown: the robot-world/hand-eye
problem ``AX = ZB`` of Shah (2013) written for poses.

Rotations first, linearly: ``R_A R_Y^T = R_X R_B`` is linear in ``vec(R_X)`` and
``vec(R_Y^T)``; the null vector of the stacked system (SVD), scaled to a positive
determinant and projected onto SO(3), gives both. Then the translations by linear least
squares: ``t_X + R_X R_B t_Y = t_A - R_X t_B``. The nonlinear identification refines both
with the robot's parameters.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from calib.robot.kinematics import forward_kinematics
from calib.utils import se3
from calib.utils.errors import IdentifiabilityError


def _project_so3(M: np.ndarray) -> np.ndarray:
    """The rotation closest to ``M`` (3, 3) in the Frobenius norm."""
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def solve_ax_zb(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(X, Y)`` (4, 4) with ``A_r ~= X B_r Y`` for poses ``A, B`` (n, 4, 4), mm.

    Raises :class:`IdentifiabilityError` for fewer than 3 rows or rotations that do not
    determine the frames (all rotations of B about one axis).
    """
    n = A.shape[0]
    if n < 3:
        raise IdentifiabilityError(f"{n} pose rows cannot register a measuring frame and a "
                                   "tool frame (at least 3 needed)")
    RA, RB = A[:, :3, :3], B[:, :3, :3]
    eye = np.eye(3)
    # column-major vec: vec(R_X R_B) = (R_B^T kron I) vec(R_X), vec(R_A Z) = (I kron R_A) vec(Z)
    M = np.concatenate([np.hstack([np.kron(RB[r].T, eye), -np.kron(eye, RA[r])])
                        for r in range(n)])
    _, s, Vt = np.linalg.svd(M)
    if s[-2] < 1e-6 * s[0]:
        raise IdentifiabilityError("the pose rows' rotations do not determine the measuring "
                                   "and tool frames (they turn about one axis only)")
    v = Vt[-1]
    X = v[:9].reshape(3, 3, order="F")
    Z = v[9:].reshape(3, 3, order="F")
    sign = np.sign(np.linalg.det(X)) or 1.0
    R_X = _project_so3(sign * X)
    R_Y = _project_so3(sign * Z).T
    # translations: t_A = R_X (R_B t_Y + t_B) + t_X
    lhs = np.concatenate([np.hstack([eye, R_X @ RB[r]]) for r in range(n)])
    rhs = (A[:, :3, 3] - B[:, :3, 3] @ R_X.T).reshape(-1)
    t = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    return se3.make_T(R_X, t[:3]), se3.make_T(R_Y, t[3:])


def initial_pose_frames(robot, data) -> tuple[np.ndarray, np.ndarray]:
    """``(T_M_base, T_K_C)`` (4, 4), mm, from the measuring-frame pose rows of ``data`` with
    ``robot``'s nominal kinematics (the module docstring)."""
    rows = np.flatnonzero(data.is_measuring_pose)
    B = forward_kinematics(robot, data.q_rad[rows])
    return solve_ax_zb(data.T_0_K[rows], B)


def rotvec_xyz(T: np.ndarray) -> tuple[float, ...]:
    """``(x, y, z mm, rotation vector rad)`` of ``T`` (4, 4), rounded to 12 digits (the
    ``initial`` of a frame effect)."""
    v = np.r_[T[:3, 3], Rotation.from_matrix(T[:3, :3]).as_rotvec()]
    return tuple(round(float(x), 12) for x in v)
