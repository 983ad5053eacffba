"""The one SE(3) toolkit of elastocal (used by calib, vision, handeye and synthetic_images).

Conventions
-----------
- ``T_a_b`` is the 4x4 homogeneous pose of frame b in frame a (``^aT_b``), so
  ``T_a_c = T_a_b @ T_b_c`` (inner indices meet).
- Lengths are whatever the caller uses (mm everywhere in elastocal), angles in rad.
- Twists and pose errors are 6-vectors ``[v_x, v_y, v_z, w_x, w_y, w_z]``: translation
  first, then rotation, both expressed in the *moving* frame (body/"frame k" form).
- Quaternions are scalar first: ``[w, x, y, z]`` (named ``quat_wxyz``).
- Every function accepts leading batch dimensions (``(..., 4, 4)``).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = [
    "adjoint",
    "chordal_mean_rotation",
    "exp_so3",
    "hat",
    "inv",
    "log_so3",
    "make_T",
    "matrix_from_quat_wxyz",
    "mdh_transform",
    "pose_error",
    "pose_error_jacobian_correction",
    "quat_wxyz_from_matrix",
    "rot_x",
    "rot_y",
    "rot_z",
    "right_jacobian_inv_so3",
    "transform_from_xyz_rpy",
    "xyz_rpy_from_transform",
]


def hat(w: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix ``[w]x`` of vectors ``w`` (..., 3) -> (..., 3, 3)."""
    w = np.asarray(w, dtype=float)
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1] = -w[..., 2]
    out[..., 0, 2] = w[..., 1]
    out[..., 1, 0] = w[..., 2]
    out[..., 1, 2] = -w[..., 0]
    out[..., 2, 0] = -w[..., 1]
    out[..., 2, 1] = w[..., 0]
    return out


def _axis_rotation(angle, i: int, j: int) -> np.ndarray:
    angle = np.asarray(angle, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros(angle.shape + (3, 3))
    k = 3 - i - j
    R[..., k, k] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., i, j] = -s
    R[..., j, i] = s
    return R


def rot_x(angle) -> np.ndarray:
    """Rotation matrices about X by ``angle`` (rad), shape (..., 3, 3)."""
    return _axis_rotation(angle, 1, 2)


def rot_y(angle) -> np.ndarray:
    """Rotation matrices about Y by ``angle`` (rad), shape (..., 3, 3)."""
    return _axis_rotation(angle, 2, 0)


def rot_z(angle) -> np.ndarray:
    """Rotation matrices about Z by ``angle`` (rad), shape (..., 3, 3)."""
    return _axis_rotation(angle, 0, 1)


