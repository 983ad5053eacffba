"""An independent planted world for the physics of the model lab (gravity, load-dependent
friction, thermal growth, two effects at once).

Written from scratch for issue 11, sharing no formula with ``calib`` or
``synthetic_images``: its own Modified-DH chain (explicit rotation matrices, one link at a
time), its own static gravity torques (a backward Newton-Euler recursion of force and moment
from the payload to the base, on the *true* arm, evaluated again on the sagged arm), its own
approach directions and time laws. ``calib`` is used for the formats only (``Robot`` to
describe the nominal arm to the lab, ``PoseTable`` to hold the measurements).

The true arm differs from the nominal one by small geometric errors (axis tilts up to
2 mrad, lengths up to 0.5 mm, zero offsets up to 5 mrad; the measured frame on the flange
as described) and a smooth elastic error in the
span of the paper's model (a second-degree polynomial of every normalised joint angle); on
top, one or two planted effects:

- ``gravity``: every joint is a torsional spring (stiffness drawn per joint over a factor
  four) loaded by the weight of the links beyond it (masses falling off along the arm with
  a 25 % spread, centres of mass scattered around the link, off its axis) and of the
  payload (its centre 40 mm in front of the flange, off-centre);
- ``load-friction``: one joint lags against its motion by ``f0 + f1 |tau|``, with ``tau``
  its gravity torque (bearing friction growing with the load);
- ``thermal``: one link's length grows as ``1 - exp(-t / tau)`` over the session;
- ``gravity+drift``: gravity and one joint's zero creeping as ``1 - exp(-t / tau)``;
- ``gravity+load-friction``: the two together (friction on one joint).

Each planted effect is scaled to a given *signature*: the RMS change it makes to the
measured positions (mm). Noise: Gaussian, 1-sigma ``sigma_pos_mm`` per position component
and ``sigma_rot_rad`` per rotation component of a body twist.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from calib.robot.nominal import Robot, paper8_robot, paper12_robot
from calib.tables.posetable import PoseTable

G_MPS2 = 9.81
KINDS = ("gravity", "load-friction", "thermal", "gravity+drift", "gravity+load-friction", "none")


def seven_axis_robot() -> Robot:
    """A 7-axis arm of the collaborative kind: every axis at right angles to the previous
    one, a vertical first axis, 340 mm to the shoulder, 400 mm upper arm and forearm along
    the axes (``d``), a 126 mm flange and a 60 mm tool."""
    deg = np.radians
    return Robot(
        alpha_rad=deg([0.0, -90.0, 90.0, 90.0, -90.0, -90.0, 90.0]),
        a_mm=np.zeros(7),
        theta_rad=np.zeros(7),
        d_mm=np.array([340.0, 0.0, 400.0, 0.0, 400.0, 0.0, 126.0]),
        min_rad=deg([-160.0, -110.0, -160.0, -110.0, -160.0, -110.0, -170.0]),
        max_rad=deg([160.0, 110.0, 160.0, 110.0, 160.0, 110.0, 170.0]),
        name="seven-axis",
        T_K_tool=np.array([[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 60.0], [0, 0, 0, 1]]),
    )


ARMS = {"paper8": paper8_robot, "paper12": paper12_robot, "seven": seven_axis_robot}


# -- the chain ----------------------------------------------------------------------------
def _rx(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(np.shape(a) + (3, 3))
    R[..., 0, 0] = 1.0
    R[..., 1, 1], R[..., 1, 2] = c, -s
    R[..., 2, 1], R[..., 2, 2] = s, c
    return R


def _rz(t: np.ndarray) -> np.ndarray:
    c, s = np.cos(t), np.sin(t)
    R = np.zeros(np.shape(t) + (3, 3))
    R[..., 0, 0], R[..., 0, 1] = c, -s
    R[..., 1, 0], R[..., 1, 1] = s, c
    R[..., 2, 2] = 1.0
    return R


@dataclass
class Arm:
    """A true arm: MDH parameters (k,) (rad, mm) and the measured frame on the last link."""

    alpha: np.ndarray
    a: np.ndarray
    theta: np.ndarray
    d: np.ndarray
    tool_R: np.ndarray
    tool_p: np.ndarray

    def frames(self, q: np.ndarray, dq: np.ndarray, da: np.ndarray | None = None,
               dd: np.ndarray | None = None):
        """Rotations (n, k, 3, 3) and origins (n, k, 3) of every joint frame, and the
        measured frame (R (n, 3, 3), p (n, 3)), for angles ``q + dq`` (n, k) and length
        changes ``da``/``dd`` (n, k) mm, one link after the other:
        ``R_i = R_{i-1} Rx(alpha_i) Rz(theta_i)``, ``o_i = o_{i-1} + R_{i-1} Rx(alpha_i)
        (a_i, 0, 0) + R_i (0, 0, d_i)``."""
        n, k = q.shape
        da = np.zeros((n, k)) if da is None else da
        dd = np.zeros((n, k)) if dd is None else dd
        R = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        o = np.zeros((n, 3))
        Rs, os_ = np.empty((n, k, 3, 3)), np.empty((n, k, 3))
        for i in range(k):
            Ra = R @ _rx(np.full(n, self.alpha[i]))
            o = o + Ra[:, :, 0] * (self.a[i] + da[:, i])[:, None]
            R = Ra @ _rz(q[:, i] + dq[:, i] + self.theta[i])
            o = o + R[:, :, 2] * (self.d[i] + dd[:, i])[:, None]
            Rs[:, i], os_[:, i] = R, o
        return Rs, os_, R @ self.tool_R, o + np.einsum("nab,b->na", R, self.tool_p)


@dataclass
class Inertials:
    """Link masses (k,) kg, centres of mass (k, 3) mm in each joint's frame, payload centre
    (3,) mm in the measured frame."""

    mass_kg: np.ndarray
    com_mm: np.ndarray
    payload_com_mm: np.ndarray


def static_torques(arm: Arm, inert: Inertials, q, dq, load_kg) -> np.ndarray:
    """Gravity torque (n, k) N*m about every joint axis by the backward static recursion:
    from the flange to the base, the force ``f`` carried by joint i is the weight of
    everything beyond it, and its moment about ``o_i`` is the moment carried by joint i+1
    moved to ``o_i`` plus link i's own weight at its centre of mass."""
    Rs, os_, Rt, pt = arm.frames(q, dq)
    n, k = q.shape
    g = np.array([0.0, 0.0, -G_MPS2])
    f = load_kg[:, None] * g[None, :]  # N, the payload's weight
    pay = pt + np.einsum("nab,b->na", Rt, inert.payload_com_mm)
    moment = np.cross((pay - os_[:, -1]) / 1000.0, f)  # N*m about o_k
    tau = np.zeros((n, k))
    for i in range(k - 1, -1, -1):
        if i < k - 1:  # carry the moment of joint i+1 over to o_i
            moment = moment + np.cross((os_[:, i + 1] - os_[:, i]) / 1000.0, f)
        w = inert.mass_kg[i] * g
        c = os_[:, i] + np.einsum("nab,b->na", Rs[:, i], inert.com_mm[i])
        moment = moment + np.cross((c - os_[:, i]) / 1000.0, np.broadcast_to(w, (n, 3)))
        f = f + w
        tau[:, i] = np.einsum("na,na->n", moment, Rs[:, i, :, 2])
    return tau


