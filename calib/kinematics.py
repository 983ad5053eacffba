"""Batched Modified-DH forward kinematics and the differential-motion (twist) Jacobian.

Frame i follows frame i-1 by ``Rx(alpha_i) Dx(a_i) Rz(theta_i) Dz(d_i)`` (paper eq. 2).
The twist Jacobian gives, for every configuration and every joint, how a small change of
``[alpha_i, a_i, theta_i, d_i]`` moves the measured frame, as a body twist ``[v, w]`` in that
frame (mm, rad). This is the paper's eq. 8-11 (``J_i^k C_i``) written with axes and points in
the base frame, which is cheaper to batch.
"""

from __future__ import annotations

import numpy as np

from . import se3


def chain(alpha, a, theta, d) -> np.ndarray:
    """All joint frames of MDH chains: ``frames[:, i] = T_0_i`` (frame 0 = identity).

    Arguments broadcast to (n, k); angles rad, lengths mm. Returns (n, k+1, 4, 4).
    """
    alpha, a, theta, d = np.broadcast_arrays(*(np.atleast_2d(x) for x in (alpha, a, theta, d)))
    n, k = alpha.shape
    links = se3.mdh_transform(alpha, a, theta, d)
    frames = np.empty((n, k + 1, 4, 4))
    frames[:, 0] = np.eye(4)
    for i in range(k):
        frames[:, i + 1] = frames[:, i] @ links[:, i]
    return frames


def forward_kinematics(robot, q_rad: np.ndarray, mdh_offsets: np.ndarray | None = None):
    """Pose of the measured frame (n, 4, 4) for commands q (n, k) rad.

    ``mdh_offsets`` (n, k, 4) or (k, 4), optional, is added to ``[alpha, a, theta, d]``
    (rad, mm, rad, mm). ``theta = q + theta_offset + offsets[..., 2]``.
    """
    frames = frames_of(robot, q_rad, mdh_offsets)
    return frames[:, -1] @ robot.T_K_tool


def frames_of(robot, q_rad: np.ndarray, mdh_offsets: np.ndarray | None = None) -> np.ndarray:
    """All joint frames (n, k+1, 4, 4) of ``robot`` (see :func:`forward_kinematics`)."""
    q = np.atleast_2d(np.asarray(q_rad, dtype=float))
    if q.shape[-1] != robot.k:
        raise ValueError(f"q has {q.shape[-1]} joints, robot has {robot.k}")
    alpha = np.broadcast_to(robot.alpha_rad, q.shape)
    a = np.broadcast_to(robot.a_mm, q.shape)
    theta = q + robot.theta_rad
    d = np.broadcast_to(robot.d_mm, q.shape)
    if mdh_offsets is not None:
        off = np.broadcast_to(mdh_offsets, q.shape + (4,))
        alpha = alpha + off[..., 0]
        a = a + off[..., 1]
        theta = theta + off[..., 2]
        d = d + off[..., 3]
    return chain(alpha, a, theta, d)


def mdh_twist_jacobian(frames: np.ndarray, T_end: np.ndarray) -> np.ndarray:
    """Body-twist Jacobian of ``T_end`` w.r.t. every joint's ``[alpha, a, theta, d]``.

    ``frames`` (n, k+1, 4, 4) from :func:`chain`; ``T_end`` (n, 4, 4) the measured frame.
    Returns (n, 6, k, 4): rows ``[v (mm), w (rad)]`` in the measured frame; columns per joint
    ``d/d alpha`` (rotation about x_{i-1} through o_{i-1}), ``d/d a`` (translation along
    x_{i-1}), ``d/d theta`` (rotation about z_i through o_i), ``d/d d`` (along z_i).
    """
    x_prev = frames[:, :-1, :3, 0]  # (n, k, 3)
    o_prev = frames[:, :-1, :3, 3]
    z_i = frames[:, 1:, :3, 2]
    o_i = frames[:, 1:, :3, 3]
    p_end = T_end[:, None, :3, 3]
    Rt = np.swapaxes(T_end[:, :3, :3], -1, -2)  # (n, 3, 3)
    n, k = x_prev.shape[:2]
    v = np.empty((n, k, 4, 3))
    w = np.zeros((n, k, 4, 3))
    v[:, :, 0] = np.cross(x_prev, p_end - o_prev)
    w[:, :, 0] = x_prev
    v[:, :, 1] = x_prev
    v[:, :, 2] = np.cross(z_i, p_end - o_i)
    w[:, :, 2] = z_i
    v[:, :, 3] = z_i
    J = np.empty((n, 6, k, 4))
    J[:, :3] = np.einsum("nab,nkcb->nakc", Rt, v)
    J[:, 3:] = np.einsum("nab,nkcb->nakc", Rt, w)
    return J
