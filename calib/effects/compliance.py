"""Compliance: joint deflection proportional to the gravity torque of a link-mass model."""

from __future__ import annotations

import numpy as np

from calib.effects.base import Effect, Param
from calib.effects.gravity import G_MPS2, link_vectors_mm, static_torques
from calib.effects.registry import register_effect
from calib.effects.support import as_tuple, joint_list, joints_value, theta_columns, theta_offsets, unit

__all__ = ["G_MPS2", "Compliance", "gravity_torques"]


def gravity_torques(robot, q_rad, load_kg, link_kg=1.0, centre=0.5, gravity=(0.0, 0.0, -1.0)):
    """Gravity torque (n, k) N*m about every joint axis, from the nominal kinematics (for a
    prismatic joint: the force along its axis, N).

    Link i (moved by joint i) carries ``link_kg[i]`` kg at ``centre`` (0 = at joint i's
    origin, 1 = at the next joint's origin, a prismatic next joint at its zero travel; the
    last link ends at the measured frame);
    the payload ``load_kg`` (n,) sits at the measured frame's origin. ``gravity`` is the
    direction of gravity in the base frame. (The crude mass model of the compliance
    effect; :mod:`calib.effects.gravity` computes the torques.)
    """
    q = np.atleast_2d(q_rad)
    m = np.broadcast_to(np.asarray(link_kg, dtype=float), (q.shape[1],))
    load = np.asarray(load_kg, dtype=float).reshape(q.shape[0])
    return static_torques(robot, q, load, m, centre * link_vectors_mm(robot), gravity=gravity)


def _local_name(robot, j: int) -> str:
    return f"j{j}.mm_per_N" if robot.prismatic[j - 1] else f"j{j}.rad_per_Nm"


@register_effect
class Compliance(Effect):
    """``dth_j = kappa_j * tau_j(q, load)``: deflection under the gravity torque.

    ``tau_j`` (N*m) is the torque of the weight of the links beyond joint j and of the
    payload (``load_kg``) about joint j's axis (for a prismatic joint the force along its
    axis, N, and ``kappa_j`` in mm/N: ``compliance.j<j>.mm_per_N``), computed on the nominal
    arm with
    ``link_kg`` per link (a number or one per link) at fraction ``centre`` along each
    link, gravity along ``gravity`` (base frame, default -z). ``kappa_j``
    (``compliance.j<j>.rad_per_Nm``) is the joint's compliance (1 / stiffness). Only the
    ratio of link masses to payload matters; a vertical joint axis sees no torque.
    """

    search_dof = 1
    name = "compliance"
    explanation = (
        "The joint gives way in proportion to the torque gravity puts on it (the weight of "
        "the links beyond it and of the payload, times their lever arms): a spring-like "
        "joint, the physical alternative to the Chebyshev term."
    )
    needs = ("load_kg",)

    def __init__(self, joints=None, link_kg=1.0, centre=0.5, gravity=(0.0, 0.0, -1.0)):
        self.joints = joints
        self.link_kg = link_kg
        self.centre = centre
        self.gravity = gravity

    def _check(self, robot):
        js = joint_list(self.joints, robot.k)
        m = as_tuple(self.link_kg)
        if len(m) not in (1, robot.k) or any(not isinstance(v, int | float) or v < 0 for v in m):
            raise ValueError(f"link_kg must be one non-negative mass or {robot.k}, got {self.link_kg!r}")
        c = self.centre
        if isinstance(c, bool) or not isinstance(c, int | float) or not 0 <= c <= 1:
            raise ValueError(f"centre must be in [0, 1], got {c!r}")
        unit(self.gravity, "gravity")
        return js

    def parameters(self, robot):
        return [Param(_local_name(robot, j), "mm/N" if robot.prismatic[j - 1] else "rad/(N*m)",
                      group="theta", load_dependent=False, description=f"compliance of joint {j}",
                      lower=0.0)
                for j in self._check(robot)]

    def torques(self, robot, data) -> np.ndarray:
        """Gravity torques (n, m) N*m of this effect's joints."""
        js = np.array(self._check(robot)) - 1
        m = as_tuple(self.link_kg)
        tau = gravity_torques(robot, data.q_rad, data.load_kg,
                              m[0] if len(m) == 1 else np.array(m), float(self.centre), self.gravity)
        return tau[:, js]

    def mdh_offsets(self, robot, data, p):
        js = np.array(self._check(robot)) - 1
        return theta_offsets(data.n, robot.k, js, self.torques(robot, data) * p[None, :])

    def pose_jacobian(self, robot, data, p, J_mdh):
        js = np.array(self._check(robot)) - 1
        return theta_columns(J_mdh, js, self.torques(robot, data)[:, :, None])

    @classmethod
    def candidates(cls, robot, data):
        tau = gravity_torques(robot, data.q_rad, data.load_kg)
        out = []
        for j in range(1, robot.k + 1):
            if np.ptp(tau[:, j - 1]) < 1e-9:  # vertical axis: no gravity torque
                continue
            out += [cls(joints=j), cls(joints=j, centre=1.0)]
            if np.ptp(data.load_kg) > 0:
                out.append(cls(joints=j, link_kg=0.0))
        return out

    def refine(self, robot, data):
        out = [type(self)(joints=self.joints, link_kg=self.link_kg, centre=round(c, 3), gravity=self.gravity)
               for c in (self.centre - 0.2, self.centre + 0.2) if 0 <= c <= 1]
        taper = tuple(round(float(v), 3) for v in np.linspace(1.6, 0.4, robot.k))
        if as_tuple(self.link_kg) not in (taper, (0.0,), (0,)):
            out.append(type(self)(joints=self.joints, link_kg=taper, centre=self.centre,
                                  gravity=self.gravity))
        return out

    def restrict(self, robot, keep):
        js = [j for j in joint_list(self.joints, robot.k) if _local_name(robot, j) in keep]
        return type(self)(joints=joints_value(js), link_kg=self.link_kg, centre=self.centre,
                          gravity=self.gravity) if js else None
