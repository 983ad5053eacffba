"""An independent planted-data world for the noise-floor tests and benchmarks/bench_lab_floor.py.

Written without calib's kinematics, effect formulas or synthetic_images: its own modified-DH
forward kinematics (Craig: ``T_i = Rx(alpha) Tx(a) Rz(theta) Tz(d)``, the measured frame
``T_0_K T_K_tool``), a true arm (nominal geometry + random geometric errors + a smooth
elastic deflection that is a quadratic in every normalised joint angle, which the paper's
model can represent), physical effects in closed form, and Gaussian noise on the measured
pose (body frame). From a calib ``Robot`` it reads only the nominal numbers (MDH table,
limits, tool) as data.

Effects planted (``case``):

- ``none``: clean;
- ``lens``: residual radial lens distortion (k1, k2) of a camera looking at the arm: the
  marker's corners are projected through the distorted pinhole and its pose is solved again
  as a camera without distortion would (Gauss-Newton on 9 points of a 50 mm square), so
  the pose error is what a PnP really makes, not the first-order formula of the effect;
- ``triple``: a strong elastic coupling of three joints (the deflection of a joint grows
  with the product of three normalised angles) on several joints: outside the library,
  a gross misfit of the paper's model.

Noise sources the world can write: per-row ``sigma_pos_mm``/``sigma_rot_rad`` columns
estimated from ``frames`` simulated frames (std of the mean, with ``frames - 1`` degrees of
freedom: as poor as a real 3-frame spread), or repeated configurations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from calib import PoseTable

MARKER_HALF_MM = 25.0


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    T = np.zeros(a.shape + (4, 4))
    T[..., 0, 0] = 1
    T[..., 1, 1], T[..., 1, 2], T[..., 2, 1], T[..., 2, 2] = c, -s, s, c
    T[..., 3, 3] = 1
    return T


def _rz(t):
    c, s = np.cos(t), np.sin(t)
    T = np.zeros(t.shape + (4, 4))
    T[..., 0, 0], T[..., 0, 1], T[..., 1, 0], T[..., 1, 1] = c, -s, s, c
    T[..., 2, 2] = 1
    T[..., 3, 3] = 1
    return T


def _trans(x, y, z):
    T = np.zeros(np.shape(x) + (4, 4))
    T[..., :, :] = np.eye(4)
    T[..., 0, 3], T[..., 1, 3], T[..., 2, 3] = x, y, z
    return T


def mdh_fk(alpha, a, theta, d, tool):
    """Measured-frame pose (n, 4, 4) from per-row MDH parameters (n, k) (rad, mm)."""
    zero = np.zeros_like(a)
    T = np.broadcast_to(np.eye(4), alpha.shape[:1] + (4, 4)).copy()
    for i in range(alpha.shape[1]):
        Ti = _rx(alpha[:, i]) @ _trans(a[:, i], zero[:, i], zero[:, i]) @ _rz(theta[:, i]) \
            @ _trans(zero[:, i], zero[:, i], d[:, i])
        T = T @ Ti
    return T @ tool


def _inv(T):
    R = np.swapaxes(T[..., :3, :3], -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = R
    out[..., :3, 3] = -(R @ T[..., :3, 3, None])[..., 0]
    out[..., 3, 3] = 1
    return out


@dataclass
class World:
    """A true arm: nominal numbers, geometric errors, elastic coefficients (all rad / mm)."""

    robot: object
    d_alpha: np.ndarray
    d_a: np.ndarray
    d_theta: np.ndarray
    d_d: np.ndarray
    elastic: np.ndarray  # (k, 1 + 2k): dth_j = c0 + sum_i (c1 x_i + c2 x_i^2)

    @classmethod
    def random(cls, robot, rng, geo_mm=0.3, geo_rad=1e-3, elastic_rad=1e-3):
        k = robot.k
        return cls(robot, rng.normal(0, geo_rad, k), rng.normal(0, geo_mm, k),
                   rng.normal(0, geo_rad, k), rng.normal(0, geo_mm, k),
                   rng.normal(0, elastic_rad / np.sqrt(k), (k, 1 + 2 * k)))

    def normalised(self, q):
        lo, hi = self.robot.min_rad, self.robot.max_rad
        return (2 * q - (hi + lo)) / (hi - lo)

    def elastic_rad(self, q):
        x = self.normalised(q)
        basis = np.hstack([np.ones((q.shape[0], 1)), x, x**2])  # (n, 1 + 2k)
        return basis @ self.elastic.T

    def pose(self, q, extra_theta=None):
        r = self.robot
        n = q.shape[0]
        th = q + r.theta_rad + self.d_theta + self.elastic_rad(q)
        if extra_theta is not None:
            th = th + extra_theta
        return mdh_fk(np.broadcast_to(r.alpha_rad + self.d_alpha, (n, r.k)),
                      np.broadcast_to(r.a_mm + self.d_a, (n, r.k)), th,
                      np.broadcast_to(r.d_mm + self.d_d, (n, r.k)), np.asarray(r.T_K_tool))


# -- effects in closed form ------------------------------------------------------------------
def triple_coupling(world, q, amplitude_rad, joints=(3, 5, 6)):
    """Extra joint-angle error (n, k): joint j deflects by ``A x_a x_b x_c`` with three
    neighbouring normalised angles, for each j in ``joints``."""
    x = world.normalised(q)
    out = np.zeros_like(q)
    k = q.shape[1]
    for j in joints:
        a, b, c = (j - 2) % k, (j - 1) % k, j % k
        out[:, j - 1] = amplitude_rad * x[:, a] * x[:, b] * x[:, c] * 3.0
    return out


def gear_harmonic(q, joint, cycles, amplitude_rad, phase_rad=0.7):
    """Extra joint-angle error (n, k): ``A sin(h q_j + phase)`` on one joint, h cycles per
    revolution of the joint."""
    out = np.zeros_like(q)
    out[:, joint - 1] = amplitude_rad * np.sin(cycles * q[:, joint - 1] + phase_rad)
    return out


def look_at(eye_mm, target_mm):
    """Camera pose ``T_c_0`` (4, 4): camera at ``eye_mm`` (base frame), optical axis +z
    towards ``target_mm``."""
    eye, tgt = np.asarray(eye_mm, float), np.asarray(target_mm, float)
    z = tgt - eye
    z /= np.linalg.norm(z)
    up = np.array([0.0, 0.0, 1.0])
    x = np.cross(up, z)
    if np.linalg.norm(x) < 1e-6:
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T_0_c = np.eye(4)
    T_0_c[:3, :3] = np.column_stack([x, y, z])
    T_0_c[:3, 3] = eye
    return _inv(T_0_c[None])[0]


def _marker_points():
    g = np.array([-MARKER_HALF_MM, 0.0, MARKER_HALF_MM])
    X, Y = np.meshgrid(g, g)
    return np.column_stack([X.ravel(), Y.ravel(), np.zeros(9)])  # (9, 3) marker frame


def _project(T_c_m, P_m, k1=0.0, k2=0.0):
    """Normalised image points (n, 9, 2) of marker points, with radial distortion."""
    Pc = (T_c_m[:, None, :3, :3] @ P_m[None, :, :, None])[..., 0] + T_c_m[:, None, :3, 3]
    xy = Pc[..., :2] / Pc[..., 2:3]
    r2 = np.sum(xy**2, axis=-1, keepdims=True)
    return xy * (1 + k1 * r2 + k2 * r2**2)


def _exp_twist(xi):
    """(n, 4, 4) from twists (n, 6) [v, w] (rotation by rotvec, translation v: first order
    is all a small Gauss-Newton step needs)."""
    T = np.broadcast_to(np.eye(4), (xi.shape[0], 4, 4)).copy()
    T[:, :3, :3] = Rotation.from_rotvec(xi[:, 3:]).as_matrix()
    T[:, :3, 3] = xi[:, :3]
    return T


def solve_pnp_undistorted(T_start, uv, P_m, iters=8):
    """Marker poses (n, 4, 4) that best explain normalised points ``uv`` (n, 9, 2) for a
    camera without distortion: batched Gauss-Newton from ``T_start`` (numeric Jacobian)."""
    T = T_start.copy()
    for _ in range(iters):
        r0 = (_project(T, P_m) - uv).reshape(T.shape[0], -1)
        J = np.zeros(r0.shape + (6,))
        for c in range(6):
            xi = np.zeros((T.shape[0], 6))
            xi[:, c] = 1e-6 if c < 3 else 1e-8
            rc = (_project(T @ _exp_twist(xi), P_m) - uv).reshape(T.shape[0], -1)
            J[..., c] = (rc - r0) / xi[:, c:c + 1]
        step = -np.linalg.solve(np.swapaxes(J, 1, 2) @ J, (np.swapaxes(J, 1, 2) @ r0[..., None]))[..., 0]
        T = T @ _exp_twist(step)
    return T


def lens_distorted(T_meas, T_c_0, k1, k2=0.0, T_K_m=None):
    """Measured-frame poses (n, 4, 4) as a camera with residual radial distortion (k1, k2
    on normalised coordinates) reports them: marker at ``T_K_m`` (default 40 mm along z)."""
    if T_K_m is None:
        T_K_m = _trans(0.0, 0.0, 40.0)
    P = _marker_points()
    T_c_m = T_c_0[None] @ T_meas @ T_K_m
    uv = _project(T_c_m, P, k1, k2)
    T_c_m2 = solve_pnp_undistorted(T_c_m, uv, P)
    return _inv(T_c_0)[None] @ T_c_m2 @ _inv(T_K_m[None])[0]


# -- measurement ------------------------------------------------------------------------------
def noisy(T, sigma_pos_mm, sigma_rot_rad, rng):
    """Poses with body-frame Gaussian noise, per row sigmas (n,) or scalars."""
    n = T.shape[0]
    sp = np.broadcast_to(sigma_pos_mm, (n,))[:, None]
    sr = np.broadcast_to(sigma_rot_rad, (n,))[:, None]
    out = T.copy()
    out[:, :3, :3] = T[:, :3, :3] @ Rotation.from_rotvec(rng.normal(0, 1, (n, 3)) * sr).as_matrix()
    out[:, :3, 3] = T[:, :3, 3] + (T[:, :3, :3] @ (rng.normal(0, 1, (n, 3)) * sp)[..., None])[..., 0]
    return out


#: camera pose of every case: 1.8-2 m from the arm, looking at its workspace
CAMERA_EYE_MM = (1800.0, 300.0, 900.0)
#: a camera sees a marker only up to this tilt (deg) from its line of sight
MAX_TILT_DEG = 60.0


def camera_pose(world, robot):
    """The camera of every case (looks at the mean height of random poses)."""
    T = world.pose(robot.random_configurations(200, np.random.default_rng(99)))
    return look_at(CAMERA_EYE_MM, [0.0, 0.0, float(np.mean(T[:, 2, 3]))])


def _visible_configurations(world, robot, n, rng):
    """``n`` random configurations whose marker (the measured frame's z axis) faces the
    camera within MAX_TILT_DEG, as a vision stage would keep."""
    T_c_0 = camera_pose(world, robot)
    out = []
    while sum(len(o) for o in out) < n:
        q = robot.random_configurations(4 * n, rng)
        T_c = T_c_0[None] @ world.pose(q)
        ray = T_c[:, :3, 3] / np.linalg.norm(T_c[:, :3, 3], axis=1, keepdims=True)
        cos_tilt = -np.einsum("ni,ni->n", T_c[:, :3, 2], ray)
        out.append(q[cos_tilt > np.cos(np.radians(MAX_TILT_DEG))])
    return np.vstack(out)[:n]


@dataclass
class Case:
    """A planted data set: the robot (nominal), the pose table, the truth about its noise."""

    robot: object
    poses: PoseTable
    sigma_pos_mm: float
    sigma_rot_rad: float
    T_c_0: np.ndarray
    signature_mm: float
    case: str


def make_case(robot, case="none", seed=0, n=200, sigma_pos_mm=0.02, sigma_rot_rad=5e-5,
              k1=0.0, k2=0.0, triple_rad=0.0, frames=0, repeats=0, loads=(0.0,),
              joint=3, cycles=1.0, harmonic_rad=0.0) -> Case:
    """A planted data set of ``n`` distinct configurations.

    frames : > 1 writes per-row sigma columns estimated from that many simulated frames
        (std of the mean; each row's noise varies with a random per-row level, 0.6-1.6x)
    repeats : that many configurations are measured twice more, at random places in the
        measurement order
    """
    rng = np.random.default_rng(seed)
    world = World.random(robot, rng)
    q = _visible_configurations(world, robot, n, rng)
    if repeats:
        q = np.vstack([q, q[:repeats], q[:repeats]])
    m = q.shape[0]
    load = np.resize(np.asarray(loads, float), m)
    T_true = world.pose(q)
    extra = None
    if case == "triple":
        extra = triple_coupling(world, q, triple_rad)
        T_true = world.pose(q, extra)
    if case == "harmonic":
        T_true = world.pose(q, gear_harmonic(q, joint, cycles, harmonic_rad))
    T_c_0 = camera_pose(world, robot)
    if case == "lens":
        T_true = lens_distorted(T_true, T_c_0, k1, k2)
    T_clean = world.pose(q)
    signature = float(np.sqrt(np.mean(np.sum((T_true[:, :3, 3] - T_clean[:, :3, 3]) ** 2, axis=1))))
    sp_cols = sr_cols = None
    if frames > 1:
        level = rng.uniform(0.6, 1.6, m)
        true_sp, true_sr = sigma_pos_mm * level, sigma_rot_rad * level
        # frames of one configuration scatter by sqrt(frames) x the mean's sigma
        shots = [noisy(T_true, true_sp * np.sqrt(frames), true_sr * np.sqrt(frames), rng)
                 for _ in range(frames)]
        pos = np.stack([s[:, :3, 3] for s in shots])  # (F, m, 3)
        meas = T_true.copy()
        meas[:, :3, 3] = pos.mean(axis=0)
        rot = np.stack([Rotation.from_matrix(np.swapaxes(T_true[:, :3, :3], 1, 2) @ s[:, :3, :3]).as_rotvec()
                        for s in shots])
        meas[:, :3, :3] = T_true[:, :3, :3] @ Rotation.from_rotvec(rot.mean(axis=0)).as_matrix()
        sp_cols = np.sqrt(np.mean(pos.var(axis=0, ddof=1), axis=1) / frames)
        sr_cols = np.sqrt(np.mean(rot.var(axis=0, ddof=1), axis=1) / frames)
        sigma_eff = float(np.sqrt(np.mean(true_sp**2)))
    else:
        meas = noisy(T_true, sigma_pos_mm, sigma_rot_rad, rng)
        sigma_eff = sigma_pos_mm
    seq = rng.permutation(m)
    extra_cols = {} if frames <= 1 else {"sigma_dof": np.full(m, 3.0 * (frames - 1))}
    table = PoseTable(config=[f"c{i}" for i in range(m)], seq=seq, q_rad=q, load_kg=load,
                      time_s=10.0 * seq, T_0_K=meas, sigma_pos_mm=sp_cols, sigma_rot_rad=sr_cols,
                      source=f"elastocal.worlds.floor_world:{case}:{seed}", **extra_cols)
    return Case(robot, table, sigma_eff, sigma_rot_rad, T_c_0, signature, case)
