"""Tool frame: the unknown pose of the measured tool frame C on the last link, for pose rows
measured in a measuring frame (a camera on the flange, a motion-capture body on the hand)."""

from __future__ import annotations

import numpy as np

from calib.effects.pose_frames import initial_pose_frames, rotvec_xyz
from calib.effects.registry import register_effect
from calib.effects.rigid import RigidError, dofs_list, initial_transform_of, restricted_dofs
from calib.utils import se3
from calib.utils.errors import InputError


@register_effect
class ToolFrame(RigidError):
    """Pose ``T_K_C`` of the tool frame C in the measured frame K, for the pose rows measured
    in the measuring frame (``data.is_measuring_pose``): ``T_M_C = T_M_base T_base_K T_K_C``,
    with ``T_K_C = T0 E``: ``T0`` the closed-form start fixed by ``bind`` (``initial``:
    x, y, z mm and a rotation vector, rad; :mod:`calib.effects.pose_frames`) and ``E`` a
    rigid correction in frame C axes (``tool-frame.tx_mm ... tool-frame.rz_rad``). The
    ``registration`` is the other side. Other rows are not moved.

    A rotation of the last joint about its own axis and a translation along it are absorbed
    by it (the identifiable reduction drops those joint parameters).
    """

    name = "tool-frame"
    explanation = (
        "The measured frame (a camera, a motion-capture body) sits at an unknown pose on the "
        "hand, estimated with the robot."
    )
    _frame_words = "of the tool frame on the hand (tool-frame axes)"
    needs = ("point",)  # pose rows in the measuring frame come in point tables

    def __init__(self, dofs=None, initial=None):
        self.dofs = dofs
        self.initial = initial

    def check_data(self, data) -> None:
        if not np.any(data.is_measuring_pose):
            raise InputError(f"effect '{self.name}' needs pose rows in the measuring frame "
                             "(a point table with frame=measuring)", path=data.source)

    def bind(self, robot, data):
        if self.initial is not None:
            return self
        self.check_data(data)
        _, Y = initial_pose_frames(robot, data)
        return type(self)(dofs=self.dofs, initial=rotvec_xyz(Y))

    def initial_transform(self) -> np.ndarray:
        """``T0`` (4, 4), mm (identity before ``bind``)."""
        return initial_transform_of(self.initial)

    def T_K_C(self, p) -> np.ndarray:
        """The tool frame ``T_K_C`` (4, 4) at parameters ``p``."""
        return self.initial_transform() @ self.transform(p)

    def map_pose(self, robot, data, p, T):
        out = np.array(T, dtype=float, copy=True)
        rows = data.is_measuring_pose
        out[rows] = T[rows] @ self.T_K_C(p)
        return out

    def map_pose_jacobian(self, robot, data, p, T):
        E = self.transform(p)
        C = self._unit_twists(p)
        Ad = se3.adjoint(se3.inv(E))
        J = np.zeros((T.shape[0], 6, C.shape[1]))
        rows = data.is_measuring_pose
        for c, d in enumerate(dofs_list(self.dofs)):
            J[rows, :, c] = Ad @ C[:, c] if d[0] == "t" else C[:, c]
        return J

    def map_twist(self, robot, data, p, T, J):
        out = np.array(J, dtype=float, copy=True)
        rows = data.is_measuring_pose
        Ad = se3.adjoint(se3.inv(self.T_K_C(p)))
        out[rows] = np.einsum("ab,nbm->nam", Ad, J[rows])
        return out

    @classmethod
    def candidates(cls, robot, data):
        return []

    def restrict(self, robot, keep):
        ds = restricted_dofs(self.dofs, keep)
        return None if ds is False else type(self)(dofs=ds, initial=self.initial)

    def merge(self, other):
        raise ValueError("the tool frame appears once")
