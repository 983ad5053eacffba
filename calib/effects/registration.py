"""Registration: the unknown pose of the measuring frame (tracker, motion capture) in the base."""

from __future__ import annotations

import numpy as np

from calib.effects.handeye import HandEye
from calib.effects.point_frames import initial_point_frames
from calib.effects.registry import register_effect
from calib.effects.rigid import dofs_list
from calib.utils import se3
from calib.utils.errors import InputError


@register_effect
class Registration(HandEye):
    """Pose of the measuring frame relative to the robot base, for point rows:
    ``y = T_meas_base E T_base_K t``, with ``T_meas_base = T0 E``: ``T0`` the closed-form
    start fixed by ``bind`` (``initial``: x, y, z mm and a rotation vector, rad) and ``E`` a
    rigid correction in base axes (``registration.tx_mm ... registration.rz_rad``).

    The registration is the gauge of point measurements: it absorbs everything that moves
    the whole arm rigidly, for example the zero of a first joint whose axis is the base's
    vertical (a lift or a yaw joint). The identifiable reduction (``calibrate`` with a
    point table) drops those joint parameters and the identifiability report names them.
    Pose rows (measured in the base frame) are not moved.
    """

    name = "registration"
    explanation = (
        "The measuring system (motion capture, laser tracker) sees the points in its own "
        "frame, whose pose relative to the robot base is unknown and estimated with the robot."
    )
    _frame_words = "of the measuring frame's registration (base axes)"
    needs = ("point",)

    def __init__(self, dofs=None, initial=None):
        self.dofs = dofs
        self.initial = initial

    def check_data(self, data) -> None:
        if not np.any(data.is_point):
            raise InputError(f"effect '{self.name}' needs point rows (a point table)",
                             path=data.source)

    def bind(self, robot, data):
        if self.initial is not None:
            return self
        self.check_data(data)
        T0, _ = initial_point_frames(robot, data)
        start = np.r_[T0[:3, 3], se3.log_so3(T0[:3, :3])]
        return type(self)(dofs=self.dofs, initial=tuple(round(float(v), 12) for v in start))

    def initial_transform(self) -> np.ndarray:
        """``T0`` (4, 4), mm (identity before ``bind``)."""
        if self.initial is None:
            return np.eye(4)
        v = np.asarray(self.initial, dtype=float)
        if v.shape != (6,) or not np.all(np.isfinite(v)):
            raise ValueError(f"initial must be 6 numbers (x, y, z mm, rotation vector rad), "
                             f"got {self.initial!r}")
        return se3.make_T(se3.exp_so3(v[3:]), v[:3])

    def T_meas_base(self, p) -> np.ndarray:
        """The registration ``T_meas_base`` (4, 4) at parameters ``p``."""
        return self.initial_transform() @ self.transform(p)

    def map_pose(self, robot, data, p, T):
        out = np.array(T, dtype=float, copy=True)
        rows = data.is_point
        out[rows] = self.T_meas_base(p) @ T[rows]
        return out

    def map_pose_jacobian(self, robot, data, p, T):
        J = super().map_pose_jacobian(robot, data, p, T)
        J[~data.is_point] = 0.0
        return J

    @classmethod
    def candidates(cls, robot, data):
        return []

    def restrict(self, robot, keep):
        ds = [d for d in dofs_list(self.dofs) if f"{d}_{'mm' if d[0] == 't' else 'rad'}" in keep]
        if not ds:
            return None
        return type(self)(dofs=None if len(ds) == 6 else ds[0] if len(ds) == 1 else tuple(ds),
                          initial=self.initial)

    def merge(self, other):
        raise ValueError("the registration appears once")
