"""Marker: a residual error of the marker-on-flange transform ^KT_m1."""

from __future__ import annotations

import numpy as np

from calib.effects.registry import register_effect
from calib.effects.rigid import RigidError, dofs_list
from calib.utils import se3


@register_effect
class Marker(RigidError):
    """Residual error of the marker-on-flange transform ^KT_m1: ``T_meas = T E`` with E a
    small constant transform in the measured frame (``marker.tx_mm ... marker.rz_rad``,
    measured-frame axes).

    Translation along and rotation about the last joint axis look like that joint's
    ``d`` and zero offset to the model; the lab keeps the other four.
    """

    name = "marker"
    explanation = (
        "Marker-1 is not exactly where its calibration says on the last link, so every "
        "measured flange pose carries the same small rigid offset in the flange frame."
    )
    _frame_words = "in the measured frame K"

    def map_pose(self, robot, data, p, T):
        return T @ self.transform(p)

    def map_pose_jacobian(self, robot, data, p, T):
        E = self.transform(p)
        C = self._unit_twists(p)
        Ad = se3.adjoint(se3.inv(E))
        out = np.empty((T.shape[0], 6, C.shape[1]))
        for c, d in enumerate(dofs_list(self.dofs)):
            col = Ad @ C[:, c] if d[0] == "t" else C[:, c]
            out[:, :, c] = col
        return out

    def map_twist(self, robot, data, p, T, J):
        return np.einsum("ab,nbm->nam", se3.adjoint(se3.inv(self.transform(p))), J)
