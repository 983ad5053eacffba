"""Planted effects: physics the simulator can hide in a data set to test the model lab.

Each class is a :class:`~synthetic_images.truth.HiddenEffect`, written independently of
``calib.effects`` (other formulas, other code paths, physically motivated): backlash is a
play operator run along the measurement order, friction a capstan law with cable routing,
compliance the gravity torque of a link-mass model with its own masses, camera scale a
depth error in the camera frame, hand-eye and marker errors wrong transforms in the
measurement chain. Two effects are *not* in the library (``kink``, ``hysteresis``): the
lab must localise them to a joint and a variable instead of naming a wrong effect.

:func:`planted_dataset` builds a complete synthetic data set (robot, pose table, truth)
with one planted effect, the way the tests and benchmarks use it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from calib.robot.nominal import Robot, paper8_robot, paper12_robot
from calib.tables.posetable import PoseTable
from calib.utils import se3
from synthetic_images.truth import HiddenEffect, SimContext, random_truth, register_hidden

__all__ = [
    "LIBRARY_PLANTS",
    "NON_LIBRARY_PLANTS",
    "PlantedDataset",
    "planted_dataset",
    "default_camera_T_c_0",
]

G = 9.81


def _seq_order(ctx: SimContext) -> np.ndarray:
    return np.argsort(ctx.seq, kind="stable")


def _previous_q(ctx: SimContext) -> np.ndarray:
    """Angles (n, k) of the configuration visited before each row (home pose first)."""
    order = _seq_order(ctx)
    prev = np.zeros_like(ctx.q_rad)
    last = np.zeros(ctx.q_rad.shape[1])
    for r in order:
        prev[r] = last
        last = ctx.q_rad[r]
    return prev


def _only(n: int, k: int, joint: int, values: np.ndarray) -> np.ndarray:
    out = np.zeros((n, k))
    out[:, joint - 1] = values
    return out


# -- joint-side effects in the library ------------------------------------------------------
@register_hidden
@dataclass
class PlantedHarmonic(HiddenEffect):
    """Gear transmission error: ``A sin(h q + phase)`` on one joint (h cycles/revolution)."""

    joints: int = 3
    harmonic: float = 3.0
    amplitude_rad: float = 3e-4
    phase_rad: float = 0.7
    name = "harmonic"
    description = "periodic gear error in the joint's own angle"

    def joint_offsets(self, ctx):
        q = ctx.q_rad[:, self.joints - 1]
        z = self.amplitude_rad * np.exp(1j * (self.harmonic * q + self.phase_rad))
        return _only(*ctx.q_rad.shape, self.joints, z.imag)


@register_hidden
@dataclass
class PlantedBacklash(HiddenEffect):
    """A play (dead band) of width ``deadband_rad``: the output angle only follows the
    command once the command has moved through the band (play operator along ``seq``)."""

    joints: int = 4
    deadband_rad: float = 6e-4
    name = "backlash"
    description = "dead band in the drive: the joint lags by half the band behind each move"

    def joint_offsets(self, ctx):
        q = ctx.q_rad[:, self.joints - 1]
        out = np.zeros_like(q)
        y = 0.0  # output angle, starting at home with no preload
        h = 0.5 * self.deadband_rad
        for r in _seq_order(ctx):
            y = min(max(y, q[r] - h), q[r] + h)
            out[r] = y - q[r]
        return _only(*ctx.q_rad.shape, self.joints, out)


@register_hidden
@dataclass
class PlantedFriction(HiddenEffect):
    """Capstan cable friction: a drive cable pre-tensioned to ``t_pre`` runs over a pulley
    at every proximal joint (wrap ``routing_rad + |q_i|`` each); the friction torque it
    must overcome is ``t_pre (exp(mu * total wrap) - 1)`` and the joint lags by that over
    the cable stiffness, against the direction of motion."""

    joints: int = 5
    mu: float = 0.25
    routing_rad: float = 0.2
    lag_per_unit_rad: float = 1.5e-4
    name = "friction"
    description = "cable friction growing with the wrap around the proximal joints"

    def joint_offsets(self, ctx):
        n, k = ctx.q_rad.shape
        lag = np.zeros(n)
        for r in range(n):
            wrap = sum(self.routing_rad + abs(ctx.q_rad[r, i]) for i in range(self.joints - 1))
            lag[r] = -ctx.direction[r, self.joints - 1] * self.lag_per_unit_rad * (
                math.exp(self.mu * wrap) - 1.0)
        return _only(n, k, self.joints, lag)


@register_hidden
@dataclass
class PlantedCoupling(HiddenEffect):
    """Hinge flexibility coupled with the perpendicular joint: joint ``joints``'s error goes
    with ``sin(q_joints) sin(q_other)`` (raw angles, not the normalised ones)."""

    joints: int = 3
    other: int = 4
    amplitude_rad: float = 8e-4
    name = "coupling"
    description = "error proportional to the product of two neighbouring joints' angles"

    def joint_offsets(self, ctx):
        v = self.amplitude_rad * np.sin(ctx.q_rad[:, self.joints - 1]) * np.sin(ctx.q_rad[:, self.other - 1])
        return _only(*ctx.q_rad.shape, self.joints, v)


def _link_masses(k: int) -> np.ndarray:
    """Masses (kg) that fall off along the arm (motors near the base are heavier)."""
    return np.linspace(2.4, 0.6, k)


@register_hidden
@dataclass
class PlantedCompliance(HiddenEffect):
    """Torsional spring of stiffness ``stiffness_Nm_per_rad`` in one joint, loaded by the
    gravity torque of the links beyond it (masses falling off along the arm, centres at
    40 % of each link) and of the payload at the flange."""

    joints: int = 2
    stiffness_Nm_per_rad: float = 2.0e4
    centre: float = 0.4
    name = "compliance"
    description = "joint deflection under the gravity torque of a link-mass model"

    def joint_offsets(self, ctx):
        r = ctx.robot
        n, k = ctx.q_rad.shape
        masses = _link_masses(k)
        out = np.zeros(n)
        g = np.array([0.0, 0.0, -G])
        for c in range(n):
            # nominal frames by explicit elementary motions
            T = np.eye(4)
            origins, axes = [], []
            for i in range(k):
                T = T @ se3.make_T(se3.rot_x(r.alpha_rad[i]), [r.a_mm[i], 0.0, 0.0])
                T = T @ se3.make_T(se3.rot_z(ctx.q_rad[c, i] + r.theta_rad[i]), [0.0, 0.0, r.d_mm[i]])
                origins.append(T[:3, 3].copy())
                axes.append(T[:3, 2].copy())
            flange = (T @ r.T_K_tool)[:3, 3]
            ends = origins[1:] + [flange]
            j = self.joints - 1
            tau = 0.0
            for i in range(j, k):
                centre = origins[i] + self.centre * (ends[i] - origins[i])
                tau += np.dot(axes[j], np.cross((centre - origins[j]) / 1000.0, masses[i] * g))
            tau += np.dot(axes[j], np.cross((flange - origins[j]) / 1000.0, ctx.load_kg[c] * g))
            out[c] = tau / self.stiffness_Nm_per_rad
        return _only(n, k, self.joints, out)


def _nominal_origins_axes(robot, q: np.ndarray):
    """Origins and z axes (n, k, 3) of the nominal joint frames at angles ``q`` (n, k) rad,
    and the measured frame's origins (n, 3), by explicit elementary motions (base frame,
    mm)."""
    n, k = q.shape
    T = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    origins, axes = np.empty((n, k, 3)), np.empty((n, k, 3))
    for i in range(k):
        T = T @ se3.make_T(se3.rot_x(robot.alpha_rad[i]), [robot.a_mm[i], 0.0, 0.0])
        T = T @ se3.make_T(se3.rot_z(q[:, i] + robot.theta_rad[i]),
                           np.tile([0.0, 0.0, robot.d_mm[i]], (n, 1)))
        origins[:, i], axes[:, i] = T[:, :3, 3], T[:, :3, 2]
    return origins, axes, (T @ robot.T_K_tool)[:, :3, 3]


@register_hidden
@dataclass
class PlantedGravity(HiddenEffect):
    """Gravity compliance of every joint: joint j (a torsional spring of stiffness
    ``stiffness_Nm_per_rad[j]``; 0 = rigid) gives way by its gravity torque over that
    stiffness. The torque is the weight of every link beyond joint j (masses
    ``link_kg``, centres at fraction ``centre`` of each link, the last link ending at the
    measured frame) and of the payload at the measured frame, times its lever arm about
    joint j's axis (nominal kinematics). A vertical axis sees no torque."""

    stiffness_Nm_per_rad: tuple = (0.0, 1.6e4, 2.0e4, 1.2e4, 1.5e4, 8.0e3, 1.0e4, 6.0e3)
    link_kg: tuple = (2.4, 2.1, 1.9, 1.6, 1.4, 1.1, 0.9, 0.6)
    centre: float = 0.45
    name = "gravity"
    description = "every joint deflects under the gravity torque of the links and payload"

    def joint_offsets(self, ctx):
        n, k = ctx.q_rad.shape
        stiff = np.broadcast_to(np.asarray(self.stiffness_Nm_per_rad, float), (k,))
        masses = np.broadcast_to(np.asarray(self.link_kg, float), (k,))
        weight = np.array([0.0, 0.0, -G])  # N per kg
        origins, axes, flange = _nominal_origins_axes(ctx.robot, ctx.q_rad)
        ends = np.concatenate([origins[:, 1:], flange[:, None]], axis=1)
        centres = origins + self.centre * (ends - origins)
        out = np.zeros((n, k))
        for j in np.flatnonzero(stiff > 0):
            tau = np.zeros(n)  # N m about joint j's axis
            for i in range(j, k):
                moment = np.cross((centres[:, i] - origins[:, j]) / 1000.0, masses[i] * weight)
                tau += np.einsum("nc,nc->n", axes[:, j], moment)
            moment = np.cross((flange - origins[:, j]) / 1000.0,
                              ctx.load_kg[:, None] * weight[None, :])
            tau += np.einsum("nc,nc->n", axes[:, j], moment)
            out[:, j] = tau / stiff[j]
        return out


@register_hidden
@dataclass
class PlantedPayload(HiddenEffect):
    """Load-dependent elasticity of one joint: ``load * sum_j a_j cos(q_j - psi_j)``, a
    sag per kilogram that depends smoothly on every joint angle."""

    joints: int = 2
    per_kg_rad: float = 2e-4
    seed: int = 0
    name = "payload"
    description = "elastic error of a joint growing with the payload mass"

    def joint_offsets(self, ctx):
        n, k = ctx.q_rad.shape
        rng = np.random.default_rng(self.seed)
        a = rng.uniform(-1, 1, k) * self.per_kg_rad
        psi = rng.uniform(-np.pi, np.pi, k)
        v = ctx.load_kg * np.sum(a * np.cos(ctx.q_rad - psi), axis=1)
        return _only(n, k, self.joints, v)


@register_hidden
@dataclass
class PlantedDrift(HiddenEffect):
    """Thermal warm-up of one joint's zero: ``A (1 - exp(-t / tau))`` over the session."""

    joints: int = 6
    amplitude_rad: float = 6e-4
    tau_fraction: float = 0.35
    name = "drift"
    description = "joint zero creeping as the motor warms up"

    def joint_offsets(self, ctx):
        t = ctx.time_s if ctx.time_s is not None else ctx.seq.astype(float)
        t = t - t.min()
        tau = max(self.tau_fraction * t.max(), 1e-9)
        return _only(*ctx.q_rad.shape, self.joints, self.amplitude_rad * -np.expm1(-t / tau))


# -- measurement side -------------------------------------------------------------------------
def default_camera_T_c_0(eye=(760.0, 0.0, 240.0), target=(300.0, 0.0, 0.0)) -> np.ndarray:
    """Pose of the base in the camera frame (OpenCV axes) for a camera at ``eye`` looking
    at ``target`` (the layout of ``world.default_world``)."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return se3.inv(se3.make_T(np.column_stack([x, y, z]), eye))


@register_hidden
@dataclass
class PlantedCameraScale(HiddenEffect):
    """The camera reads depth (its z) ``1 + scale`` times too long; x, y and orientation
    are unaffected."""

    scale: float = 1.5e-3
    T_c_0: tuple = tuple(map(tuple, default_camera_T_c_0()))
    name = "camera-scale"
    description = "depth scale error of the camera along its optical axis"

    def map_measured(self, ctx, T_0_K):
        T_c_0 = np.asarray(self.T_c_0)
        T_c_K = T_c_0 @ T_0_K
        T_c_K[:, 2, 3] *= 1.0 + self.scale
        return se3.inv(T_c_0) @ T_c_K


@register_hidden
@dataclass
class PlantedHandEye(HiddenEffect):
    """The hand-eye result the user has is off: ``^cT_0 (est) = exp(error, camera frame)
    ^cT_0``, and the pose table is computed with it."""

    error_mm: tuple = (0.25, -0.3, 0.2)
    error_rad: tuple = (4e-4, -3e-4, 5e-4)
    T_c_0: tuple = tuple(map(tuple, default_camera_T_c_0()))
    name = "handeye"
    description = "residual error of the camera-to-base transform"

    def map_measured(self, ctx, T_0_K):
        T_c_0 = np.asarray(self.T_c_0)
        T_c_0_est = se3.make_T(se3.exp_so3(np.asarray(self.error_rad)), self.error_mm) @ T_c_0
        T_c_K = T_c_0 @ T_0_K  # what the camera sees
        return se3.inv(T_c_0_est) @ T_c_K


@register_hidden
@dataclass
class PlantedMarker(HiddenEffect):
    """The marker-on-flange transform used to compute the table is off by a small rigid
    motion of the marker frame."""

    error_mm: tuple = (0.3, -0.25, 0.2)
    error_rad: tuple = (-5e-4, 4e-4, 3e-4)
    name = "marker"
    description = "residual error of the marker-on-flange transform"

    def map_measured(self, ctx, T_0_K):
        T_K_m1 = se3.make_T(se3.rot_x(-np.pi / 2), [30.0, 25.0, 0.0])
        T_K_m1_est = T_K_m1 @ se3.make_T(se3.exp_so3(np.asarray(self.error_rad)), self.error_mm)
        return T_0_K @ T_K_m1 @ se3.inv(T_K_m1_est)


# -- not in the library -----------------------------------------------------------------------
@register_hidden
@dataclass
class PlantedKink(HiddenEffect):
    """A cable that starts to slip over a pulley edge beyond ``q_kink_rad``: the joint's
    error grows linearly with the angle past that point and is zero before it."""

    joints: int = 5
    q_kink_rad: float = 0.25
    slope: float = 1.2e-3
    name = "kink"
    description = "position-dependent kink in one joint (not in the library)"

    def joint_offsets(self, ctx):
        q = ctx.q_rad[:, self.joints - 1]
        return _only(*ctx.q_rad.shape, self.joints, self.slope * np.maximum(q - self.q_kink_rad, 0.0))


@register_hidden
@dataclass
class PlantedHysteresis(HiddenEffect):
    """Viscoelastic creep: the joint lags by a fixed fraction of its last move, i.e. its
    error depends on the previous configuration's angle (not in the library)."""

    joints: int = 4
    fraction: float = 6e-4
    name = "hysteresis"
    description = "lag proportional to the previous move of one joint (not in the library)"

    def joint_offsets(self, ctx):
        prev = _previous_q(ctx)[:, self.joints - 1]
        q = ctx.q_rad[:, self.joints - 1]
        return _only(*ctx.q_rad.shape, self.joints, self.fraction * (prev - q))


