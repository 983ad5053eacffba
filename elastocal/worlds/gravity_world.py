"""A second physics world for the model lab's gravity, written apart from ``calib``'s and
from ``elastocal/worlds/physics_world.py`` (issue 18, item 6).

What it plants, from the issue's description only:

- **point-mass arms** (:func:`point_mass_case`): the paper's 8- and 12-joint arms, a point
  mass of 0.25 kg at the origin of every MDH frame, the payload at the flange (the
  measured frame's origin), gravity along -z of the base; every joint yields in
  proportion to its gravity torque (one compliance per joint, drawn over a factor three,
  scaled to a given sag at the flange); optionally one joint's zero drifting linearly
  with time;
- **TALOS** (:func:`talos_case`): the 9-joint left chain of the TALOS URDF (torso + left
  arm) with the URDF's composite link inertials, masses off by up to 20 % and centres by up
  to 15 mm in the truth, a soft torso (both torso joints, 10 times the arm joints'
  compliance), one payload (the humanoid carries nothing) and motion-capture noise.

Own code throughout: the chain is composed with 4x4 homogeneous matrices one joint at a
time (MDH arms: ``Rx(alpha) Tx(a) Rz(theta + q) Tz(d)``; TALOS: the URDF joint origins and
axis rotations composed here, with scipy's rotations), and the gravity torques are the
transposed point Jacobians applied to the weights, ``tau_j = z_j . sum_p (p - o_j) x m_p
g`` over every mass beyond joint j, evaluated on the sagged arm (a fixed-point iteration
of the statics). ``calib`` serves for the formats only (``Robot`` to describe the nominal
arm, ``PoseTable`` for the measurements, the URDF reader for the file).

The measuring side gets what a user has: the nominal robot (for TALOS: from the URDF,
inertials included), the commanded angles, the payloads, the times and noisy poses.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from calib.robot.nominal import Robot, paper8_robot, paper12_robot
from calib.robot.urdf import read_urdf
from calib.tables.posetable import PoseTable

#: m/s^2, along -z of the base
GRAVITY_MPS2 = 9.80665
#: point mass at every MDH frame origin (kg)
POINT_KG = 0.25
TALOS_URDF = "/work/shared/data/talos/talos_torso_arms.urdf"


@dataclass
class GravityCase:
    """One generated data set: what the lab sees (robot, poses, sigmas) and the truth.

    compliance_rad_per_Nm (k,): the planted compliances; sag_mm: RMS move of the measured
    frame's origin the sag makes; drift: (joint, rad per s) or None; mass_kg (k,) and
    com_mm (k, 3): the true inertials in the truth's own frames (for information)."""

    robot: Robot
    poses: PoseTable
    sigma_pos_mm: float
    sigma_rot_rad: float
    compliance_rad_per_Nm: np.ndarray
    sag_mm: float
    drift: tuple | None = None
    truth: dict = field(default_factory=dict)


# -- point-mass MDH arms ---------------------------------------------------------------------
def _h_rot_x(a: np.ndarray) -> np.ndarray:
    n = a.shape[0]
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 1, 1], T[:, 1, 2], T[:, 2, 1], T[:, 2, 2] = np.cos(a), -np.sin(a), np.sin(a), np.cos(a)
    return T


def _h_rot_z(t: np.ndarray) -> np.ndarray:
    n = t.shape[0]
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = np.cos(t), -np.sin(t), np.sin(t), np.cos(t)
    return T


def _h_shift(v: np.ndarray) -> np.ndarray:
    T = np.tile(np.eye(4), (v.shape[0], 1, 1))
    T[:, :3, 3] = v
    return T


def mdh_chain(mdh: dict, q: np.ndarray) -> np.ndarray:
    """Frames (n, k + 1, 4, 4) in the base (mm): joint frames 1..k, then the measured frame.
    ``mdh``: arrays alpha (rad), a (mm), theta (rad), d (mm) of shape (k,) and tool (4, 4)."""
    n, k = q.shape
    T = np.tile(np.eye(4), (n, 1, 1))
    out = np.empty((n, k + 1, 4, 4))
    for i in range(k):
        ax = np.array([mdh["a"][i], 0.0, 0.0])
        T = T @ _h_rot_x(np.full(n, mdh["alpha"][i])) @ _h_shift(np.tile(ax, (n, 1)))
        T = T @ _h_rot_z(q[:, i] + mdh["theta"][i]) @ _h_shift(np.tile([0.0, 0.0, mdh["d"][i]], (n, 1)))
        out[:, i] = T
    out[:, k] = T @ mdh["tool"]
    return out