def approach(q: np.ndarray, seq: np.ndarray) -> np.ndarray:
    """+1 / -1 / 0 per row and joint: the sign of the move from the configuration measured
    before (the first from the all-zero home pose)."""
    out = np.zeros_like(q)
    last = np.zeros(q.shape[1])
    for r in np.argsort(seq, kind="stable"):
        out[r] = np.sign(q[r] - last)
        last = q[r]
    return out


def warmup(t: np.ndarray, tau_fraction: float) -> np.ndarray:
    """``1 - exp(-t / tau)`` with ``tau`` a fraction of the session (t from its start)."""
    t = t - t.min()
    return 1.0 - np.exp(-t / (tau_fraction * max(t.max(), 1e-9)))


# -- the world -----------------------------------------------------------------------------
@dataclass
class Planted:
    """One generated case: the nominal robot and the measurements the lab sees, and the
    truth (planted kinds, joints, sizes)."""

    robot: Robot
    poses: PoseTable
    kind: str
    joints: dict = field(default_factory=dict)
    sigma_pos_mm: float = 0.02
    sigma_rot_rad: float = 5e-5
    signature_mm: dict = field(default_factory=dict)


def _true_arm(robot: Robot, rng) -> Arm:
    k = robot.k
    tilt, length = 2e-3, 0.5
    return Arm(alpha=robot.alpha_rad + rng.uniform(-tilt, tilt, k),
               a=robot.a_mm + rng.uniform(-length, length, k),
               theta=robot.theta_rad + rng.uniform(-5e-3, 5e-3, k),
               d=robot.d_mm + rng.uniform(-length, length, k),
               tool_R=np.asarray(robot.T_K_tool)[:3, :3].copy(),
               tool_p=np.asarray(robot.T_K_tool)[:3, 3].copy())


