"""Lens distortion residual: the pose error a residual radial distortion of the camera makes."""

from __future__ import annotations

import numpy as np

from calib.effects.base import Effect, Param
from calib.effects.camera_scale import camera_from_T_c_0, camera_of_data
from calib.effects.registry import register_effect
from calib.effects.support import check_camera_mm, unit


@register_effect
class LensDistortion(Effect):
    """Measured positions moved as a residual radial distortion ``(k1, k2)`` moves them.

    A marker at camera-frame position ``(X, Y, Z)`` is seen at the normalised image point
    ``x (1 + f)``, ``f = k1 r^2 + k2 r^4`` (``x = (X, Y) / Z``, ``r = |x|``), and the image
    magnification there, ``1 + g`` with ``g = 2 k1 r^2 + 3 k2 r^4`` on average over the
    marker's directions (radial ``1 + 3 k1 r^2 + 5 k2 r^4``, tangential ``1 + f``), makes it
    look that much closer: the pose solver puts it at depth ``Z (1 - g)`` on the ray
    through the distorted point. To first order the measured position moves by

        ``dp = -L (k1 r^2 + 2 k2 r^4) - a Z (2 k1 r^2 + 3 k2 r^4)``

    with ``a`` the optical axis, ``Z = (p - c) . a`` the depth and ``L = (p - c) - Z a`` the
    lateral offset from the axis (``r^2 = |L|^2 / Z^2``), all in the base frame. Limits: the
    depth a pose solver finds depends on how the marker is turned in the image (it reads
    the scale along the marker's least foreshortened direction, between the tangential and
    the radial magnification), and the orientation it finds changes too; both are left
    out (the marker's orientation on the flange is not known here), so on real or
    independently simulated data this term explains most, not all, of a distortion error.
    Unlike a camera scale, the error grows with the distance from the image centre, not
    with depth.

    ``axis`` (unit) and ``camera_mm`` (mm) in the base frame come as options or from the
    camera pose ``^cT_0`` (``--camera``, or the pose table's ``extra["T_c_0"]``, which the
    pipeline sets): ``bind`` reads it. ``order`` 1 fits ``k1``, 2 also ``k2``. Names:
    ``lens-distortion.k1``, ``lens-distortion.k2`` (dimensionless, on normalised image
    coordinates).
    """

    name = "lens-distortion"
    explanation = (
        "The camera's lens distortion is not fully calibrated: markers away from the image "
        "centre look closer (or farther) and nearer to (or farther from) the optical axis "
        "than they are, more so the farther they are from the centre."
    )
    has_pose_map = True

    def __init__(self, order=1, axis=None, camera_mm=None):
        self.order = order
        self.axis = axis
        self.camera_mm = camera_mm

    def _check(self):
        if self.order not in (1, 2):
            raise ValueError(f"order must be 1 or 2, got {self.order!r}")
        if self.axis is not None:
            unit(self.axis, "axis")
        check_camera_mm(self.camera_mm)

    def parameters(self, robot):
        self._check()
        return [Param(f"k{i}", "1", group="length",
                      description=f"residual radial distortion coefficient of r^{2 * i}")
                for i in range(1, self.order + 1)]

    def bind(self, robot, data):
        self._check()
        if self.axis is not None and self.camera_mm is not None:
            return self
        c, a = camera_of_data(
            data, "effect 'lens-distortion' needs the camera pose: give axis=ax+ay+az and "
            "camera_mm=x+y+z (base frame), or the camera pose T_c_0 (--camera)")
        return type(self)(order=self.order, axis=self.axis or a, camera_mm=self.camera_mm or c)

    def check_data(self, data):
        self._check()

    def _geometry(self, pos):
        """Axis a (3,), depth Z (n,), lateral L (n, 3) and r^2 (n,) of positions (n, 3)."""
        if self.axis is None or self.camera_mm is None:
            raise ValueError("lens-distortion has no camera (bind it to data or give axis and camera_mm)")
        a = unit(self.axis, "axis")
        rel = pos - np.asarray(self.camera_mm, dtype=float)
        Z = rel @ a
        Z = np.where(np.abs(Z) > 1e-9, Z, 1e-9)
        L = rel - Z[:, None] * a
        return a, Z, L, np.sum(L**2, axis=1) / Z**2

    def _dp(self, pos):
        """Derivatives (n, 3, order) of the measured position w.r.t. (k1, k2)."""
        a, Z, L, r2 = self._geometry(pos)
        cols = [-r2[:, None] * (L + 2.0 * Z[:, None] * a)]
        if self.order == 2:
            cols.append(-(r2**2)[:, None] * (2.0 * L + 3.0 * Z[:, None] * a))
        return np.stack(cols, axis=-1)

    def _position_jacobian(self, pos, p):
        """d(moved position)/d(position) (n, 3, 3) at parameters ``p``."""
        a, Z, L, r2 = self._geometry(pos)
        k1 = float(p[0])
        k2 = float(p[1]) if self.order == 2 else 0.0
        f, g = -(k1 * r2 + 2 * k2 * r2**2), 2 * k1 * r2 + 3 * k2 * r2**2  # lateral, depth factors
        fd, gd = -(k1 + 4 * k2 * r2), 2 * k1 + 6 * k2 * r2
        d_r2 = (2.0 / Z**2)[:, None] * (L - (r2 * Z)[:, None] * a)  # (n, 3)
        P = np.eye(3) - np.outer(a, a)
        vec = L * fd[:, None] - (Z * gd)[:, None] * a  # (n, 3)
        return (np.eye(3) + f[:, None, None] * P + vec[:, :, None] * d_r2[:, None, :]
                - g[:, None, None] * np.outer(a, a))

    def map_pose(self, robot, data, p, T):
        out = np.array(T, dtype=float, copy=True)
        out[:, :3, 3] = T[:, :3, 3] + self._dp(T[:, :3, 3]) @ np.asarray(p, dtype=float)
        return out

    def map_pose_jacobian(self, robot, data, p, T):
        dp = self._dp(T[:, :3, 3])
        out = np.zeros((T.shape[0], 6, dp.shape[-1]))
        out[:, :3] = np.swapaxes(T[:, :3, :3], -1, -2) @ dp
        return out

    def map_twist(self, robot, data, p, T, J):
        R = T[:, :3, :3]
        A = np.swapaxes(R, -1, -2) @ self._position_jacobian(T[:, :3, 3], p) @ R
        out = np.array(J, copy=True)
        out[:, :3] = A @ J[:, :3]
        return out

    @classmethod
    def candidates(cls, robot, data):
        T_c_0 = getattr(data, "extra", {}).get("T_c_0")
        if T_c_0 is None:
            return []  # no camera pose: the lab cannot place the image centre
        c, a = camera_from_T_c_0(T_c_0)
        return [cls(order=o, axis=a, camera_mm=c) for o in (1, 2)]

    def refine(self, robot, data):
        return [] if self.order == 2 else [type(self)(order=2, axis=self.axis, camera_mm=self.camera_mm)]
