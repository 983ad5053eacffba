"""MDH geometry errors of every joint (the rigid part of the model)."""

from __future__ import annotations

import numpy as np

from calib.effects.base import Effect, Param
from calib.effects.registry import register_effect
from calib.effects.support import DroppableTerm, joint_list

#: (local name stem, joint-channel column, unit, adaptive-method group)
_PLACEMENT = {
    "alpha": ("d_alpha_rad", 0, "rad", "alpha"),
    "a": ("d_a_mm", 1, "mm", "length"),
    "z_revolute": ("d_d_mm", 3, "mm", "length"),
    "z_prismatic": ("d_theta_rad", 3, "rad", "alpha"),
    "beta": ("d_beta_rad", 4, "rad", "alpha"),
    "b": ("d_b_mm", 5, "mm", "length"),
}


@register_effect
class Geometry(DroppableTerm, Effect):
    """Constant errors of each joint's MDH ``alpha`` (rad), ``a`` (mm) and ``d`` (mm; the
    fixed ``theta`` (rad) of a prismatic joint, whose ``d`` is its variable).

    The joint-variable offset is not here: it is the zeroth-order term ``z0`` of the
    Chebyshev effect (paper eq. 4). ``full=True`` adds Hayati's ``d_beta`` (rad) and
    ``d_b`` (mm): with ``z0`` the six are a complete small motion of each joint's placement
    (what URDF robots with parallel axes need). ``drop`` leaves named parameters out;
    ``fixed=True`` keeps the nominal geometry (no parameters).
    Parameter names: ``mdh.j<i>.d_alpha_rad``, ``mdh.j<i>.d_a_mm``, ``mdh.j<i>.d_d_mm`` (or
    ``d_theta_rad``), ``mdh.j<i>.d_beta_rad``, ``mdh.j<i>.d_b_mm``.
    """

    name = "mdh"
    explanation = (
        "Manufacturing and assembly errors of the link geometry: each joint axis is slightly "
        "tilted (d_alpha) or displaced (d_a, d_d) from its drawing."
    )

    def __init__(self, joints=None, full=False, drop=None, fixed=False):
        self.joints = joints
        self.full = full
        self.drop = drop
        self.fixed = fixed

    def _layout(self, robot) -> list[tuple[int, str, int, str, str]]:
        """(0-based joint, local name, column, unit, group) of every parameter, before drop."""
        for key in ("full", "fixed"):
            if not isinstance(getattr(self, key), bool):
                raise ValueError(f"{key} must be true or false, got {getattr(self, key)!r}")
        out = []
        if self.fixed:
            return out
        for j in joint_list(self.joints, robot.k):
            z = "z_prismatic" if robot.joint_types[j - 1] == "prismatic" else "z_revolute"
            keys = ["alpha", "a", z] + (["beta", "b"] if self.full else [])
            for key in keys:
                stem, col, unit, group = _PLACEMENT[key]
                out.append((j - 1, f"j{j}.{stem}", col, unit, group))
        return out

    def _parameters_all(self, robot):
        return [Param(name, unit, group=group) for _, name, _, unit, group in self._layout(robot)]

    def _columns(self, robot):
        lay = self._layout(robot)
        return np.array([r[0] for r in lay], dtype=int), np.array([r[2] for r in lay], dtype=int)

    def _offsets_all(self, robot, data, p):
        off = np.zeros((1, robot.k, 6))
        jj, cc = self._columns(robot)
        off[0, jj, cc] = p
        return off

    def _jacobian_all(self, robot, data, p, J_mdh):
        jj, cc = self._columns(robot)
        return J_mdh[:, :, jj, cc]