def make_T(R: np.ndarray | None = None, p: np.ndarray | None = None) -> np.ndarray:
    """Homogeneous transforms from rotations (..., 3, 3) and/or translations (..., 3)."""
    if R is None and p is None:
        return np.eye(4)
    if R is None:
        p = np.asarray(p, dtype=float)
        R = np.broadcast_to(np.eye(3), p.shape[:-1] + (3, 3))
    R = np.asarray(R, dtype=float)
    if p is None:
        p = np.zeros(R.shape[:-2] + (3,))
    p = np.asarray(p, dtype=float)
    shape = np.broadcast_shapes(R.shape[:-2], p.shape[:-1])
    T = np.zeros(shape + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def inv(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4), exact (uses R^T)."""
    T = np.asarray(T, dtype=float)
    R = T[..., :3, :3]
    p = T[..., :3, 3]
    Rt = np.swapaxes(R, -1, -2)
    return make_T(Rt, -np.einsum("...ij,...j->...i", Rt, p))


def mdh_transform(alpha, a, theta, d, beta=None, b=None) -> np.ndarray:
    """Modified-DH link transforms ``Rx(alpha) Dx(a) [Ry(beta) Dy(b)] Rz(theta) Dz(d)``.

    Without ``beta`` and ``b`` this is the paper's eq. 2. ``beta`` (rad) and ``b`` (same unit
    as ``a``) are Hayati's extra rotation about, and translation along, the y axis reached
    after ``Rx(alpha) Dx(a)``: they describe (nearly) parallel consecutive axes, where the
    common normal of MDH is undefined. All arguments broadcast together. Returns (..., 4, 4).
    """
    alpha, a, theta, d = np.broadcast_arrays(
        *(np.asarray(x, dtype=float) for x in (alpha, a, theta, d))
    )
    ca, sa = np.cos(alpha), np.sin(alpha)
    ct, st = np.cos(theta), np.sin(theta)
    T = np.zeros(alpha.shape + (4, 4))
    T[..., 0, 0] = ct
    T[..., 0, 1] = -st
    T[..., 0, 3] = a
    T[..., 1, 0] = st * ca
    T[..., 1, 1] = ct * ca
    T[..., 1, 2] = -sa
    T[..., 1, 3] = -sa * d
    T[..., 2, 0] = st * sa
    T[..., 2, 1] = ct * sa
    T[..., 2, 2] = ca
    T[..., 2, 3] = ca * d
    T[..., 3, 3] = 1.0
    if beta is None and b is None:
        return T
    beta = np.broadcast_to(np.asarray(0.0 if beta is None else beta, dtype=float), alpha.shape)
    b = np.broadcast_to(np.asarray(0.0 if b is None else b, dtype=float), alpha.shape)
    if not (np.any(beta) or np.any(b)):
        return T
    front = make_T(rot_x(alpha), np.stack([a, np.zeros_like(a), np.zeros_like(a)], axis=-1))
    middle = make_T(rot_y(beta), np.stack([np.zeros_like(b), b, np.zeros_like(b)], axis=-1))
    back = make_T(rot_z(theta), np.stack([np.zeros_like(d), np.zeros_like(d), d], axis=-1))
    return front @ middle @ back


def exp_so3(w: np.ndarray) -> np.ndarray:
    """Rotation matrices from rotation vectors (..., 3) in rad."""
    w = np.asarray(w, dtype=float)
    flat = w.reshape(-1, 3)
    R = Rotation.from_rotvec(flat).as_matrix()
    return R.reshape(w.shape[:-1] + (3, 3))


def log_so3(R: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3), rad, of rotation matrices (..., 3, 3)."""
    R = np.asarray(R, dtype=float)
    flat = R.reshape(-1, 3, 3)
    w = Rotation.from_matrix(flat).as_rotvec()
    return w.reshape(R.shape[:-2] + (3,))


def matrix_from_quat_wxyz(q: np.ndarray) -> np.ndarray:
    """Rotation matrices from unit quaternions ``[w, x, y, z]`` (..., 4)."""
    q = np.asarray(q, dtype=float)
    R = Rotation.from_quat(q.reshape(-1, 4), scalar_first=True).as_matrix()
    return R.reshape(q.shape[:-1] + (3, 3))


def quat_wxyz_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternions ``[w, x, y, z]`` with ``w >= 0`` from rotation matrices (..., 3, 3)."""
    R = np.asarray(R, dtype=float)
    q = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat(scalar_first=True, canonical=True)
    return q.reshape(R.shape[:-2] + (4,))


def transform_from_xyz_rpy(xyz, rpy) -> np.ndarray:
    """Transform from translation and fixed-axis roll-pitch-yaw ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    rpy = np.asarray(rpy, dtype=float)
    R = rot_z(rpy[..., 2]) @ rot_y(rpy[..., 1]) @ rot_x(rpy[..., 0])
    return make_T(R, xyz)


