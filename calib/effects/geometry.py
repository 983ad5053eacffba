"""MDH geometry errors ``d_alpha, d_a, d_d`` of every joint (the rigid part of the model)."""

from __future__ import annotations

import numpy as np

from .base import Effect, Param
from .registry import register_effect
from .support import joint_list


@register_effect
class Geometry(Effect):
    """Constant errors of each joint's MDH ``alpha`` (rad), ``a`` (mm) and ``d`` (mm).

    The joint-angle offset (``theta``) is not here: it is the zeroth-order term ``z0`` of the
    Chebyshev effect (paper eq. 4). Parameter names: ``mdh.j<i>.d_alpha_rad``,
    ``mdh.j<i>.d_a_mm``, ``mdh.j<i>.d_d_mm``.
    """

    name = "mdh"
    explanation = (
        "Manufacturing and assembly errors of the link geometry: each joint axis is slightly "
        "tilted (d_alpha) or displaced (d_a, d_d) from its drawing."
    )

    def __init__(self, joints=None):
        self.joints = joints

    def _joints(self, robot) -> list[int]:
        return joint_list(self.joints, robot.k)

    def parameters(self, robot):
        out = []
        for j in self._joints(robot):
            out += [
                Param(f"j{j}.d_alpha_rad", "rad", group="alpha"),
                Param(f"j{j}.d_a_mm", "mm", group="length"),
                Param(f"j{j}.d_d_mm", "mm", group="length"),
            ]
        return out

    def _columns(self, robot):
        js = np.array(self._joints(robot)) - 1
        cols = np.array([0, 1, 3])
        return np.repeat(js, 3), np.tile(cols, js.size)

    def mdh_offsets(self, robot, data, p):
        off = np.zeros((1, robot.k, 4))
        jj, cc = self._columns(robot)
        off[0, jj, cc] = p
        return off

    def pose_jacobian(self, robot, data, p, J_mdh):
        jj, cc = self._columns(robot)
        return J_mdh[:, :, jj, cc]