def weight_torques(origins: np.ndarray, axes: np.ndarray, points: np.ndarray, kg: np.ndarray,
                   carried: np.ndarray) -> np.ndarray:
    """Gravity torques (n, k) N*m about the joint axes: ``tau_j = z_j . sum_p (p - o_j) x m_p
    g`` over the masses p that joint j carries.

    origins, axes : (n, k, 3) joint origins (mm) and unit axes in the base; points : (n, P, 3)
    mm; kg : (n, P) or (P,) masses; carried : (k, P) bool, whether joint j carries mass p."""
    g = np.array([0.0, 0.0, -GRAVITY_MPS2])
    force = np.broadcast_to(kg, points.shape[:2])[..., None] * g  # (n, P, 3) N
    lever = (points[:, None, :, :] - origins[:, :, None, :]) / 1000.0  # (n, k, P, 3) m
    moment = np.cross(lever, force[:, None])  # (n, k, P, 3)
    return np.einsum("nkpc,nkc,kp->nk", moment, axes, carried.astype(float))


def _mdh_of(robot: Robot, rng, error: bool) -> dict:
    k = robot.k
    e = (lambda s: rng.uniform(-s, s, k)) if error else (lambda s: np.zeros(k))
    return {"alpha": robot.alpha_rad + e(1e-3), "a": robot.a_mm + e(0.3), "theta": robot.theta_rad + e(2e-3),
            "d": robot.d_mm + e(0.3), "tool": np.asarray(robot.T_K_tool, float)}


def _point_torques(mdh: dict, q: np.ndarray, load_kg: np.ndarray) -> np.ndarray:
    """Torques (n, k) of 0.25 kg at every joint frame origin and the payload at the flange."""
    n, k = q.shape
    F = mdh_chain(mdh, q)
    o, z = F[:, :k, :3, 3], F[:, :k, :3, 2]
    points = np.concatenate([o, F[:, k:, :3, 3]], axis=1)  # (n, k + 1, 3)
    kg = np.concatenate([np.full((n, k), POINT_KG), load_kg[:, None]], axis=1)
    carried = np.arange(k + 1)[None, :] >= np.arange(k)[:, None]  # frame origins i >= j, payload
    return weight_torques(o, z, points, kg, carried)


def _sagged(torques, q: np.ndarray, c: np.ndarray, rounds: int = 4) -> np.ndarray:
    """Joint deflections (n, k) rad where the springs balance gravity on the sagged arm."""
    dq = np.zeros_like(q)
    for _ in range(rounds):
        dq = torques(q + dq) * c
    return dq


def _measure(frames_of_q, q_true: np.ndarray, rng, sigma_pos_mm: float, sigma_rot_rad: float) -> np.ndarray:
    T = frames_of_q(q_true).copy()
    n = T.shape[0]
    dR = Rotation.from_rotvec(rng.normal(0.0, sigma_rot_rad, (n, 3))).as_matrix()
    T[:, :3, 3] += np.einsum("nab,nb->na", T[:, :3, :3], rng.normal(0.0, sigma_pos_mm, (n, 3)))
    T[:, :3, :3] = T[:, :3, :3] @ dR
    return T


def _rms_mm(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a[:, :3, 3] - b[:, :3, 3]) ** 2, axis=1))))