def xyz_rpy_from_transform(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`transform_from_xyz_rpy` (paper eq. 18 angles).

    Accurate also at and near pitch = +/-90 deg (gimbal lock, frequent in URDF origins):
    yaw is read off the first column and roll from what remains, so that the three angles
    reproduce the rotation to rounding even when roll and yaw are not separately defined.
    """
    T = np.asarray(T, dtype=float)
    R = T[..., :3, :3]
    pitch = np.arctan2(-R[..., 2, 0], np.hypot(R[..., 0, 0], R[..., 1, 0]))
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    M = np.swapaxes(rot_z(yaw) @ rot_y(pitch), -1, -2) @ R  # = Rx(roll)
    roll = np.arctan2(M[..., 2, 1], M[..., 2, 2])
    return T[..., :3, 3].copy(), np.stack([roll, pitch, yaw], axis=-1)


def pose_error(T_model: np.ndarray, T_measured: np.ndarray) -> np.ndarray:
    """Pose error of ``T_measured`` relative to ``T_model``, in the model's frame k.

    Returns (..., 6) ``[R_m^T (p_meas - p_model), log(R_m^T R_meas)]``: the translation and
    rotation-vector parts of ``T_model^-1 T_measured`` (mm, rad). Its first three entries have
    the Euclidean norm of the position error, so they read as millimetres at the flange.
    """
    T_model = np.asarray(T_model, dtype=float)
    T_measured = np.asarray(T_measured, dtype=float)
    Rt = np.swapaxes(T_model[..., :3, :3], -1, -2)
    dp = np.einsum("...ij,...j->...i", Rt, T_measured[..., :3, 3] - T_model[..., :3, 3])
    w = log_so3(Rt @ T_measured[..., :3, :3])
    return np.concatenate([dp, w], axis=-1)


def right_jacobian_inv_so3(w: np.ndarray) -> np.ndarray:
    """Inverse right Jacobian of SO(3) at rotation vectors ``w`` (..., 3)."""
    w = np.asarray(w, dtype=float)
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    W = hat(w)
    small = th < 1e-6
    th_safe = np.where(small, 1.0, th)
    coef = np.where(
        small,
        1.0 / 12.0,
        1.0 / th_safe**2 - (1.0 + np.cos(th_safe)) / (2.0 * th_safe * np.sin(th_safe)),
    )
    return np.eye(3) + 0.5 * W + coef * (W @ W)


def pose_error_jacobian_correction(err: np.ndarray, J_twist: np.ndarray) -> np.ndarray:
    """Exact derivative of :func:`pose_error` w.r.t. parameters from the model's twist Jacobian.

    ``J_twist`` (..., 6, P) maps a parameter change to the model's body twist ``[v, w]``
    (``T_model(p+dp) ~= T_model(p) exp(J_twist dp)``). ``err`` (..., 6) is the current error.
    Returns ``d err / d p`` (..., 6, P); at zero error it is ``-J_twist``.
    """
    err = np.asarray(err, dtype=float)
    Jv, Jw = J_twist[..., :3, :], J_twist[..., 3:, :]
    # d(R^T dp)/dp = -v + [e_t]x w ;  log(exp(-w) exp(e_w)) ~= e_w - Jl^-1(e_w) w,
    # with the left Jacobian Jl^-1(e) = Jr^-1(-e)
    dv = -Jv + hat(err[..., :3]) @ Jw
    dw = -right_jacobian_inv_so3(-err[..., 3:]) @ Jw
    return np.concatenate([dv, dw], axis=-2)


def adjoint(T: np.ndarray) -> np.ndarray:
    """Adjoint (..., 6, 6) of T for twists ordered ``[v, w]``: ``Ad = [[R, [p]x R], [0, R]]``."""
    T = np.asarray(T, dtype=float)
    R = T[..., :3, :3]
    p = T[..., :3, 3]
    A = np.zeros(T.shape[:-2] + (6, 6))
    A[..., :3, :3] = R
    A[..., :3, 3:] = hat(p) @ R
    A[..., 3:, 3:] = R
    return A


def chordal_mean_rotation(R: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Chordal L2 mean of rotations (n, 3, 3): projection of their (weighted) mean onto SO(3)."""
    R = np.asarray(R, dtype=float)
    M = np.average(R, axis=0, weights=weights)
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt
