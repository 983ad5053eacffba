"""Gravity: every joint gives way under the gravity torque of the links beyond it and the payload.

The torque about joint j is the static sum over the links it carries, ``tau_j = z_j .
sum_{i >= j} (c_i - o_j) x m_i g`` plus the payload's, and it is *linear in the link
inertials*: in each link's mass ``m_i`` and first moment ``h_i = m_i r_i`` (``r_i`` the
centre of mass in joint i's MDH frame). :func:`gravity_regressor` returns the derivatives
of every joint's torque by those inertials, so the same numbers give the torques
(:func:`regressor_torques`) and, in the model lab, the columns with which the inertials are
estimated from the residual (:meth:`Gravity.shape_columns`).

The torques are computed on the *nominal* kinematics (the robot description and the
commanded angles), not on the currently identified geometry: the effect stays linear in its
parameters with columns that depend on nothing else (an exact Jacobian, and the score tests
of the model lab need no refit), and the difference is the product of two small errors (a
geometry error of 1 mm on a 300 mm lever changes a torque by 0.3 %).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from calib.effects.base import ONE_SIDED_Z95, Effect, Param, ShapeStep
from calib.effects.registry import register_effect
from calib.effects.support import as_tuple, joint_label, joint_list, joints_value, theta_offsets, unit
from calib.robot.kinematics import frames_of

G_MPS2 = 9.80665
#: mass of every link (kg) when neither the robot nor the options give one
DEFAULT_LINK_KG = 1.0
#: joints whose torque varies by less than this (N*m or N) over the joint ranges see none
NO_TORQUE = 1e-9
#: a link mass from the robot description (URDF) lies within this factor of its value:
#: log-normal prior with 1-sigma ln(factor) / 2, and hard bounds at the factor
URDF_MASS_FACTOR = 2.0
#: the same without a description, around :data:`DEFAULT_LINK_KG`
FREE_MASS_FACTOR = 10.0
#: a centre of mass lies within its link's extent plus this margin (mm): the ball around the
#: link's middle (half-way to the next joint) reaching both of its ends and the
#: description's centre, plus the margin; Gaussian prior of 1-sigma half that radius
COM_MARGIN_MM = 100.0
#: the payload's centre of mass lies within this distance of the measured frame (mm);
#: Gaussian prior of 1-sigma half of it
PAYLOAD_RADIUS_MM = 200.0


def prismatic_joints(robot) -> np.ndarray:
    """Boolean (k,): which joints are prismatic."""
    return np.asarray(robot.prismatic, dtype=bool)


def link_vectors_mm(robot) -> np.ndarray:
    """(k, 3) mm: for each link i (the body joint i moves), the origin of the next joint's
    frame in joint i's frame (for the last link: the measured frame's origin). Constant
    along the link; the default centres of mass lie on it."""
    F = frames_of(robot, np.zeros((1, robot.k)))[0]  # (k+1, 4, 4)
    ends = np.concatenate([F[2:, :3, 3], (F[-1] @ robot.T_K_tool)[None, :3, 3]])
    R, o = F[1:, :3, :3], F[1:, :3, 3]
    return np.einsum("kca,kc->ka", R, ends - o)


@dataclass(frozen=True)
class GravityRegressor:
    """Gravity torques of every joint, linear in the inertials (nominal kinematics).

    d_mass (n, k, k): ``d tau_j / d m_i`` at ``[:, j, i]`` (N*m/kg; N/kg for a prismatic
    joint j), zero for links i before j; d_moment (n, k, k, 3): ``d tau_j / d h_i``
    (N*m / (kg*mm); zero for prismatic j); payload (n, k): the torque of ``load_kg`` at the
    measured frame's origin; d_payload_com (n, k, 3): its change per mm of the payload's
    centre of mass in the measured frame.
    """

    d_mass: np.ndarray
    d_moment: np.ndarray
    payload: np.ndarray
    d_payload_com: np.ndarray


def gravity_regressor(robot, q_rad, load_kg, gravity=(0.0, 0.0, -1.0)) -> GravityRegressor:
    """:class:`GravityRegressor` of ``robot`` at commands ``q_rad`` (n, k) with payloads
    ``load_kg`` (n,), gravity along ``gravity`` (base frame).

    With ``w_j = g x z_j`` (base frame), the torque of a force ``m g`` at ``p`` about joint
    j's axis through ``o_j`` is ``z_j . ((p - o_j) x m g) = m (p - o_j) . w_j``; link i's
    centre is ``o_i + R_i r_i``, so ``d tau_j / d m_i = (o_i - o_j) . w_j`` and
    ``d tau_j / d h_i = R_i^T w_j``. A prismatic joint j bears the force ``z_j . g`` per kg
    of everything it carries.
    """
    q = np.atleast_2d(np.asarray(q_rad, dtype=float))
    n, k = q.shape
    load = np.broadcast_to(np.asarray(load_kg, dtype=float), (n,))
    F = frames_of(robot, q)  # (n, k+1, 4, 4)
    T_tool = F[:, -1] @ robot.T_K_tool
    R, o, z = F[:, 1:, :3, :3], F[:, 1:, :3, 3], F[:, 1:, :3, 2]
    g = G_MPS2 * unit(gravity, "gravity")
    w = np.cross(g, z) / 1000.0  # (n, k, 3): N*m per kg per mm of lever
    distal = np.triu(np.ones((k, k)))  # [j, i] = 1 for i >= j
    ow = np.einsum("nic,njc->nji", o, w)  # o_i . w_j
    d_mass = (ow - np.einsum("njc,njc->nj", o, w)[:, :, None]) * distal
    d_moment = np.einsum("nica,njc->njia", R, w) * distal[None, :, :, None]
    tool = T_tool[:, :3, 3]
    payload = load[:, None] * np.einsum("njc,njc->nj", tool[:, None, :] - o, w)
    d_payload_com = load[:, None, None] * np.einsum("nca,njc->nja", T_tool[:, :3, :3], w)
    pris = prismatic_joints(robot)
    if pris.any():
        zg = np.einsum("njc,c->nj", z, g)  # N per kg along the axis
        d_mass[:, pris] = (zg[:, :, None] * distal[None])[:, pris]
        d_moment[:, pris] = 0.0
        payload[:, pris] = (load[:, None] * zg)[:, pris]
        d_payload_com[:, pris] = 0.0
    return GravityRegressor(d_mass, d_moment, payload, d_payload_com)


def static_torques(robot, q_rad, load_kg, mass_kg, com_mm, payload_com_mm=(0.0, 0.0, 0.0),
                   gravity=(0.0, 0.0, -1.0)) -> np.ndarray:
    """Gravity torques (n, k) N*m (N for prismatic joints) of links with masses ``mass_kg``
    (k,) at centres ``com_mm`` (k, 3, each in its joint's frame) and of the payload
    ``load_kg`` (n,) with its centre at ``payload_com_mm`` (measured frame), on the nominal
    kinematics at ``q_rad`` (n, k): the same sums as :func:`gravity_regressor`, gathered
    from the flange inwards (first moment and mass of everything beyond each joint), at a
    fraction of its cost."""
    q = np.atleast_2d(np.asarray(q_rad, dtype=float))
    n, k = q.shape
    load = np.broadcast_to(np.asarray(load_kg, dtype=float), (n,))
    m = np.asarray(mass_kg, dtype=float)
    F = frames_of(robot, q)
    T_tool = F[:, -1] @ robot.T_K_tool
    R, o, z = F[:, 1:, :3, :3], F[:, 1:, :3, 3], F[:, 1:, :3, 2]
    g = G_MPS2 * unit(gravity, "gravity")
    w = np.cross(g, z) / 1000.0
    first = m[None, :, None] * o + np.einsum("nkca,ka->nkc", R, m[:, None] * np.asarray(com_mm, float))
    beyond = np.cumsum(first[:, ::-1], axis=1)[:, ::-1]  # first moment of links i >= j (kg*mm)
    mass_beyond = np.cumsum(m[::-1])[::-1]
    pay = T_tool[:, :3, 3] + T_tool[:, :3, :3] @ np.asarray(payload_com_mm, dtype=float)
    tau = np.einsum("njc,njc->nj", beyond - mass_beyond[None, :, None] * o
                    + load[:, None, None] * (pay[:, None, :] - o), w)
    pris = prismatic_joints(robot)
    if pris.any():
        force = (mass_beyond[None, :] + load[:, None]) * np.einsum("njc,c->nj", z, g)
        tau[:, pris] = force[:, pris]
    return tau


def regressor_torques(reg: GravityRegressor, mass_kg, com_mm, payload_com_mm=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Gravity torques (n, k) N*m (N for prismatic joints) of links with masses ``mass_kg``
    (k,) at centres ``com_mm`` (k, 3, each in its joint's frame) and the payload with its
    centre at ``payload_com_mm`` (measured frame)."""
    m = np.asarray(mass_kg, dtype=float)
    h = m[:, None] * np.asarray(com_mm, dtype=float)
    return (np.einsum("nji,i->nj", reg.d_mass, m) + np.einsum("njia,ia->nj", reg.d_moment, h)
            + reg.payload + np.einsum("nja,a->nj", reg.d_payload_com, np.asarray(payload_com_mm, float)))


@dataclass(frozen=True)
class InertialPrior:
    """The prior of the link inertials of a gravity-driven term (MAP estimates, bounds).

    mass_kg (k,): prior masses (the description's, else :data:`DEFAULT_LINK_KG`);
    log_sigma (k,): 1-sigma of ``ln m``; mass_lo / mass_hi (k,) kg: hard bounds;
    com_mm (k, 3): prior centres (joint frames); middle_mm (k, 3) and radius_mm (k,): the
    ball the centre must stay in; com_sigma_mm (k,): 1-sigma per component;
    payload_sigma_mm / payload_radius_mm: the same for the payload's centre (measured frame,
    around its origin). ``from_urdf``: whether the masses came from the description."""

    mass_kg: np.ndarray
    log_sigma: np.ndarray
    mass_lo: np.ndarray
    mass_hi: np.ndarray
    com_mm: np.ndarray
    middle_mm: np.ndarray
    radius_mm: np.ndarray
    com_sigma_mm: np.ndarray
    payload_sigma_mm: float
    payload_radius_mm: float
    from_urdf: bool

    def project(self, m, com, pay) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Masses (k,) kg, centres (k, 3) mm and payload centre (3,) mm moved into the bounds."""
        m = np.clip(m, self.mass_lo, self.mass_hi)
        rel = np.asarray(com, float) - self.middle_mm
        dist = np.linalg.norm(rel, axis=1)
        shrink = np.minimum(1.0, self.radius_mm / np.maximum(dist, 1e-12))
        pay = np.asarray(pay, float)
        pay = pay * min(1.0, self.payload_radius_mm / max(float(np.linalg.norm(pay)), 1e-12))
        return m, self.middle_mm + rel * shrink[:, None], pay

    def inside(self, m, com, pay=(0.0, 0.0, 0.0), tol: float = 1e-6) -> bool:
        """Whether masses, centres and payload centre are within the bounds."""
        m2, c2, p2 = self.project(m, com, pay)
        return bool(np.allclose(m2, m, rtol=tol, atol=0) and np.allclose(c2, com, atol=1e-3)
                    and np.allclose(p2, pay, atol=1e-3))

    def rows(self, m, com, pay) -> tuple[np.ndarray, np.ndarray]:
        """Linearised prior residuals as least-squares rows ``P x ~= t`` in the parameters of
        :class:`InertialStep` (``x``: mass, first-moment and payload-centre changes), in
        units of their sigmas: ``(ln m - ln m0) / s``, ``(c - c0) / s_c`` (``c = h / m``,
        ``dc = (dh - c dm) / m``), ``pay / s_p``."""
        m, com, pay = np.asarray(m, float), np.asarray(com, float), np.asarray(pay, float)
        k = m.size
        P = np.zeros((4 * k + 3, 4 * k + 3))
        t = np.zeros(4 * k + 3)
        idx = np.arange(k)
        P[idx, idx] = 1.0 / (m * self.log_sigma)
        t[:k] = -(np.log(m) - np.log(self.mass_kg)) / self.log_sigma
        for a in range(3):
            r = k + 3 * idx + a
            P[r, k + 3 * idx + a] = 1.0 / (m * self.com_sigma_mm)
            P[r, idx] = -com[:, a] / (m * self.com_sigma_mm)
            t[r] = -(com[:, a] - self.com_mm[:, a]) / self.com_sigma_mm
        r = 4 * k + np.arange(3)
        P[r, r] = 1.0 / self.payload_sigma_mm
        t[r] = -pay / self.payload_sigma_mm
        return P, t

    def sigmas(self, cov: np.ndarray, m, com) -> tuple[np.ndarray, np.ndarray]:
        """1-sigma of the masses (k,) kg and centres (k, 3) mm from the covariance ``cov``
        (4k+3 square) of the :class:`InertialStep` parameters at ``m``, ``com``."""
        m, com = np.asarray(m, float), np.asarray(com, float)
        k = m.size
        s_m = np.sqrt(np.maximum(np.diag(cov)[:k], 0.0))
        s_c = np.empty((k, 3))
        for i in range(k):
            for a in range(3):
                g = np.zeros(4 * k + 3)
                g[k + 3 * i + a], g[i] = 1.0 / m[i], -com[i, a] / m[i]
                s_c[i, a] = math.sqrt(max(float(g @ cov @ g), 0.0))
        return s_m, s_c


def inertial_prior(term, robot) -> InertialPrior:
    """:class:`InertialPrior` of ``term`` (an :class:`InertialModel`) on ``robot``: around
    the description's inertials when the robot has them (URDF), else around
    :data:`DEFAULT_LINK_KG` half-way along each link."""
    L = link_vectors_mm(robot)
    middle = 0.5 * L
    k = robot.k
    if robot.link_mass_kg is not None:
        m0 = np.maximum(np.asarray(robot.link_mass_kg, float), 1e-3)
        c0 = np.asarray(robot.link_com_mm, float).reshape(k, 3)
        factor, urdf = URDF_MASS_FACTOR, True
    else:
        m0, c0 = np.full(k, DEFAULT_LINK_KG), middle.copy()
        factor, urdf = FREE_MASS_FACTOR, False
    reach = np.maximum(0.5 * np.linalg.norm(L, axis=1), np.linalg.norm(c0 - middle, axis=1))
    radius = reach + COM_MARGIN_MM
    return InertialPrior(m0, np.full(k, math.log(factor) / 2.0), m0 / factor, m0 * factor, c0, middle, radius,
                         radius / 2.0, PAYLOAD_RADIUS_MM / 2.0, PAYLOAD_RADIUS_MM, urdf)


def _numbers(v, what: str, size: int | None = None) -> tuple:
    t = as_tuple(v)
    if any(isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x) for x in t):
        raise ValueError(f"{what} must be numbers, got {v!r}")
    if size is not None and len(t) != size:
        raise ValueError(f"{what} must have {size} numbers, got {len(t)}")
    return t


class InertialModel:
    """Mixin of effects driven by the gravity torque: options ``link_kg``, ``com_mm``,
    ``centre``, ``payload_com_mm`` and ``gravity`` and the torques they give.

    ``link_kg``: None (the robot's link masses when it has them, else
    :data:`DEFAULT_LINK_KG` each), one mass for every link, or one per link (kg).
    ``com_mm``: None (the robot's centres of mass when it has them, else ``centre`` times
    the link vector: 0 at the joint, 1 at the next joint), or ``3 k`` numbers ``x1 y1 z1 x2
    ...`` (mm, each in its joint's MDH frame). ``payload_com_mm``: centre of mass of the
    payload in the measured frame (mm). ``gravity``: direction of gravity in the base frame.
    """

    def _check_inertials(self, robot) -> None:
        _numbers(self.link_kg, "link_kg")
        if len(as_tuple(self.link_kg)) not in (0, 1, robot.k):
            raise ValueError(f"link_kg must be one mass or {robot.k}, got {self.link_kg!r}")
        if self.com_mm is not None:
            _numbers(self.com_mm, "com_mm", 3 * robot.k)
        c = self.centre
        if isinstance(c, bool) or not isinstance(c, int | float) or not 0 <= c <= 1:
            raise ValueError(f"centre must be in [0, 1], got {c!r}")
        _numbers(self.payload_com_mm, "payload_com_mm", 3)
        unit(self.gravity, "gravity")

    def inertials(self, robot) -> tuple[np.ndarray, np.ndarray]:
        """Masses (k,) kg and centres of mass (k, 3) mm (joint frames) this effect uses."""
        if self.link_kg is not None:
            m = np.broadcast_to(np.asarray(as_tuple(self.link_kg), dtype=float), (robot.k,)).copy()
        elif robot.link_mass_kg is not None:
            m = np.asarray(robot.link_mass_kg, dtype=float).copy()
        else:
            m = np.full(robot.k, DEFAULT_LINK_KG)
        if self.com_mm is not None:
            com = np.asarray(as_tuple(self.com_mm), dtype=float).reshape(robot.k, 3)
        elif robot.link_com_mm is not None:
            com = np.asarray(robot.link_com_mm, dtype=float).reshape(robot.k, 3)
        else:
            com = float(self.centre) * link_vectors_mm(robot)
        return m, com

    def regressor(self, robot, data) -> GravityRegressor:
        return gravity_regressor(robot, data.q_rad, data.load_kg, self.gravity)

    def joint_torques(self, robot, data) -> np.ndarray:
        """Gravity torques (n, k) of every joint, N*m (N for prismatic joints)."""
        m, com = self.inertials(robot)
        return static_torques(robot, data.q_rad, data.load_kg, m, com, self.payload_com_mm, self.gravity)

    def torque_joints(self, robot) -> list[int]:
        """1-based joints whose gravity torque changes over the joint ranges and payloads
        (a revolute joint with a vertical axis carries none; a vertical prismatic joint
        carries the same weight everywhere, which only a changing payload shows), checked
        on a fixed sample of configurations with payloads of 0 and 1 kg."""
        q = robot.random_configurations(32, np.random.default_rng(0))
        m, com = self.inertials(robot)
        tau = static_torques(robot, q, np.arange(32) % 2, m, com, self.payload_com_mm, self.gravity)
        return [j + 1 for j in range(robot.k) if np.ptp(tau[:, j]) > NO_TORQUE]

    def data_torque_joints(self, robot, data) -> list[int]:
        """:meth:`torque_joints` whose torque also changes on ``data`` (a vertical
        prismatic joint measured at one payload does not)."""
        tau = self.joint_torques(robot, data)
        return [j for j in self.torque_joints(robot) if np.ptp(tau[:, j - 1]) > NO_TORQUE]

    def shape_step(self, robot, delta):
        """This effect with its inertials moved by ``delta`` (laid out as the parameters
        of :class:`InertialStep`): masses and centres rounded for the spec."""
        k = robot.k
        m, com = self.inertials(robot)
        h = m[:, None] * com + delta[k:4 * k].reshape(k, 3)
        prior = inertial_prior(self, robot)
        # a step is taken in the first moments; the new masses and centres are then kept
        # physical: masses within their prior's factor, centres within their link's ball
        m2 = np.clip(m + delta[:k], prior.mass_lo, prior.mass_hi)
        com2 = h / m2[:, None]
        pay = np.asarray(self.payload_com_mm, dtype=float) + delta[4 * k:4 * k + 3]
        m2, com2, pay = prior.project(m2, com2, pay)
        return self._with(link_kg=_rounded(m2, 4), com_mm=_rounded(com2.ravel(), 1), centre=0.5,
                          payload_com_mm=_rounded(pay, 1))

    def shape_prior(self, robot) -> tuple[np.ndarray, np.ndarray]:
        """Prior rows ``P x ~= t`` (see :meth:`InertialPrior.rows`) at this term's inertials,
        for a MAP step of :class:`InertialStep`'s parameters."""
        m, com = self.inertials(robot)
        return inertial_prior(self, robot).rows(m, com, self.payload_com_mm)

    def torque_weights(self, robot, data, p) -> tuple[np.ndarray, np.ndarray]:
        """0-based joints (m,) and how much each row's joint deflection changes per N*m of
        its gravity torque (n, m), at parameters ``p`` (for :class:`InertialStep`). Every
        effect that mixes in :class:`InertialModel` defines it (gravity, load-friction)."""
        raise TypeError(f"{type(self).__name__} mixes in InertialModel without torque_weights")

    def shape_columns(self, robot, p):
        """The inertials as shape options: an effect whose parameters are small changes of
        every link's mass (kg) and first moment (kg*mm, joint frame) and of the payload's
        centre of mass (mm, measured frame), with the joint deflections they cause at
        parameters ``p``."""
        return InertialStep(self, np.asarray(p, dtype=float))

    def _with(self, **changes):
        return type(self)(**{**self.get_params(), **changes})

    def inertial_options(self) -> dict:
        return {"link_kg": self.link_kg, "com_mm": self.com_mm, "centre": self.centre,
                "payload_com_mm": self.payload_com_mm, "gravity": self.gravity}


def compliance_unit(robot, j: int) -> tuple[str, str]:
    """(name suffix, unit) of joint j's compliance: rad per N*m, or mm per N (prismatic)."""
    return ("mm_per_N", "mm/N") if prismatic_joints(robot)[j - 1] else ("rad_per_Nm", "rad/(N*m)")


@register_effect
class Gravity(InertialModel, Effect):
    """``dq_j = c_j tau_j(q, load)`` for every joint at once: the arm sags under gravity.

    ``tau_j`` is the gravity torque about joint j (N*m; for a prismatic joint the force
    along its axis, N) of every link it carries and of the payload (``load_kg`` at
    ``payload_com_mm`` in the measured frame), from the link inertials (see
    :class:`InertialModel`: the robot's, given ones, or the default of one mass per link at
    ``centre``) on the nominal kinematics, gravity along ``gravity`` (base frame). ``c_j``
    (``gravity.j<j>.rad_per_Nm``; ``mm_per_N`` for a prismatic joint) is the joint's
    compliance, 1 / stiffness; with ``shared=True`` one compliance ``gravity.rad_per_Nm``
    serves all joints. ``joints`` (None: every joint that carries a gravity torque) selects
    the joints that give way. With a payload that changes, the compliances are in
    physical units; with one payload, only the products of compliances and inertials are
    determined (the masses then fix the scale).

    The model lab estimates the inertials from the residual when the robot has none (a
    Gauss-Newton fit of masses, centres of mass and the payload's centre, see
    :meth:`shape_columns`) and writes them into the spec (``link_kg``, ``com_mm``).
    """

    name = "gravity"
    explanation = (
        "Every joint gives way in proportion to the torque gravity puts on it -- the weight "
        "of all the links beyond it and of the payload, times their lever arms -- so the "
        "whole arm sags, more when stretched out and under a heavier payload."
    )
    needs = ("load_kg",)

    def __init__(self, joints=None, link_kg=None, com_mm=None, centre=0.5,
                 payload_com_mm=(0.0, 0.0, 0.0), gravity=(0.0, 0.0, -1.0), shared=False):
        self.joints = joints
        self.link_kg = link_kg
        self.com_mm = com_mm
        self.centre = centre
        self.payload_com_mm = payload_com_mm
        self.gravity = gravity
        self.shared = shared

    def _joints(self, robot) -> list[int]:
        self._check_inertials(robot)
        if not isinstance(self.shared, bool):
            raise ValueError(f"shared must be true or false, got {self.shared!r}")
        js = joint_list(self.joints, robot.k) if self.joints is not None else self.torque_joints(robot)
        if not js:
            raise ValueError("no joint carries a gravity torque (every axis along gravity)")
        if self.shared and prismatic_joints(robot)[np.array(js) - 1].any():
            raise ValueError("shared=true needs revolute joints only (one unit for all)")
        return js

    def parameters(self, robot):
        js = self._joints(robot)
        if self.shared:
            return [Param("rad_per_Nm", "rad/(N*m)", group="theta",
                          description="compliance of every joint (1 / stiffness)", lower=0.0)]
        return [Param(f"j{j}.{compliance_unit(robot, j)[0]}", compliance_unit(robot, j)[1], group="theta",
                      description=f"compliance of joint {j} (1 / stiffness)", lower=0.0) for j in js]

    def joints_of(self, robot):
        return self._joints(robot)

    def _basis(self, robot, data) -> tuple[np.ndarray, np.ndarray]:
        """0-based joints (m,) and their torques (n, m)."""
        js = np.array(self._joints(robot)) - 1
        return js, self.joint_torques(robot, data)[:, js]

    def mdh_offsets(self, robot, data, p):
        js, tau = self._basis(robot, data)
        c = np.full(js.size, p[0]) if self.shared else p
        return theta_offsets(data.n, robot.k, js, tau * c[None, :])

    def pose_jacobian(self, robot, data, p, J_mdh):
        js, tau = self._basis(robot, data)
        cols = J_mdh[:, :, js, 2] * tau[:, None, :]  # (n, 6, m)
        return cols.sum(axis=2, keepdims=True) if self.shared else cols

    # -- model lab ----------------------------------------------------------------------------
    @classmethod
    def candidates(cls, robot, data):
        out = [cls(), cls(centre=1.0)]  # centres half-way, or at the far end (the next motor)
        if robot.link_com_mm is not None:
            out = out[:1]  # the robot's own inertials
        js = out[0].data_torque_joints(robot, data)
        if js != out[0].joints_of(robot):
            out = [e._with(joints=joints_value(js)) for e in out] if js else []
        return out

    def refine(self, robot, data):
        if self.com_mm is not None or robot.link_com_mm is not None:
            return []
        cs = (self.centre - 0.25, self.centre + 0.25)
        return [self._with(centre=round(c, 3)) for c in cs if 0 <= c <= 1]

    def merge(self, other):
        if type(other) is not type(self) or other.inertial_options() != self.inertial_options() \
                or other.shared != self.shared:
            raise ValueError(f"cannot merge '{self.spec()}' with '{other.spec()}'")
        if self.joints is None or other.joints is None:
            return self._with(joints=None)
        return self._with(joints=joints_value(as_tuple(self.joints) + as_tuple(other.joints)))

    def restrict(self, robot, keep):
        if self.shared:
            return None
        js = [j for j in self._joints(robot) if f"j{j}.{compliance_unit(robot, j)[0]}" in keep]
        return self._with(joints=joints_value(js)) if js else None

    def torque_weights(self, robot, data, p):
        js = np.array(self._joints(robot)) - 1
        c = np.full(js.size, p[0]) if self.shared else p
        return js, np.broadcast_to(c, (data.n, js.size))

    def describe(self, robot, values: dict, stderr: dict) -> str:
        """The compliances in words with their 1-sigma, by joint name ("torso_2 yields 0.4
        +/- 0.02 mrad per N*m"; a compliance at its bound 0, where the fit holds one the
        data would make negative, is said so with a one-sided upper limit instead: never a
        negative value), then the heaviest links' masses (kg) with their 1-sigma when the
        fit estimated them (``.posterior``, see
        :func:`calib.lab.diagnose.expand.attach_posterior`)."""
        parts = []
        for name, v in values.items():
            local = name.split(".", 1)[1]
            j = int(local.split(".")[0][1:]) if "." in local else None
            parts.append(compliance_words(joint_label(robot, j) if j else "every joint", local, v,
                                          stderr.get(name)))
        text = "; ".join(parts) + " of gravity torque"
        post = getattr(self, "posterior", None)
        if post is not None:
            m, sm = post["mass_kg"], post["mass_sigma_kg"]
            top = np.argsort(-m)[:3]
            text += "; masses " + ", ".join(f"{joint_label(robot, i + 1)} link {m[i]:.3g} +/- {sm[i]:.2g} kg"
                                            for i in top)
        return text


def compliance_words(who: str, local: str, v: float, se: float | None) -> str:
    """``who`` yields ``v`` (+/- ``se``) per N*m (per N for ``mm_per_N``); a compliance at
    or below its bound 0 (held there by the fit) as "compliance at 0 (bound)", with the
    one-sided 95 % upper limit ``1.645 se`` (se: its sigma as if free), never negative."""
    per = "per N" if local.endswith("mm_per_N") else "per N*m"
    finite = se is not None and np.isfinite(se)
    if v <= 0.0:
        limit = f" (below {_scaled(ONE_SIDED_Z95 * se, local)} {per} at 95 %, one-sided)" if finite else ""
        return f"{who}: compliance at 0 (bound): the data prefer a negative value, not physical{limit}"
    pm = f" +/- {_scaled(se, local)}" if finite else ""
    return f"{who} yields {_scaled(v, local)}{pm} {per}"


def _scaled(x: float, local: str) -> str:
    if local.endswith("mm_per_N"):
        return f"{1000 * x:.3g} um"
    return f"{1000 * x:.3g} mrad"


def _exact_zeros(x: np.ndarray) -> np.ndarray:
    """``x`` with rounding-level entries (structurally zero torques) set to zero."""
    return np.where(np.abs(x) > 1e-12 * np.abs(x).max(initial=0.0), x, 0.0)


def _rounded(v, decimals: int) -> tuple:
    return tuple(round(float(x), decimals) + 0.0 for x in np.ravel(v))


class InertialStep(ShapeStep):
    """Linearised inertials of a term driven by gravity torques (not a model term: the
    model lab's shape fit uses its columns). Parameters: ``k`` mass changes (kg), ``3 k``
    first-moment changes (kg*mm, joint frames), 3 payload-centre changes (mm, measured
    frame); the joint deflection they cause is the term's :meth:`InertialModel.torque_weights`
    times the change of the torques."""

    name = "gravity-inertials"
    explanation = "Changes of the link masses and centres of mass behind a gravity-driven term."

    def parameters(self, robot):
        k = robot.k
        return ([Param(f"j{i}.dm_kg", "kg") for i in range(1, k + 1)]
                + [Param(f"j{i}.dh{c}_kg_mm", "kg*mm") for i in range(1, k + 1) for c in "xyz"]
                + [Param(f"payload.d{c}_mm", "mm") for c in "xyz"])

    def pose_jacobian(self, robot, data, p, J_mdh):
        js, W = self.term.torque_weights(robot, data, self.p)
        reg = self.term.regressor(robot, data)
        n, k = data.n, robot.k
        parts = [reg.d_mass, reg.d_moment.reshape(n, k, 3 * k), reg.d_payload_com]
        B = np.concatenate([_exact_zeros(x) for x in parts], axis=2)
        B = B[:, js] * W[:, :, None]  # (n, m, 4k + 3): deflection per unit change
        return np.einsum("nrm,nmp->nrp", J_mdh[:, :, js, 2], B)
