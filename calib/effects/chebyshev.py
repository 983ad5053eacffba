"""The paper's joint-angle error model (eq. 3-4): Chebyshev polynomials of every joint angle."""

from __future__ import annotations

import numpy as np

from calib.effects.base import Effect, Param
from calib.effects.registry import register_effect
from calib.effects.support import DroppableTerm, joint_list


def chebyshev_basis(x: np.ndarray, order: int) -> np.ndarray:
    """``[T_1(x), ..., T_order(x)]`` for x (...), returns (..., order). T_0 is left out."""
    x = np.asarray(x, dtype=float)
    out = np.empty(x.shape + (order,))
    t_prev, t = np.ones_like(x), x
    for o in range(order):
        out[..., o] = t
        t_prev, t = t, 2.0 * x * t - t_prev
    return out


@register_effect
class Chebyshev(DroppableTerm, Effect):
    """Joint-angle error ``dth_i = z0_i + sum_j sum_o z_ijo T_o(th^_j)`` (paper eq. 4).

    ``th^_j`` is the commanded angle of joint j normalised to [-1, 1] by its limits (eq. 3).
    ``order`` 2 is the paper's model; 0 keeps only the zero offsets ``z0`` (rigid arms), 1 a
    linear term, higher orders add ``T_3, T_4, ...``. ``joints`` (default all) chooses which
    joints get an error model; ``drop`` leaves named parameters out (held at zero).
    Parameter names: ``chebyshev.j<i>.z0_rad`` and ``chebyshev.j<i>.q<j>_T<o>_rad`` (``_mm``
    for a prismatic joint i, whose ``th^`` is its normalised displacement).
    """

    name = "chebyshev"
    explanation = (
        "Each joint bends under the arm's own weight by an amount that depends smoothly on "
        "all joint angles (the lever arms of gravity), plus a constant zero offset."
    )

    def __init__(self, order=2, joints=None, drop=None):
        self.order = order
        self.joints = joints
        self.drop = drop

    def _joints(self, robot) -> list[int]:
        return joint_list(self.joints, robot.k)

    def _check(self):
        if not isinstance(self.order, int) or self.order < 0:
            raise ValueError(f"order must be a non-negative integer, got {self.order!r}")

    def _parameters_all(self, robot):
        self._check()
        out = []
        for i in self._joints(robot):
            u = robot.joint_unit(i)
            out.append(Param(f"j{i}.z0_{u}", u, group="theta"))
            for j in range(1, robot.k + 1):
                for o in range(1, self.order + 1):
                    out.append(Param(f"j{i}.q{j}_T{o}_{u}", u, group="theta",
                                     load_dependent=True))
        return out

    def basis(self, robot, data) -> np.ndarray:
        """Row ``Cheb`` of eq. 12 per configuration: (n, 1 + k*order)."""
        x = robot.normalised_angles(data.q_rad)
        B = chebyshev_basis(x, self.order).reshape(x.shape[0], -1)
        return np.hstack([np.ones((x.shape[0], 1)), B])

    def _offsets_all(self, robot, data, p):
        js = np.array(self._joints(robot)) - 1
        B = self.basis(robot, data)
        coef = p.reshape(js.size, B.shape[1])
        off = np.zeros((data.n, robot.k, 4))
        off[:, js, 2] = B @ coef.T
        return off

    def _jacobian_all(self, robot, data, p, J_mdh):
        js = np.array(self._joints(robot)) - 1
        B = self.basis(robot, data)
        J_theta = J_mdh[:, :, js, 2]  # (n, 6, m)
        return (J_theta[..., None] * B[:, None, None, :]).reshape(data.n, 6, -1)
