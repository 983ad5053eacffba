"""Batched Modified-DH forward kinematics and the differential-motion (twist) Jacobian.

Frame i follows frame i-1 by ``Rx(alpha_i) Dx(a_i) [Ry(beta_i) Dy(b_i)] Rz(theta_i)
Dz(d_i)`` (paper eq. 2; Hayati's ``beta, b`` are zero except where a robot converted from
URDF has (nearly) parallel consecutive axes). Frame 0 sits at ``robot.T_base_0`` in the
robot's base frame (identity for robot.toml robots) and the measured frame at
``T_K_tool`` in the last joint frame.

A revolute joint adds its command to ``theta``, a prismatic joint to ``d``. The joint
channel of the model (``offsets``, (n, k, 4) or (n, k, 6)) therefore has these columns:

==  =====================================================================
0   ``alpha`` (rad): rotation about ``x_{i-1}``
1   ``a`` (mm): translation along ``x_{i-1}``
2   the joint variable: ``theta`` (rad) of a revolute, ``d`` (mm) of a prismatic joint
3   the other z parameter: ``d`` (mm) of a revolute, ``theta`` (rad) of a prismatic joint
4   ``beta`` (rad): rotation about the y axis reached after ``Rx(alpha) Dx(a)``
5   ``b`` (mm): translation along that axis
==  =====================================================================

so that every joint-angle effect (Chebyshev, backlash, compliance, ...) acts on the joint
variable of either kind of joint. The six columns together are a complete small motion of
the joint's placement (a twist at the point where ``x_{i-1}``'s common normal meets
``z_i``). The twist Jacobian gives, for every configuration and every joint, how a small
change of each column moves the measured frame, as a body twist ``[v, w]`` in that frame
(mm, rad): the paper's eq. 8-11 (``J_i^k C_i``) written with axes and points in the base
frame, which is cheaper to batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.utils import se3

#: number of columns of the joint channel (see the module docstring)
N_OFFSETS = 6


@dataclass(frozen=True)
class LinkParameters:
    """Total MDH parameters (n, k) of every joint in every configuration (rad, mm)."""

    alpha: np.ndarray
    a: np.ndarray
    theta: np.ndarray
    d: np.ndarray
    beta: np.ndarray
    b: np.ndarray

    @property
    def hayati(self) -> bool:
        """Whether any ``beta`` or ``b`` is non-zero."""
        return bool(np.any(self.beta) or np.any(self.b))


def link_parameters(robot, q_rad: np.ndarray, offsets: np.ndarray | None = None) -> LinkParameters:
    """MDH parameters of ``robot`` at commands ``q_rad`` (n, k) (rad; mm for prismatic
    joints) plus the joint-channel ``offsets`` ((n, k, c) or (k, c), c = 4 or 6)."""
    q = np.atleast_2d(np.asarray(q_rad, dtype=float))
    if q.shape[-1] != robot.k:
        raise ValueError(f"q has {q.shape[-1]} joints, robot has {robot.k}")
    off = np.zeros(q.shape + (N_OFFSETS,))
    if offsets is not None:
        o = np.asarray(offsets, dtype=float)
        off[..., : o.shape[-1]] += np.broadcast_to(o, q.shape + (o.shape[-1],))
    pris = robot.prismatic
    var = q + off[..., 2]
    return LinkParameters(
        alpha=robot.alpha_rad + off[..., 0],
        a=robot.a_mm + off[..., 1],
        theta=robot.theta_rad + np.where(pris, off[..., 3], var),
        d=robot.d_mm + np.where(pris, var, off[..., 3]),
        beta=robot.beta_rad + off[..., 4],
        b=robot.b_mm + off[..., 5],
    )


def chain(alpha, a, theta, d, beta=None, b=None, T_base=None, with_mids: bool = False):
    """All joint frames of MDH chains: ``frames[:, i] = T_base_i`` (frame 0 = ``T_base``,
    default identity).

    Arguments broadcast to (n, k); angles rad, lengths mm. Returns (n, k+1, 4, 4), and with
    ``with_mids`` also the frames reached after ``Rx(alpha) Dx(a) Ry(beta) Dy(b)`` (n, k, 4, 4).
    """
    alpha, a, theta, d = np.broadcast_arrays(*(np.atleast_2d(x) for x in (alpha, a, theta, d)))
    n, k = alpha.shape
    links = se3.mdh_transform(alpha, a, theta, d, beta, b)
    frames = np.empty((n, k + 1, 4, 4))
    frames[:, 0] = np.eye(4) if T_base is None else T_base
    for i in range(k):
        frames[:, i + 1] = frames[:, i] @ links[:, i]
    if not with_mids:
        return frames
    zero = np.zeros_like(alpha)
    beta = np.broadcast_to(zero if beta is None else beta, alpha.shape)
    b = np.broadcast_to(zero if b is None else b, alpha.shape)
    front = se3.make_T(se3.rot_x(alpha), np.stack([a, zero, zero], axis=-1))
    middle = se3.make_T(se3.rot_y(beta), np.stack([zero, b, zero], axis=-1))
    return frames, frames[:, :-1] @ front @ middle


def frames_of(robot, q_rad: np.ndarray, offsets: np.ndarray | None = None) -> np.ndarray:
    """All joint frames (n, k+1, 4, 4) of ``robot`` in its base frame (frame 0 at
    ``robot.T_base_0``); see :func:`link_parameters` for the arguments."""
    lp = link_parameters(robot, q_rad, offsets)
    return chain(lp.alpha, lp.a, lp.theta, lp.d, lp.beta, lp.b, T_base=robot.T_base_0)


def forward_kinematics(robot, q_rad: np.ndarray, offsets: np.ndarray | None = None):
    """Pose of the measured frame (n, 4, 4) in the base frame for commands q (n, k)."""
    return frames_of(robot, q_rad, offsets)[:, -1] @ robot.T_K_tool


def frames_and_jacobian(robot, q_rad: np.ndarray, offsets: np.ndarray | None = None):
    """Joint frames (n, k+1, 4, 4), the measured frame (n, 4, 4) and its twist Jacobian
    (n, 6, k, 6) w.r.t. every joint-channel column (see :func:`mdh_twist_jacobian`)."""
    lp = link_parameters(robot, q_rad, offsets)
    mids = None
    if lp.hayati:
        frames, mids = chain(lp.alpha, lp.a, lp.theta, lp.d, lp.beta, lp.b,
                             T_base=robot.T_base_0, with_mids=True)
    else:
        frames = chain(lp.alpha, lp.a, lp.theta, lp.d, T_base=robot.T_base_0)
    T = frames[:, -1] @ robot.T_K_tool
    return frames, T, mdh_twist_jacobian(frames, T, prismatic=robot.prismatic, mids=mids)


def mdh_twist_jacobian(frames: np.ndarray, T_end: np.ndarray, prismatic=None,
                       mids: np.ndarray | None = None) -> np.ndarray:
    """Body-twist Jacobian of ``T_end`` w.r.t. every joint's six joint-channel columns.

    ``frames`` (n, k+1, 4, 4) from :func:`chain`; ``T_end`` (n, 4, 4) the measured frame;
    ``prismatic`` (k,) bool marks joints whose variable is ``d``; ``mids`` the frames after
    ``Rx Dx Ry Dy`` (needed only when some ``beta`` is non-zero). Returns (n, 6, k, 6): rows
    ``[v (mm), w (rad)]`` in the measured frame; columns per joint ``d/d alpha`` (rotation
    about x_{i-1} through o_{i-1}), ``d/d a`` (translation along x_{i-1}), the joint
    variable (rotation about z_i through o_i for a revolute joint, translation along z_i for
    a prismatic one), the other z parameter, ``d/d beta`` (rotation about the middle y
    axis), ``d/d b`` (translation along it).
    """
    x_prev = frames[:, :-1, :3, 0]  # (n, k, 3)
    o_prev = frames[:, :-1, :3, 3]
    z_i = frames[:, 1:, :3, 2]
    o_i = frames[:, 1:, :3, 3]
    if mids is None:  # beta = 0: the middle frame is (x_{i-1}, z_i x x_{i-1}, z_i)
        y_mid = np.cross(z_i, x_prev)
        o_mid = o_prev + np.einsum("nkc,nkc->nk", o_i - o_prev, x_prev)[..., None] * x_prev
    else:
        y_mid = mids[..., :3, 1]
        o_mid = mids[..., :3, 3]
    p_end = T_end[:, None, :3, 3]
    Rt = np.swapaxes(T_end[:, :3, :3], -1, -2)  # (n, 3, 3)
    n, k = x_prev.shape[:2]
    v = np.zeros((n, k, N_OFFSETS, 3))
    w = np.zeros((n, k, N_OFFSETS, 3))
    v[:, :, 0] = np.cross(x_prev, p_end - o_prev)
    w[:, :, 0] = x_prev
    v[:, :, 1] = x_prev
    v[:, :, 2] = np.cross(z_i, p_end - o_i)
    w[:, :, 2] = z_i
    v[:, :, 3] = z_i
    v[:, :, 4] = np.cross(y_mid, p_end - o_mid)
    w[:, :, 4] = y_mid
    v[:, :, 5] = y_mid
    if prismatic is not None and np.any(prismatic):
        pj = np.flatnonzero(prismatic)
        v[:, pj, 2], v[:, pj, 3] = v[:, pj, 3].copy(), v[:, pj, 2].copy()
        w[:, pj, 2], w[:, pj, 3] = w[:, pj, 3].copy(), w[:, pj, 2].copy()
    J = np.empty((n, 6, k, N_OFFSETS))
    J[:, :3] = np.einsum("nab,nkcb->nakc", Rt, v)
    J[:, 3:] = np.einsum("nab,nkcb->nakc", Rt, w)
    return J
