"""Payload: elastic joint-angle terms that scale with the payload mass."""

from __future__ import annotations

import numpy as np

from calib.effects.base import Effect, Param
from calib.effects.chebyshev import chebyshev_basis
from calib.effects.registry import register_effect
from calib.effects.support import JointAngleTerm, as_tuple, joint_list, joints_value


@register_effect
class Payload(JointAngleTerm, Effect):
    """``dth_i = (m - m_ref) [w_i0 + sum_j sum_o w_ijo T_o(th^_j)]``: the paper's elastic
    term (eq. 4) once more, per kilogram of payload ``m`` (``load_kg``).

    This is the joint fit across loads that the paper's Step 5 does by interpolation:
    with it, one identification covers several payloads. ``reference_kg`` (fixed by
    ``bind`` to the mean load of the training data) is the load at which the term is
    zero, so the Chebyshev term keeps the deflection at that load. Names:
    ``payload.j<i>.z0_rad_per_kg``, ``payload.j<i>.q<j>_T<o>_rad_per_kg``. Needs data at two
    or more loads.
    """

    name = "payload"
    explanation = (
        "The arm sags more under a heavier payload: each joint's elastic error grows in "
        "proportion to the payload mass."
    )
    needs = ("load_kg",)

    def __init__(self, joints=None, order=2, reference_kg=None):
        self.joints = joints
        self.order = order
        self.reference_kg = reference_kg

    def _check(self, robot):
        if isinstance(self.order, bool) or not isinstance(self.order, int) or self.order < 0:
            raise ValueError(f"order must be a non-negative integer, got {self.order!r}")
        r = self.reference_kg
        if r is not None and (isinstance(r, bool) or not isinstance(r, int | float)):
            raise ValueError(f"reference_kg must be a number, got {r!r}")
        return joint_list(self.joints, robot.k)

    def parameters(self, robot):
        out = []
        for i in self._check(robot):
            u = robot.joint_unit(i)
            out.append(Param(f"j{i}.z0_{u}_per_kg", f"{u}/kg", group="theta", load_dependent=True))
            for j in range(1, robot.k + 1):
                for o in range(1, self.order + 1):
                    out.append(Param(f"j{i}.q{j}_T{o}_{u}_per_kg", f"{u}/kg", group="theta",
                                     load_dependent=True))
        return out

    def bind(self, robot, data):
        if self.reference_kg is not None:
            return self
        return type(self)(joints=self.joints, order=self.order,
                          reference_kg=float(np.mean(data.load_kg)))

    def _basis(self, robot, data):
        js = np.array(self._check(robot)) - 1
        ref = 0.0 if self.reference_kg is None else float(self.reference_kg)
        x = robot.normalised_angles(data.q_rad)
        B = chebyshev_basis(x, self.order).reshape(data.n, -1)
        B = np.hstack([np.ones((data.n, 1)), B]) * (data.load_kg - ref)[:, None]
        return js, np.broadcast_to(B[:, None, :], (data.n, js.size, B.shape[1]))

    @classmethod
    def candidates(cls, robot, data):
        if np.ptp(data.load_kg) <= 0:
            return []
        return [cls(joints=j) for j in range(1, robot.k + 1)] + [cls()]

    def refine(self, robot, data):
        if self.order >= 4:
            return []
        return [type(self)(joints=self.joints, order=self.order + 1, reference_kg=self.reference_kg)]

    def merge(self, other):
        if type(other) is not type(self) or other.reference_kg != self.reference_kg:
            raise ValueError(f"cannot merge '{self.spec()}' with '{other.spec()}'")
        js = None
        if self.joints is not None and other.joints is not None:
            js = joints_value(as_tuple(self.joints) + as_tuple(other.joints))
        return type(self)(joints=js, order=max(self.order, other.order), reference_kg=self.reference_kg)
