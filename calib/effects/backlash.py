"""Backlash: a joint-angle offset that flips with the joint's approach direction."""

from __future__ import annotations

import numpy as np

from calib.effects.base import Effect, Param
from calib.effects.registry import register_effect
from calib.effects.support import JointAngleTerm, approach_direction, joint_list, joints_value


@register_effect
class Backlash(JointAngleTerm, Effect):
    """``dth_j = b_j * s_j`` with ``s_j = sign(q_j - q_j,previous)`` the approach direction
    (from the ``seq`` order; the first row comes from the all-zero home pose).

    ``b_j`` (``backlash.j<j>.offset_rad``, ``_mm`` for a prismatic joint) is half the dead
    band: a joint that stops short of its command (lags) has ``b_j < 0``. ``joints`` (int,
    list or None = all) selects the joints.
    """

    name = "backlash"
    explanation = (
        "Play in a gear or cable drive: the joint stops short of its command by the same "
        "small angle on whichever side it came from, so its error flips sign with the "
        "direction of approach."
    )
    needs = ("seq",)

    def __init__(self, joints=None):
        self.joints = joints

    def parameters(self, robot):
        return [
            Param(f"j{j}.offset_{robot.joint_unit(j)}", robot.joint_unit(j), group="theta",
                  description=f"half dead band of joint {j} (error moving up; minus moving down)")
            for j in joint_list(self.joints, robot.k)
        ]

    def _basis(self, robot, data):
        js = np.array(joint_list(self.joints, robot.k)) - 1
        return js, approach_direction(data)[:, js, None]

    def restrict(self, robot, keep):
        js = [j for j in joint_list(self.joints, robot.k)
              if f"j{j}.offset_{robot.joint_unit(j)}" in keep]
        return type(self)(joints=joints_value(js)) if js else None
