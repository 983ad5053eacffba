"""From a URDF chain to the MDH robot of the model (and back, for export).

A URDF places each joint frame anywhere in its parent link; the model's effects work on MDH
frames. The conversion keeps the URDF's joint axes, zeros and signs and picks one MDH frame
per moving joint:

- ``z_i`` is joint i's axis (a prismatic joint: its direction through the joint origin);
- ``x_i`` is the common normal from axis i to axis i+1, and the origin ``o_i`` its foot on
  axis i (Craig's Modified DH);
- where two consecutive axes are (nearly) parallel (``|sin angle| < PARALLEL_SIN``) the
  common normal is not unique (or is far away): the normal is taken in the plane through
  the previous origin, and the small remaining tilt goes into Hayati's ``beta`` (rotation
  about the next y axis), so that the representation stays exact and well conditioned;
- frame 0 is frame 1 at zero (``T_base_0`` places it in the URDF base link), the last
  frame's x axis continues the previous one (``theta_K = 0``), and ``T_K_tool`` carries the
  rest of the chain to the tip link (fixed joints included).

Every URDF link keeps a constant pose in the MDH frame of the joint that moves it; that is
what :func:`link_in_mdh_frames` returns and what export uses to write calibrated joint
origins back. :func:`robot_from_urdf` checks the converted FK against the URDF's own FK and
refuses the conversion if they differ (they agree to ~1e-12 mm).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from calib.robot.kinematics import chain as mdh_chain
from calib.robot.nominal import Robot, load_robot
from calib.robot.urdf import UrdfChain, read_urdf
from calib.utils import se3
from calib.utils.errors import InputError

#: consecutive axes with |sin(angle)| below this are treated with Hayati's parameters
PARALLEL_SIN = 1e-2
#: axes closer than this (mm) intersect
INTERSECT_MM = 1e-9
#: the converted FK must equal the URDF's to this (mm) at random configurations
PARITY_MM = 1e-7


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _common_normal(p1, u1, p2, u2):
    """Feet (on line 1, on line 2) of the common normal of two non-parallel lines."""
    w = p1 - p2
    b = u1 @ u2
    d, e = u1 @ w, u2 @ w
    den = 1.0 - b * b
    s = (b * e - d) / den
    t = (e - b * d) / den
    return p1 + s * u1, p2 + t * u2


def _perpendicular_to(u: np.ndarray, hint: np.ndarray) -> np.ndarray:
    """Unit vector perpendicular to ``u``, closest to ``hint`` (or any, if ``hint`` || u)."""
    v = hint - (hint @ u) * u
    if np.linalg.norm(v) < 1e-9:
        v = np.eye(3)[int(np.argmin(np.abs(u)))]
        v = v - (v @ u) * u
    return _unit(v)


def _frame(x, z, o) -> np.ndarray:
    return se3.make_T(np.column_stack([x, np.cross(z, x), z]), o)


def _is_parallel(u1, u2) -> bool:
    return bool(np.linalg.norm(np.cross(u1, u2)) < PARALLEL_SIN)


def _tilt(R_prev: np.ndarray, z: np.ndarray, parallel: bool) -> tuple[float, float]:
    """``(alpha, beta)`` with ``R_prev Rx(alpha) Ry(beta) e_z = z`` (beta = 0 unless the
    axes are nearly parallel: the MDH construction makes z perpendicular to x_prev)."""
    v = R_prev.T @ z
    beta = math.asin(max(-1.0, min(1.0, v[0]))) if parallel else 0.0
    return math.atan2(-v[1], v[2]), beta


def _mdh_frames(lines, hint_x):
    """MDH frames at zero (k, each 4x4) of joint axes ``lines`` [(point, unit direction)]
    and, per joint, whether its axis is nearly parallel to the previous one."""
    k = len(lines)
    parallel = [False] + [_is_parallel(lines[i][1], lines[i + 1][1]) for i in range(k - 1)]
    frames = []
    o = lines[0][0]
    for i in range(k - 1):
        u, (p_n, u_n) = lines[i][1], lines[i + 1]
        hint = hint_x if i == 0 else frames[-1][:3, 0]
        if parallel[i + 1]:  # where axis i+1 crosses the plane through o perpendicular to u
            foot_next = p_n + ((o - p_n) @ u) / (u_n @ u) * u_n
            gap = foot_next - o
            gap = gap - (gap @ u) * u  # exactly perpendicular (rounding of a tiny gap)
            x = _unit(gap) if np.linalg.norm(gap) > INTERSECT_MM else _perpendicular_to(u, hint)
        else:
            o, foot_next = _common_normal(o, u, p_n, u_n)
            # the common normal is along u x u_n (exactly perpendicular to both axes even
            # when the gap is tiny); pointing from axis i to axis i+1 (a >= 0)
            x = _unit(np.cross(u, u_n))
            if (foot_next - o) @ x < 0:
                x = -x
        frames.append(_frame(x, u, o))
        o = foot_next  # on axis i+1; moved to its own normal's foot unless that is parallel
    u_last = lines[-1][1]
    if k == 1:
        frames.append(_frame(_perpendicular_to(u_last, hint_x), u_last, o))
    else:  # the last x continues the previous frame's (theta_K = 0)
        alpha, beta = _tilt(frames[-1][:3, :3], u_last, parallel[-1])
        R_mid = frames[-1][:3, :3] @ se3.rot_x(alpha) @ se3.rot_y(beta)
        frames.append(_frame(R_mid[:, 0], u_last, o))
    return frames, parallel


def _parameters(frames, parallel):
    """MDH (+ Hayati beta) parameters of frame i relative to frame i-1, i = 1..k."""
    out = []
    for i in range(1, len(frames)):
        Fp, F = frames[i - 1], frames[i]
        alpha, beta = _tilt(Fp[:3, :3], F[:3, 2], parallel[i])
        R_mid = Fp[:3, :3] @ se3.rot_x(alpha) @ se3.rot_y(beta)
        xm = R_mid.T @ F[:3, 0]
        theta = math.atan2(xm[1], xm[0])
        # gap = a x_prev + d z_i, where x_prev . z_i = sin(beta)
        gap = F[:3, 3] - Fp[:3, 3]
        gx, gz, sb = gap @ Fp[:3, 0], gap @ F[:3, 2], math.sin(beta)
        c2 = 1.0 - sb * sb
        out.append((alpha, (gx - sb * gz) / c2, theta, (gz - sb * gx) / c2, beta))
    return out


def link_in_mdh_frames(ch: UrdfChain, T_base_0: np.ndarray, mdh: Robot) -> list[np.ndarray]:
    """Constant pose (4, 4) of each moving joint's child link in that joint's MDH frame."""
    frames = mdh_chain(mdh.alpha_rad, mdh.a_mm, mdh.theta_rad, mdh.d_mm, mdh.beta_rad,
                       mdh.b_mm, T_base=T_base_0)[0]
    links = ch.link_frames(np.zeros((1, len(ch.moving))))
    idx = [n for n, j in enumerate(ch.joints) if j.moving]
    return [se3.inv(frames[i + 1]) @ links[n][0] for i, n in enumerate(idx)]


def robot_from_urdf(ch: UrdfChain, name: str | None = None) -> Robot:
    """The MDH :class:`Robot` of a URDF chain (see the module docstring); its FK equals
    ``ch.fk`` (checked here at random configurations)."""
    moving = ch.moving
    link_frames = ch.link_frames(np.zeros((1, len(moving))))
    joint_frames = [link_frames[n][0] for n, j in enumerate(ch.joints) if j.moving]
    lines = [(F[:3, 3], _unit(F[:3, :3] @ j.axis)) for F, j in zip(joint_frames, moving)]
    frames, parallel = _mdh_frames(lines, joint_frames[0][:3, 0])
    frames = [frames[0], *frames]  # frame 0 is frame 1 at zero
    flags = [False, False, *parallel[1:]]  # per transition frame i-1 -> frame i
    alpha, a, theta, d, beta = (np.array(c, dtype=float) for c in zip(*_parameters(frames, flags)))
    limits = np.array([(j.lower, j.upper) for j in moving], dtype=float)
    robot = Robot(
        alpha_rad=alpha, a_mm=a, theta_rad=theta, d_mm=d,
        min_rad=limits[:, 0], max_rad=limits[:, 1],
        joint_names=tuple(j.name for j in moving),
        name=name or ch.model.name,
        T_K_tool=se3.inv(frames[-1]) @ link_frames[-1][0],
        joint_types=tuple("prismatic" if j.type == "prismatic" else "revolute" for j in moving),
        beta_rad=beta,
        T_base_0=frames[0],
        source={"base": ch.base, "tip": ch.tip, "path": ch.model.path, "text": ch.model.text},
    )
    robot = _with_inertials(robot, ch)
    _check_parity(robot, ch)
    return robot


def _with_inertials(robot: Robot, ch: UrdfChain) -> Robot:
    """``robot`` with the mass and centre of mass of each joint's moved link group (every
    link rigidly attached to it at zero, side branches included), in its MDH frame."""
    from dataclasses import replace

    model = ch.model
    moving = ch.moving
    in_mdh = link_in_mdh_frames(ch, robot.T_base_0, robot)
    mass = np.zeros(robot.k)
    com = np.zeros((robot.k, 3))
    for i, j in enumerate(moving):
        stop = set(model.subtree(moving[i + 1].child)) if i + 1 < len(moving) else set()
        m_sum, moment = 0.0, np.zeros(3)
        for link in model.subtree(j.child):
            inertial = model.links[link]
            if link in stop or inertial is None or inertial.mass_kg == 0:
                continue
            T = in_mdh[i] @ model.link_pose_at_zero(j.child, link)
            m_sum += inertial.mass_kg
            moment += inertial.mass_kg * (T[:3, :3] @ inertial.com_mm + T[:3, 3])
        mass[i] = m_sum
        com[i] = moment / m_sum if m_sum > 0 else 0.0
    return replace(robot, link_mass_kg=mass, link_com_mm=com)


def _check_parity(robot: Robot, ch: UrdfChain) -> None:
    q = robot.random_configurations(16, rng=0)
    err = np.abs(robot.fk(q) - ch.fk(q))[:, :3, :].max()
    if not err < PARITY_MM:
        raise RuntimeError(f"URDF to MDH conversion of '{ch.base}'->'{ch.tip}' is off by "
                           f"{err:.3g} mm; please report this URDF")


def load_robot_description(path, base: str | None = None, tip: str | None = None) -> Robot:
    """A robot from ``robot.toml`` or from a URDF file (``.urdf``/``.xml``, chain from
    ``base`` to ``tip``; see :meth:`calib.robot.urdf.UrdfModel.chain` for the defaults)."""
    path = Path(path)
    if path.suffix.lower() in (".urdf", ".xml"):
        return robot_from_urdf(read_urdf(path).chain(base, tip))
    if base is not None or tip is not None:
        raise InputError("--base/--tip apply to URDF robots only", path=path)
    return load_robot(path)
