"""Registration: the unknown pose of the measuring frame (tracker, motion capture) in the base."""

from __future__ import annotations

import numpy as np

from calib.effects.base import Param
from calib.effects.handeye import HandEye
from calib.effects.point_frames import initial_point_frames
from calib.effects.pose_frames import initial_pose_frames
from calib.effects.registry import register_effect
from calib.effects.rigid import dofs_list, initial_transform_of, restricted_dofs
from calib.utils import se3
from calib.utils.errors import InputError


@register_effect
class Registration(HandEye):
    """Pose of the measuring frame relative to the robot base, for point rows and for pose
    rows measured in the measuring frame (``data.is_measuring_pose``, with the
    ``tool-frame`` on the other side): ``y = T_meas_base T_base_K t``, with
    ``T_meas_base = T0 E``: ``T0`` the closed-form start fixed by ``bind`` (``initial``:
    x, y, z mm and a rotation vector, rad) and ``E`` a rigid correction in base axes
    (``registration.tx_mm ... registration.rz_rad``).

    The registration is the gauge of point measurements: it absorbs everything that moves
    the whole arm rigidly, for example the zero of a first joint whose axis is the base's
    vertical (a lift or a yaw joint). The identifiable reduction (``calibrate`` with a
    point table) drops those joint parameters and the identifiability report names them.
    ``scale=true`` adds ``registration.scale`` (dimensionless): the measured positions are
    ``1 + scale`` times the true ones in the measuring frame (a board whose square size is
    off, a motion-capture system whose length calibration is off); orientations are not
    scaled. Pose rows measured in the base frame are not moved. The closed-form start comes from
    the point rows when there are any, else from the measuring-frame pose rows
    (:func:`~calib.effects.pose_frames.initial_pose_frames`).
    """

    name = "registration"
    explanation = (
        "The measuring system (motion capture, laser tracker) sees the points in its own "
        "frame, whose pose relative to the robot base is unknown and estimated with the robot."
    )
    _frame_words = "of the measuring frame's registration (base axes)"
    needs = ("point",)

    def __init__(self, dofs=None, initial=None, scale=False):
        self.dofs = dofs
        self.initial = initial
        self.scale = scale

    def parameters(self, robot):
        out = super().parameters(robot)
        if self._scaled():
            out.append(Param("scale", "1", group="length",
                             description="relative length error of the measuring system "
                                         "(1e-3 = 1 mm per m)"))
        return out

    def _scaled(self) -> bool:
        if self.scale not in (True, False, "true", "false", 0, 1):
            raise ValueError(f"scale must be true or false, got {self.scale!r}")
        return self.scale in (True, "true", 1)

    def _split(self, p):
        """(rigid-correction parameters, 1 + scale)."""
        p = np.asarray(p, dtype=float)
        nd = len(dofs_list(self.dofs))
        return p[:nd], 1.0 + (float(p[nd]) if self._scaled() else 0.0)

    def check_data(self, data) -> None:
        if not np.any(data.is_point | data.is_measuring_pose):
            raise InputError(f"effect '{self.name}' needs point rows or pose rows in the "
                             "measuring frame (a point table)", path=data.source)

    def bind(self, robot, data):
        if self.initial is not None:
            return self
        self.check_data(data)
        if np.any(data.is_point):
            T0, _ = initial_point_frames(robot, data)
        else:
            T0, _ = initial_pose_frames(robot, data)
        start = np.r_[T0[:3, 3], se3.log_so3(T0[:3, :3])]
        return type(self)(dofs=self.dofs, initial=tuple(round(float(v), 12) for v in start),
                          scale=self.scale)

    def initial_transform(self) -> np.ndarray:
        """``T0`` (4, 4), mm (identity before ``bind``)."""
        return initial_transform_of(self.initial)

    def T_meas_base(self, p) -> np.ndarray:
        """The rigid registration ``T_meas_base`` (4, 4) at parameters ``p`` (without the
        scale: see :meth:`scale_factor`)."""
        return self.initial_transform() @ self.transform(self._split(p)[0])

    def scale_factor(self, p) -> float:
        """``1 + scale`` (1 without ``scale=true``)."""
        return self._split(p)[1]

    def map_pose(self, robot, data, p, T):
        out = np.array(T, dtype=float, copy=True)
        rows = data.is_point | data.is_measuring_pose
        out[rows] = self.T_meas_base(p) @ T[rows]
        out[rows, :3, 3] *= self.scale_factor(p)
        return out

    def map_pose_jacobian(self, robot, data, p, T):
        rigid, f = self._split(p)
        rows = data.is_point | data.is_measuring_pose
        J = np.zeros((T.shape[0], 6, np.asarray(p).size))
        nd = rigid.size
        J[:, :, :nd] = super().map_pose_jacobian(robot, data, rigid, T)
        J[:, :3, :nd] *= f  # positions scaled, orientations not
        if self._scaled():
            pre = self.T_meas_base(p) @ T  # before the scale
            J[:, :3, nd] = np.einsum("nji,nj->ni", pre[:, :3, :3], pre[:, :3, 3])
        J[~rows] = 0.0
        return J

    def map_twist(self, robot, data, p, T, J):
        f = self.scale_factor(p)
        if f == 1.0:
            return J
        out = np.array(J, dtype=float, copy=True)
        rows = data.is_point | data.is_measuring_pose
        out[rows, :3] *= f
        return out

    @classmethod
    def candidates(cls, robot, data):
        return []

    def restrict(self, robot, keep):
        ds = restricted_dofs(self.dofs, keep)
        if ds is False:
            return None
        return type(self)(dofs=ds, initial=self.initial,
                          scale=self._scaled() and "scale" in keep)

    def merge(self, other):
        raise ValueError("the registration appears once")