def point_mass_case(joints: int = 8, seed: int = 0, n: int = 200, sag_mm: float = 1.0, drift_mm: float = 0.0,
                    loads=(0.0, 1.0, 2.0), sigma_pos_mm: float = 0.02,
                    sigma_rot_rad: float = 5e-5, rigid_joints=(), reversed_joints=()) -> GravityCase:
    """The issue's point-mass world on the paper's 8- or 12-joint arm.

    sag_mm : RMS move (mm) of the measured frame the gravity sag makes; drift_mm : RMS move
    of a linear drift of one joint's zero over the session (0: none); loads : payloads
    (kg), cycled over the rows; noise 1-sigma ``sigma_pos_mm`` / ``sigma_rot_rad``;
    rigid_joints : 1-based joints with zero compliance (the others as before, same draws);
    reversed_joints : 1-based joints that give way *against* their gravity torque (a
    negative compliance: not physical, a planted misfit that looks like one)."""
    robot = {8: paper8_robot, 12: paper12_robot}[joints]()
    k = robot.k
    rng = np.random.default_rng([18, joints, seed, int(drift_mm > 0)])
    true = _mdh_of(robot, rng, error=True)
    q = rng.uniform(robot.min_rad, robot.max_rad, (n, k))
    seq = rng.permutation(n)
    t_s = 10.0 * seq.astype(float)
    load = np.asarray(loads, float)[np.arange(n) % len(loads)]

    def tool(qq):
        return mdh_chain(true, qq)[:, k]

    shape = 10 ** rng.uniform(0.0, np.log10(3.0), k) * 1e-4  # rad / (N*m), rescaled below
    T0 = tool(q)
    unit = _rms_mm(tool(q + _point_torques(true, q, load) * shape), T0)
    c = shape * sag_mm / unit
    c[np.asarray(rigid_joints, dtype=int) - 1] = 0.0
    c[np.asarray(reversed_joints, dtype=int) - 1] *= -1.0
    dq = _sagged(lambda qq: _point_torques(true, qq, load), q, c)
    drift = None
    if drift_mm > 0:
        j = int(rng.integers(1, k - 1))  # a joint with a lever to the flange
        ramp = np.zeros((n, k))
        ramp[:, j] = t_s / t_s.max()
        per = _rms_mm(tool(q + dq + 1e-4 * ramp), tool(q + dq)) / 1e-4
        rate = drift_mm / per / t_s.max()
        dq = dq + ramp * rate * t_s.max()
        drift = (j + 1, rate)
    T = _measure(tool, q + dq, rng, sigma_pos_mm, sigma_rot_rad)
    poses = PoseTable(config=[f"p{i:04d}" for i in range(n)], seq=seq, q_rad=q, load_kg=load, time_s=t_s,
                      T_0_K=T)
    return GravityCase(robot, poses, sigma_pos_mm, sigma_rot_rad, c, _rms_mm(tool(q + dq), T0), drift,
                       {"point_kg": POINT_KG})


# -- TALOS from its URDF -----------------------------------------------------------------------
def _joint_motion(axis: np.ndarray, q: np.ndarray) -> np.ndarray:
    T = np.tile(np.eye(4), (q.shape[0], 1, 1))
    T[:, :3, :3] = Rotation.from_rotvec(q[:, None] * axis[None, :]).as_matrix()
    return T