#: planted effect name -> class (the library effects) and the effects outside the library
LIBRARY_PLANTS = {c.name: c for c in (PlantedHarmonic, PlantedBacklash, PlantedFriction, PlantedCoupling,
                                      PlantedCompliance, PlantedPayload, PlantedDrift,
                                      PlantedCameraScale, PlantedHandEye, PlantedMarker)}
NON_LIBRARY_PLANTS = {c.name: c for c in (PlantedKink, PlantedHysteresis)}
MEASUREMENT_SIDE = ("camera-scale", "handeye", "marker")


@dataclass
class PlantedDataset:
    """A synthetic data set with one planted effect.

    robot : nominal robot; poses : PoseTable with measured poses (noise added);
    truth : TrueRobot (with the hidden effect); effect : planted effect name (or "none");
    joints : 1-based joints it acts on ([] for measurement-side effects and clean data);
    variable : for the effects outside the library, the variable its structure follows;
    sigma_pos_mm, sigma_rot_rad : the noise used; T_c_0 : the camera pose used.
    """

    robot: Robot
    poses: PoseTable
    truth: object
    effect: str
    joints: list
    variable: str
    sigma_pos_mm: float
    sigma_rot_rad: float
    T_c_0: np.ndarray


def planted_dataset(effect: str = "none", k: int = 8, joints: int | None = None, n: int = 200,
                    seed: int = 0, sigma_pos_mm: float = 0.02, sigma_rot_rad: float = 5e-5,
                    loads=(0.0, 1.0, 2.0), strength: float = 1.0, signature_mm: float | None = None,
                    **options) -> PlantedDataset:
    """A data set on the paper's 8- or 12-joint arm with Table-3-sized random errors, ``n``
    random configurations in random order (``time_s`` 8 s apart, payloads cycling through
    ``loads``), one planted ``effect`` (a name of :data:`LIBRARY_PLANTS`,
    :data:`NON_LIBRARY_PLANTS`, or ``"none"`` for clean data) on joint ``joints`` (the
    option name of the model's effects and of ``--hidden``; a random suitable joint when
    None), its size scaled by ``strength`` -- or, with
    ``signature_mm``, scaled so that the RMS change it makes to the measured poses is
    ``signature_mm`` (rotations counted as mm at the noise ratio ``sigma_pos_mm /
    sigma_rot_rad``, before any model absorbs part of it) -- and Gaussian noise.
    ``options`` go to the planted effect's constructor.
    """
    robot = {8: paper8_robot, 12: paper12_robot}[k]()
    rng = np.random.default_rng(seed)
    q = robot.random_configurations(n, rng)
    seq = rng.permutation(n)
    table = PoseTable(config=[f"c{i:04d}" for i in range(n)], seq=seq, q_rad=q,
                      load_kg=np.asarray(loads, float)[np.arange(n) % len(loads)],
                      time_s=8.0 * seq.astype(float))
    T_c_0 = default_camera_T_c_0()
    hidden, acts_on, variable = [], [], ""
    if effect != "none":
        cls = {**LIBRARY_PLANTS, **NON_LIBRARY_PLANTS}[effect]
        opts = dict(options)
        if effect not in MEASUREMENT_SIDE:
            lo = 3 if effect == "friction" else (2 if effect in ("compliance", "payload") else 1)
            j = joints if joints is not None else int(rng.integers(lo, k + 1))
            opts["joints"] = j
            acts_on = [j]
            if effect == "coupling":
                other = opts.get("other", j + 1 if j < k else j - 1)
                opts["other"] = other
                acts_on = sorted([j, other])
            if effect == "payload":
                opts.setdefault("seed", seed)
        if effect in ("camera-scale", "handeye"):
            opts.setdefault("T_c_0", tuple(map(tuple, T_c_0)))
        h = cls(**opts)
        _scale(h, strength)
        hidden.append(h)
        if effect in NON_LIBRARY_PLANTS and acts_on:
            variable = {"kink": "q", "hysteresis": "dq"}[effect] + str(acts_on[0])
    truth = random_truth(robot, rng, hidden=hidden)
    if hidden:
        ratio = sigma_pos_mm / sigma_rot_rad if sigma_rot_rad > 0 else 400.0
        sig = pose_signature_mm(truth, table, ratio)
        if not sig > 1e-9:
            raise ValueError(f"planted {effect} on joint(s) {acts_on} does not change the measured poses "
                             "(no lever arm or no gravity torque there)")
        if signature_mm is not None:
            _scale(hidden[0], signature_mm / sig)
    poses = truth.pose_table(table, sigma_pos_mm, sigma_rot_rad, rng)
    return PlantedDataset(robot, poses, truth, effect, acts_on, variable, sigma_pos_mm, sigma_rot_rad, T_c_0)


def pose_signature_mm(truth, table, mm_per_rad: float = 400.0) -> float:
    """RMS change of the measured poses that the truth's hidden effects make: the
    position change (mm) and the rotation change counted as ``mm_per_rad`` mm per rad."""
    with_h = truth.measured_poses(table)
    without = replace(truth, hidden=[]).measured_poses(table)  # a copy: truth is not touched
    d = se3.pose_error(without, with_h)
    d[:, 3:] *= mm_per_rad
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


_SIZE_FIELDS = ("amplitude_rad", "deadband_rad", "lag_per_unit_rad", "per_kg_rad", "scale", "slope",
                "fraction")


def _scale(h, strength: float) -> None:
    if strength == 1.0:
        return
    for f in _SIZE_FIELDS:
        if hasattr(h, f):
            setattr(h, f, getattr(h, f) * strength)
    if hasattr(h, "stiffness_Nm_per_rad"):
        h.stiffness_Nm_per_rad /= strength
    for f in ("error_mm", "error_rad"):
        if hasattr(h, f):
            setattr(h, f, tuple(strength * v for v in getattr(h, f)))
