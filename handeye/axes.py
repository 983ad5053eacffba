"""Joint axes from tracker sweeps, and the last joint frame F_K from two axes (MDH).

A *sweep* turns one joint j through several commanded angles with the rest of the arm at
the set-up configuration. Whatever is fixed to link j or beyond traces arcs about the
joint's axis Z_j -- in the frame of link j-1. An elastic arm's link j-1 does not stay put
while joint j turns (the other joints' deflection changes with q_j): on the synthetic
paper arm a plain arc fit tilts Z_8 by ~20 mrad. So, when nests on link j-1 were read at
every angle, each configuration's measurements are first mapped back to where link j-1 was
at the set-up configuration (rigid fit of the nests, :func:`freeze_transforms`); the arcs
are then exact.

Axis sign: right-hand rule with increasing commanded angle (the moving points turn
counter-clockwise about +Z_j as q_j grows), as MDH's theta_j is measured about +Z_j.

F_K (MDH, :func:`mdh_last_frame`): ``^{K-1}T_K = Rx(alpha_K) Dx(a_K) Rz(theta_K) Dz(d_K)``.
So x_{K-1} is the common normal of Z_{K-1} and Z_K (from Z_{K-1} to Z_K; its sign is the
one that makes alpha_K -- the angle from Z_{K-1} to Z_K about x_{K-1} -- closest to the
robot description's alpha_K), a_K the distance along it, the origin of F_K is the foot of
the normal on Z_K moved by the nominal d_K along Z_K, and x_K is x_{K-1} turned about Z_K
by ``theta_K = q_K + theta_K offset`` (commanded angle at the set-up configuration).
d_K and the theta_K zero cannot be seen by the tracker (the last frame's position along
and about its own axis is a convention): the frame built here differs from the arm's
"true" F_K by a rotation about and a shift along Z_K, which the identification absorbs
into the zero offset z0_K and d_K. Nothing else in the chain depends on that choice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from calib.utils import se3
from calib.utils.errors import InputError
from handeye.geometry import AxisFit, DegenerateFitError, common_normal, fit_coaxial_circles, fit_rigid

__all__ = [
    "JointAxis",
    "LastFrame",
    "ShortArcError",
    "freeze_transforms",
    "joint_axis",
    "mdh_last_frame",
    "orient_axis",
]

MIN_ARC_DEG = 30.0


class ShortArcError(InputError):
    """An arc too short to give a trustworthy axis."""


@dataclass(frozen=True)
class JointAxis:
    """Axis of joint ``joint`` in the tracker frame, at the set-up configuration.

    point (3,) mm, direction (3,) unit (right-hand rule with increasing q); fit: the
    :class:`AxisFit`; commanded_span_deg, arc_span_deg; angle_scale: arc angle travelled per
    commanded angle (1 for a rigid joint); angle_residual_deg: RMS of the arc angles about
    a straight line in q (wrong labels show here); frozen_by: nests of the preceding link
    used to take out the arm's motion (empty: not frozen); moving: what traced the arcs.
    """

    joint: int
    point: np.ndarray
    direction: np.ndarray
    fit: AxisFit
    commanded_span_deg: float
    arc_span_deg: float
    angle_scale: float
    angle_residual_deg: float
    frozen_by: tuple = ()
    moving: tuple = ()
    configs: tuple = ()
    warnings: tuple = field(default=())


def freeze_transforms(nest_points: dict, configs, reference: str, sigma_mm=None) -> dict:
    """Rigid transforms mapping each configuration's nest positions onto the reference's.

    nest_points : {(config, nest): (3,)} tracker-frame readings; configs : ids of a sweep;
    reference : the set-up configuration id. Nests read at every configuration are used
    (at least 3, not collinear). Returns {config: A (4, 4)} with ``A @ p(config) ~= p(ref)``
    for points fixed to the link, or {} when fewer than 3 nests are common.
    """
    names = None
    for c in configs:
        have = {n for (cc, n) in nest_points if cc == c}
        names = have if names is None else names & have
    names = sorted(names or ())
    if len(names) < 3:
        return {}
    ref = np.array([nest_points[(reference, n)] for n in names])
    fit_rigid(ref, ref)  # raises for collinear nests
    P = np.array([[nest_points[(c, n)] for n in names] for c in configs])  # (n, m, 3)
    T = _kabsch_batch(P, ref)
    return {c: (np.eye(4) if c == reference else T[i]) for i, c in enumerate(configs)}


def _kabsch_batch(P: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Rigid transforms (n, 4, 4) with ``T[i] @ P[i] ~= ref`` (least squares, Kabsch)."""
    ca = P.mean(axis=1)
    cb = ref.mean(axis=0)
    H = np.einsum("nmi,mj->nij", P - ca[:, None], ref - cb)
    U, _, Vt = np.linalg.svd(H)
    V = np.swapaxes(Vt, -1, -2)
    Ut = np.swapaxes(U, -1, -2)
    det = np.linalg.det(V @ Ut)
    D = np.broadcast_to(np.eye(3), H.shape).copy()
    D[:, 2, 2] = np.sign(det)
    R = V @ D @ Ut
    t = cb - np.einsum("nij,nj->ni", R, ca)
    return se3.make_T(R, t)