class UrdfArm:
    """The chain ``base -> tip`` of a URDF, composed here: per moving joint its frame in the
    base, and the inertial lumped on it (the moving joint's child and the fixed links after
    it, up to the next moving joint)."""

    def __init__(self, path, base: str, tip: str):
        model = read_urdf(path)
        by_child = {j.child: j for j in model.joints.values()}
        chain, link = [], tip
        while link != base:
            j = by_child[link]
            chain.append(j)
            link = j.parent
        self.joints = chain[::-1]
        self.moving = [j for j in self.joints if j.type != "fixed"]
        self.links = model.links
        self.tip = tip
        on_chain = {j.child for j in self.joints} | {base}
        below: dict = {}
        for j in model.joints.values():
            below.setdefault(j.parent, []).append(j)
        #: per chain link, the bodies hanging off it (other joints at zero): (name, T (4, 4))
        self.hanging = {c: self._off_chain(c, np.eye(4), below, on_chain) for c in on_chain}

    def _off_chain(self, link: str, T: np.ndarray, below: dict, on_chain: set) -> list:
        out = []
        for j in below.get(link, []):
            if j.child in on_chain:
                continue
            Tc = T @ j.T_parent_joint
            out += [(j.child, Tc)] + self._off_chain(j.child, Tc, below, on_chain)
        return out

    def frames(self, q: np.ndarray) -> tuple[np.ndarray, list]:
        """(n, k, 4, 4) frames of the moving joints' child links (mm) and, per chain joint,
        (its child link, frame (n, 4, 4), index of the last moving joint before it)."""
        n = q.shape[0]
        T = np.tile(np.eye(4), (n, 1, 1))
        out, per_link, i = [], [], -1
        for j in self.joints:
            T = T @ j.T_parent_joint
            if j.type != "fixed":
                i += 1
                T = T @ _joint_motion(np.asarray(j.axis, float), q[:, i])
                out.append(T)
            per_link.append((j.child, T, i))
        return np.stack(out, axis=1), per_link

    def torques(self, q: np.ndarray, scale_kg: dict, shift_mm: dict) -> np.ndarray:
        """Gravity torques (n, k) N*m of the chain's link inertials (masses times
        ``scale_kg[link]``, centres moved by ``shift_mm[link]`` in the link frame)."""
        F, per_link = self.frames(q)
        pts, kg, owner = [], [], []
        for name, T, i in per_link:
            if i < 0:
                continue
            for body, T_rel in [(name, np.eye(4))] + self.hanging[name]:
                inert = self.links.get(body)
                if inert is None or inert.mass_kg == 0:
                    continue
                c = T_rel[:3, :3] @ np.asarray(inert.com_mm, float) + T_rel[:3, 3] + shift_mm.get(name, 0.0)
                pts.append(np.einsum("nab,b->na", T[:, :3, :3], c) + T[:, :3, 3])
                kg.append(inert.mass_kg * scale_kg.get(name, 1.0))
                owner.append(i)
        carried = np.arange(F.shape[1])[:, None] <= np.array(owner)[None, :]
        axes = np.stack([F[:, i, :3, :3] @ np.asarray(j.axis, float) for i, j in enumerate(self.moving)],
                        axis=1)
        return weight_torques(F[:, :, :3, 3], axes, np.stack(pts, axis=1), np.array(kg), carried)

    def tool(self, q: np.ndarray) -> np.ndarray:
        return self.frames(q)[0][:, -1]


def talos_case(seed: int = 0, n: int = 56, torso_mrad_per_Nm: float = 0.2, arm_mrad_per_Nm: float = 0.01,
               sigma_pos_mm: float = 0.3, sigma_rot_rad: float = 1e-3, path=TALOS_URDF) -> GravityCase:
    """TALOS's left chain (torso_1 .. arm_left_7) under gravity from its URDF inertials.

    The truth: link masses scaled by 0.8 - 1.2 and centres moved by up to 15 mm (the URDF is
    a good but not exact description), a torso compliance ``torso_mrad_per_Nm`` on both
    torso joints and ``arm_mrad_per_Nm`` on the arm joints, small geometric errors of the
    joint origins (0.3 mm, 1 mrad), ``n`` postures within the joint limits, motion-capture
    noise ``sigma_pos_mm`` / ``sigma_rot_rad``. The lab gets the robot converted from the
    same URDF (with its inertials)."""
    from calib.robot.urdf_convert import load_robot_description  # the user's robot, not the truth's

    robot = load_robot_description(path, tip="arm_left_7_link")
    arm = UrdfArm(path, "base_link", "arm_left_7_link")
    rng = np.random.default_rng([18, 9, seed])
    k = robot.k
    lo, hi = robot.min_rad, robot.max_rad
    q = lo + (hi - lo) * rng.uniform(0.1, 0.9, (n, k))
    names = [j.child for j in arm.joints]
    scale = {m: rng.uniform(0.8, 1.2) for m in names}
    shift = {m: rng.uniform(-15.0, 15.0, 3) for m in names}
    off = rng.uniform(-2e-3, 2e-3, k)  # joint zero offsets (rad)

    def tool(qq):
        return arm.tool(qq + off)

    c = np.full(k, arm_mrad_per_Nm * 1e-3)
    c[:2] = torso_mrad_per_Nm * 1e-3
    dq = _sagged(lambda qq: arm.torques(qq + off, scale, shift), q, c)
    T = _measure(tool, q + dq, rng, sigma_pos_mm, sigma_rot_rad)
    seq = np.arange(n)
    poses = PoseTable(config=[f"posture{i:03d}" for i in range(n)], seq=seq, q_rad=q, load_kg=np.zeros(n),
                      time_s=30.0 * seq, T_0_K=T)
    return GravityCase(robot, poses, sigma_pos_mm, sigma_rot_rad, c, _rms_mm(tool(q + dq), tool(q)), None,
                       {"mass_scale": scale, "com_shift_mm": shift})
