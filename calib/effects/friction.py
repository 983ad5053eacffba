"""Friction: a direction-dependent lag that grows with the cable wrap of the proximal joints."""

from __future__ import annotations

import numpy as np

from calib.effects.base import Effect, Param
from calib.effects.registry import register_effect
from calib.effects.support import JointAngleTerm, approach_direction, as_tuple, joint_list, joints_value

#: capstan coefficients (1/rad) the model lab tries
SCAN_MU = (0.0, 0.15, 0.3, 0.6)


def cable_wrap(q_rad: np.ndarray, revolute=None) -> np.ndarray:
    """Cable wrap ``W_j = sum_{i<j} |q_i|`` (n, k), rad: how far the drive cable of joint j
    is bent around the joints between it and the base (``revolute`` (k,) bool: only those
    joints bend it; prismatic joints do not)."""
    a = np.abs(q_rad)
    if revolute is not None:
        a = a * np.asarray(revolute, dtype=float)
    W = np.cumsum(a, axis=1) - a
    return W


def capstan_growth(W: np.ndarray, mu: float) -> np.ndarray:
    """``(exp(mu W) - 1) / mu`` (rad), ``W`` for ``mu = 0``: the capstan law's growth of
    the friction torque with the wrap angle, normalised to slope 1 at zero wrap."""
    if mu == 0:
        return W
    return np.expm1(mu * W) / mu


@register_effect
class Friction(JointAngleTerm, Effect):
    """``dth_j = s_j [c_j + f_j g(W_j)]``: cable friction opposing the motion.

    ``s_j`` is the approach direction (as for backlash), ``W_j = sum_{i<j} |q_i|`` the wrap
    of joint j's drive cable around the proximal joints, ``g(W) = (exp(mu W) - 1) / mu``
    the capstan growth (``mu_per_rad`` = cable-pulley friction coefficient; 0 gives a
    linear growth). Parameters ``friction.j<j>.capstan_rad_per_rad`` (``f_j``) and, with
    ``coulomb=True``, ``friction.j<j>.coulomb_rad`` (``c_j``, the part that does not
    depend on the wrap, which is what backlash also has; use ``coulomb=False`` next to a
    backlash term of the same joint). Joint 1 has no proximal wrap: with ``coulomb=False``
    it has no column and is rejected.
    """

    search_dof = 1
    name = "friction"
    explanation = (
        "Friction of a drive cable in its sheaths and pulleys: the joint lags behind its "
        "command against the direction of motion, the more the more the cable is bent "
        "around the joints before it (capstan effect)."
    )
    needs = ("seq",)

    def __init__(self, joints=None, mu_per_rad=0.0, coulomb=True):
        self.joints = joints
        self.mu_per_rad = mu_per_rad
        self.coulomb = coulomb

    def _check(self, robot):
        js = joint_list(self.joints, robot.k)
        mu = self.mu_per_rad
        if isinstance(mu, bool) or not isinstance(mu, int | float) or not 0 <= mu <= 5:
            raise ValueError(f"mu_per_rad must be a number in [0, 5], got {mu!r}")
        if not isinstance(self.coulomb, bool):
            raise ValueError(f"coulomb must be true or false, got {self.coulomb!r}")
        if not self.coulomb and 1 in js:
            raise ValueError("joint 1 has no proximal cable wrap (use coulomb=true or backlash)")
        return js

    def parameters(self, robot):
        out = []
        for j in self._check(robot):
            u = robot.joint_unit(j)
            if self.coulomb:
                out.append(Param(f"j{j}.coulomb_{u}", u, group="theta",
                                 description=f"direction-dependent lag of joint {j} at zero wrap"))
            out.append(Param(f"j{j}.capstan_{u}_per_rad", f"{u}/rad", group="theta",
                             description=f"growth of joint {j}'s lag per rad of cable wrap"))
        return out

    def _basis(self, robot, data):
        js = np.array(self._check(robot)) - 1
        s = approach_direction(data)[:, js]
        g = capstan_growth(cable_wrap(data.q_rad, ~robot.prismatic)[:, js], float(self.mu_per_rad))
        B = np.stack([s, s * g], axis=-1) if self.coulomb else (s * g)[..., None]
        return js, B

    @classmethod
    def candidates(cls, robot, data):
        return [cls(joints=j, mu_per_rad=mu) for j in range(2, robot.k + 1) for mu in SCAN_MU]

    def refine(self, robot, data):
        mu = float(self.mu_per_rad)
        return [type(self)(joints=self.joints, mu_per_rad=round(m, 4), coulomb=self.coulomb)
                for m in (mu - 0.075, mu + 0.075) if 0 <= m <= 2]

    def merge(self, other):
        if (type(other) is not type(self) or other.mu_per_rad != self.mu_per_rad
                or other.coulomb != self.coulomb):
            raise ValueError(f"cannot merge '{self.spec()}' with '{other.spec()}' "
                             "(different mu_per_rad or coulomb)")
        if self.joints is None or other.joints is None:
            js = None
        else:
            js = joints_value(as_tuple(self.joints) + as_tuple(other.joints))
        return type(self)(joints=js, mu_per_rad=self.mu_per_rad, coulomb=self.coulomb)