def orient_axis(fit: AxisFit, q_rad: np.ndarray) -> tuple[AxisFit, float, float]:
    """Flip ``fit`` so that the arcs turn counter-clockwise with increasing ``q_rad`` (n,).

    Returns (fit, angle_scale, angle_residual_deg): the slope of the (unwrapped) arc angle
    of the first moving point against q, and the RMS of its residual from a straight line.
    """
    q = np.asarray(q_rad, float)
    order = np.argsort(q)

    def slope(f):
        a = np.unwrap(f.angles_rad[0][order])
        qq = q[order]
        A = np.column_stack([qq, np.ones_like(qq)])
        coef, *_ = np.linalg.lstsq(A, a, rcond=None)
        res = a - A @ coef
        return coef[0], math.degrees(math.sqrt(np.mean(res**2)))

    s, r = slope(fit)
    if s < 0:
        fit = fit.flipped()
        s, r = slope(fit)
    return fit, float(s), float(r)


def joint_axis(joint: int, point_sets: list, q_rad: np.ndarray, configs=(),
               sigma_mm=None, min_arc_deg: float = MIN_ARC_DEG, force: bool = False,
               frozen_by=(), moving=(), label: str | None = None,
               start: JointAxis | None = None) -> JointAxis:
    """Axis of one joint from coaxial arcs.

    point_sets : list of (n, 3) arrays, row i of every set measured at commanded angle
        ``q_rad[i]`` of the joint; sigma_mm : per-set 1-sigma (None: from the residuals)
    Raises :class:`ShortArcError` when the arc is shorter than ``min_arc_deg`` (unless
    ``force``) and InputError when the travelled angles do not follow the commanded ones
    (labels that do not match). ``start``: an axis of nearby data to start from.
    """
    label = label or f"sweep of joint {joint}"
    q = np.asarray(q_rad, float)
    if q.size < 3:
        raise InputError(f"{label}: {q.size} configuration(s); at least 3 needed "
                         "(an arc through 5 or more angles over 90 deg is recommended)")
    span_cmd = math.degrees(q.max() - q.min())
    try:
        fit = fit_coaxial_circles(point_sets, sigma_mm, what=label,
                                  start=None if start is None else start.fit)
    except DegenerateFitError as e:
        raise DegenerateFitError(f"{e} (commanded span {span_cmd:.1f} deg)") from None
    fit, scale, resid = orient_axis(fit, q)
    arc = fit.arc_span_deg
    warnings = []
    tilt_mrad = 1e3 * float(np.max(fit.sigma_tilt_rad))
    if arc < min_arc_deg or span_cmd < min_arc_deg:
        msg = (f"{label}: the arc spans {min(arc, span_cmd):.1f} deg (< {min_arc_deg:g} deg): "
               f"the axis direction is uncertain by {tilt_mrad:.3g} mrad (1-sigma); turn the "
               "joint further")
        if not force:
            raise ShortArcError(msg)
        warnings.append(msg)
    if not 0.9 < scale < 1.1:
        msg = (f"{label}: the arc turned {scale:.3f} deg per commanded deg (expected ~1): do the "
               "touches carry the right configuration labels, and are the angles in degrees?")
        if not force:
            raise InputError(msg)
        warnings.append(msg)
    if resid > 1.0:
        msg = (f"{label}: the arc angles deviate by {resid:.2f} deg RMS from the commanded "
               "angles: a configuration's touches are probably labelled with another "
               "configuration")
        if not force:
            raise InputError(msg)
        warnings.append(msg)
    return JointAxis(joint, fit.point.copy(), fit.direction.copy(), fit, span_cmd, arc, scale,
                     resid, tuple(frozen_by), tuple(moving), tuple(configs), tuple(warnings))


@dataclass(frozen=True)
class LastFrame:
    """F_K in the tracker frame at the set-up configuration, and the MDH values of the last
    link measured by the tracker (alpha_K, a_K) next to the robot description's."""

    T_L_K: np.ndarray
    alpha_rad: float
    a_mm: float
    alpha_nominal_rad: float
    a_nominal_mm: float
    theta_rad: float
    d_mm: float
    foot_prev: np.ndarray
    foot_K: np.ndarray


def mdh_last_frame(point_prev, z_prev, point_K, z_K, robot, q_K_rad: float) -> LastFrame:
    """F_K from the axes Z_{K-1} and Z_K (tracker frame) by the robot's MDH convention.

    robot : calib.robot.nominal.Robot (nominal alpha_K, a_K, d_K, theta_K offset); q_K_rad : the
    commanded angle of joint K at the set-up configuration. See the module docstring.
    """
    K = robot.k
    alpha_nom = float(robot.alpha_rad[K - 1])
    foot_prev, foot_K, ang = common_normal(point_prev, z_prev, point_K, z_K)
    z_prev = np.asarray(z_prev, float) / np.linalg.norm(z_prev)
    z_K = np.asarray(z_K, float) / np.linalg.norm(z_K)
    w = np.cross(z_prev, z_K)
    w /= np.linalg.norm(w)
    best = None
    for x in (w, -w):
        alpha = math.atan2(float(np.dot(np.cross(z_prev, z_K), x)), float(np.dot(z_prev, z_K)))
        dev = abs(math.remainder(alpha - alpha_nom, 2 * math.pi))
        if best is None or dev < best[0]:
            best = (dev, x, alpha)
    _, x_prev, alpha = best
    a = float(np.dot(foot_K - foot_prev, x_prev))
    theta = float(q_K_rad + robot.theta_rad[K - 1])
    d = float(robot.d_mm[K - 1])
    xK = math.cos(theta) * x_prev + math.sin(theta) * np.cross(z_K, x_prev)
    R = np.column_stack([xK, np.cross(z_K, xK), z_K])
    T = se3.make_T(R, foot_K + d * z_K)
    return LastFrame(T, alpha, a, alpha_nom, float(robot.a_mm[K - 1]), theta, d,
                     foot_prev, foot_K)
