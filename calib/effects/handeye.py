"""Hand-eye: a residual error of the camera-to-base transform ^cT_0."""

from __future__ import annotations

import numpy as np

from calib.effects.registry import register_effect
from calib.effects.rigid import RigidError, dofs_list
from calib.utils import se3


@register_effect
class HandEye(RigidError):
    """Residual error of the camera-to-base transform: ``T_meas = E T`` with E a small
    constant transform of the base frame (``handeye.tx_mm ... handeye.rz_rad``, base axes).

    Four of its six components look like the first joint's geometry errors to the model
    (rotation about and translation along x0, z1); the lab keeps only the others
    (``dofs=ty+ry`` for example).
    """

    name = "handeye"
    explanation = (
        "The camera's pose relative to the robot base (hand-eye result) is slightly off, so "
        "every measured pose is moved by the same small rigid motion of the base frame."
    )
    _frame_words = "of the base frame (base axes)"

    def map_pose(self, robot, data, p, T):
        return self.transform(p) @ T

    def map_pose_jacobian(self, robot, data, p, T):
        T_out = self.transform(p) @ T
        C = self._unit_twists(p)
        Ad_out = se3.adjoint(se3.inv(T_out))  # translations act on the left of T_out
        Ad_in = se3.adjoint(se3.inv(T))  # rotations act between E and T
        out = np.empty((T.shape[0], 6, C.shape[1]))
        for c, d in enumerate(dofs_list(self.dofs)):
            Ad = Ad_out if d[0] == "t" else Ad_in
            out[:, :, c] = Ad @ C[:, c]
        return out