def _inertials(robot: Robot, rng) -> Inertials:
    """Masses falling off along the arm (25 % spread), centres scattered around each link."""
    k = robot.k
    mass = np.linspace(3.0, 0.6, k) * rng.uniform(0.75, 1.25, k)
    ends = np.zeros((k, 3))  # next joint origin in each joint's frame, from the nominal arm
    nominal = Arm(robot.alpha_rad, robot.a_mm, robot.theta_rad, robot.d_mm,
                  np.asarray(robot.T_K_tool)[:3, :3], np.asarray(robot.T_K_tool)[:3, 3])
    Rs, os_, _, pt = nominal.frames(np.zeros((1, k)), np.zeros((1, k)))
    nxt = np.concatenate([os_[0, 1:], pt], axis=0)
    for i in range(k):
        ends[i] = Rs[0, i].T @ (nxt[i] - os_[0, i])
    com = rng.uniform(0.3, 0.7, (k, 1)) * ends + rng.normal(0.0, 8.0, (k, 3))
    payload = np.array([rng.uniform(-15, 15), rng.uniform(-15, 15), 40.0])
    return Inertials(mass, com, payload)


def _smooth_elastic(robot: Robot, q: np.ndarray, rng) -> np.ndarray:
    """(n, k) rad: a second-degree polynomial of every normalised angle per joint (in the
    span of the paper's model, so the lab must not report it)."""
    k = robot.k
    x = 2.0 * (q - robot.min_rad) / (robot.max_rad - robot.min_rad) - 1.0
    c1, c2 = rng.uniform(-3e-4, 3e-4, (2, k, k))
    return x @ c1.T + (x**2) @ c2.T


class _Measure:
    """Measured positions of the arm for joint errors / length changes (the lab's view)."""

    def __init__(self, arm, q):
        self.arm, self.q = arm, q

    def position(self, dq, da=None, dd=None):
        return self.arm.frames(self.q, dq, da, dd)[3]

    def pose(self, dq, da=None, dd=None):
        _, _, R, p = self.arm.frames(self.q, dq, da, dd)
        return R, p


def _rms_change(meas: _Measure, base: dict, extra: dict) -> float:
    p0 = meas.position(**base)
    with_extra = {key: base.get(key, 0.0) + extra.get(key, 0.0) for key in set(base) | set(extra)}
    p1 = meas.position(**with_extra)
    return float(np.sqrt(np.mean(np.sum((p1 - p0) ** 2, axis=1))))


def planted_case(kind: str, arm_name: str = "paper8", seed: int = 0, n: int = 200,
                 signature_mm: float = 0.5, second_mm: float = 0.12, joint: int | None = None,
                 loads=(0.0, 1.0, 2.0), sigma_pos_mm: float = 0.02, sigma_rot_rad: float = 5e-5) -> Planted:
    """One planted data set: ``kind`` (see :data:`KINDS`) on arm ``arm_name`` (see
    :data:`ARMS`). ``signature_mm`` sizes the first planted effect, ``second_mm`` the
    second of a two-effect kind (and the single effect of load-friction and thermal);
    ``joint`` the joint of friction/drift or the link of thermal (random when None)."""
    if kind not in KINDS:
        raise ValueError(f"unknown kind {kind!r} (one of {KINDS})")
    robot = ARMS[arm_name]()
    k = robot.k
    rng = np.random.default_rng([seed, KINDS.index(kind), k])
    arm = _true_arm(robot, rng)
    inert = _inertials(robot, rng)
    q = rng.uniform(robot.min_rad, robot.max_rad, (n, k))
    seq = rng.permutation(n)
    t = 8.0 * seq.astype(float)
    load = np.asarray(loads, dtype=float)[np.arange(n) % len(loads)]
    base = {"dq": _smooth_elastic(robot, q, rng)}
    meas = _Measure(arm, q)
    joints, sig = {}, {}
    extra = {"dq": np.zeros((n, k))}
    lever = _levers(robot)
    if kind.startswith("gravity"):
        stiff = 1e6 * 10 ** rng.uniform(0.0, math.log10(4.0), k)  # N*m/rad, rescaled below
        unit_sag = static_torques(arm, inert, q, base["dq"], load) / stiff
        size = signature_mm / _rms_change(meas, base, {"dq": unit_sag})
        # the arm settles where the torque of its sagged shape balances the springs
        sag = static_torques(arm, inert, q, base["dq"] + size * unit_sag, load) / stiff * size
        extra["dq"] += sag
        joints["gravity"] = [j + 1 for j in range(k) if np.ptp(sag[:, j]) > 1e-9]
        sig["gravity"] = _rms_change(meas, base, {"dq": sag})
    if kind in ("load-friction", "gravity+load-friction"):
        loaded = [i + 1 for i in range(k) if lever[i] > 1.0 and _carries_torque(robot, i)]
        j = joint or int(rng.choice(loaded))
        tau = np.abs(static_torques(arm, inert, q, base["dq"], load)[:, j - 1])
        s = approach(q, seq)[:, j - 1]
        lag = -s * (0.3 * tau.mean() + tau)  # the load part is about three quarters
        one = np.zeros((n, k))
        one[:, j - 1] = lag
        one *= 1e-6 / np.abs(one).max()
        size = second_mm / _rms_change(meas, base, {"dq": one})
        extra["dq"] += size * one
        joints["load-friction"] = [j]
        sig["load-friction"] = second_mm
    if kind == "gravity+drift":
        j = joint or int(rng.choice([i + 1 for i in range(k) if lever[i] > 1.0]))
        one = np.zeros((n, k))
        one[:, j - 1] = warmup(t, rng.uniform(0.25, 0.6))
        size = second_mm / _rms_change(meas, base, {"dq": one})
        extra["dq"] += size * one
        joints["drift"] = [j]
        sig["drift"] = second_mm
    if kind == "thermal":
        long_links = [i + 1 for i in range(k) if max(abs(robot.a_mm[i]), abs(robot.d_mm[i])) > 50.0]
        j = joint or int(rng.choice(long_links))
        grow = warmup(t, rng.uniform(0.25, 0.6))
        use_a = abs(robot.a_mm[j - 1]) >= abs(robot.d_mm[j - 1])
        change = np.zeros((n, k))
        change[:, j - 1] = grow * (arm.a[j - 1] if use_a else arm.d[j - 1])
        key = "da" if use_a else "dd"
        size = second_mm / _rms_change(meas, base, {key: change})
        extra[key] = size * change
        joints["thermal"] = [j]
        sig["thermal"] = second_mm
    total = {key: base.get(key, 0.0) + extra.get(key, 0.0) for key in set(base) | set(extra)}
    R, p = meas.pose(**total)
    noise_R = Rotation.from_rotvec(rng.normal(0.0, sigma_rot_rad, (n, 3))).as_matrix()
    p_meas = p + np.einsum("nab,nb->na", R, rng.normal(0.0, sigma_pos_mm, (n, 3)))
    T = np.zeros((n, 4, 4))
    T[:, :3, :3] = R @ noise_R
    T[:, :3, 3] = p_meas
    T[:, 3, 3] = 1.0
    poses = PoseTable(config=[f"c{i:04d}" for i in range(n)], seq=seq, q_rad=q, load_kg=load, time_s=t,
                      T_0_K=T)
    return Planted(robot, poses, kind, joints, sigma_pos_mm, sigma_rot_rad, sig)


def _levers(robot: Robot) -> np.ndarray:
    """(k,) mm: how far the measured frame can be from each joint's axis (zero for none)."""
    arm = Arm(robot.alpha_rad, robot.a_mm, robot.theta_rad, robot.d_mm,
              np.asarray(robot.T_K_tool)[:3, :3], np.asarray(robot.T_K_tool)[:3, 3])
    q = np.random.default_rng(1).uniform(robot.min_rad, robot.max_rad, (64, robot.k))
    Rs, os_, _, pt = arm.frames(q, np.zeros_like(q))
    rel = pt[:, None, :] - os_
    along = np.einsum("nkc,nkc->nk", rel, Rs[:, :, :, 2])
    return np.max(np.linalg.norm(rel - along[..., None] * Rs[:, :, :, 2], axis=2), axis=0)


def _carries_torque(robot: Robot, i: int) -> bool:
    """Whether joint i (0-based) ever has a non-vertical axis (so gravity loads it)."""
    arm = Arm(robot.alpha_rad, robot.a_mm, robot.theta_rad, robot.d_mm, np.eye(3), np.zeros(3))
    q = np.random.default_rng(2).uniform(robot.min_rad, robot.max_rad, (64, robot.k))
    z = arm.frames(q, np.zeros_like(q))[0][:, i, :, 2]
    return bool(np.max(np.hypot(z[:, 0], z[:, 1])) > 1e-6)
