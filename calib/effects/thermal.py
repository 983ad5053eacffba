"""Thermal growth: one link's length changes over the session as it warms up."""

from __future__ import annotations

import numpy as np

from calib.effects.base import Effect, Param
from calib.effects.chebyshev import chebyshev_basis
from calib.effects.gravity import prismatic_joints
from calib.effects.registry import register_effect
from calib.effects.session import SessionClock, session_varies
from calib.effects.support import as_tuple, joint_list, joints_value

#: links shorter than this (mm) have no length to grow
MIN_LENGTH_MM = 1.0


def link_lengths(robot) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per joint: the length ``L = |(a, d)|`` (k,) mm of its fixed MDH offsets and the unit
    shares ``a / L``, ``d / L`` (a prismatic joint's ``d`` is its variable: only ``a``)."""
    a = np.asarray(robot.a_mm, dtype=float)
    d = np.where(prismatic_joints(robot), 0.0, np.asarray(robot.d_mm, dtype=float))
    L = np.hypot(a, d)
    safe = np.where(L > 0, L, 1.0)
    return L, a / safe, d / safe


@register_effect
class Thermal(SessionClock, Effect):
    """``dL_j = sum_o g_jo T_o(tau)``: the fixed length of joint j's link grows over the session.

    ``L_j = |(a_j, d_j)|`` is the length of the MDH offsets that place joint j (``a_j`` along
    the common normal from the previous axis, ``d_j`` along the axis); it grows by ``dL_j``
    mm, shared between ``a_j`` and ``d_j`` in proportion (an aluminium link of 300 mm grows
    by 0.07 mm per 10 K). ``tau`` is the normalised session time (see
    :class:`~calib.effects.session.SessionClock`), ``order`` 1 a linear growth, 2 and more a
    warm-up that levels off. Every listed joint gets its own growth (``joints``, default
    every joint with a length). Names ``thermal.j<j>.T<o>_mm``: for order 1, the growth from
    the middle to the end of the session. Unlike ``drift:channel=length`` (every link by
    the same relative amount), each link here grows on its own.
    """

    name = "thermal"
    explanation = (
        "A link expands as it warms up during the session (motors, electronics, sunlight): "
        "its length changes with the time of the measurement, so the error depends on when "
        "a configuration was measured and grows with how much of the arm that link moves."
    )
    needs = ("time_s",)
    cv_groups = "time"

    def __init__(self, joints=None, order=1, clock="auto", t0=None, t_scale=None):
        self.joints = joints
        self.order = order
        self.clock = clock
        self.t0 = t0
        self.t_scale = t_scale

    def _joints(self, robot) -> list[int]:
        if isinstance(self.order, bool) or not isinstance(self.order, int) or self.order < 1:
            raise ValueError(f"order must be a positive integer, got {self.order!r}")
        self._check_clock()
        L = link_lengths(robot)[0]
        if self.joints is None:
            return [j for j in range(1, robot.k + 1) if L[j - 1] >= MIN_LENGTH_MM]
        js = joint_list(self.joints, robot.k)
        short = [j for j in js if L[j - 1] < MIN_LENGTH_MM]
        if short:
            raise ValueError(f"joint {short[0]} has no link length to grow (a = d = 0)")
        return js

    def parameters(self, robot):
        return [Param(f"j{j}.T{o}_mm", "mm", group="length",
                      description=f"growth of the length of joint {j}'s link, Chebyshev T{o} of time")
                for j in self._joints(robot) for o in range(1, self.order + 1)]

    def joints_of(self, robot):
        return self._joints(robot)

    def _directions(self, robot) -> tuple[np.ndarray, np.ndarray]:
        """0-based joints (m,) and the MDH offsets (m, 4) of one mm of growth of each."""
        js = np.array(self._joints(robot)) - 1
        _, ua, ud = link_lengths(robot)
        U = np.zeros((js.size, 4))
        U[:, 1] = ua[js]
        U[:, 3] = ud[js]
        return js, U

    def mdh_offsets(self, robot, data, p):
        js, U = self._directions(robot)
        B = chebyshev_basis(self.tau(data), self.order)  # (n, order)
        growth = B @ p.reshape(js.size, self.order).T  # (n, m) mm
        off = np.zeros((data.n, robot.k, 4))
        off[:, js, :] = growth[:, :, None] * U[None]
        return off

    def pose_jacobian(self, robot, data, p, J_mdh):
        js, U = self._directions(robot)
        B = chebyshev_basis(self.tau(data), self.order)
        per_mm = np.einsum("nrmc,mc->nrm", J_mdh[:, :, js, :4], U)  # twist per mm of growth
        return (per_mm[:, :, :, None] * B[:, None, None, :]).reshape(data.n, 6, -1)

    @classmethod
    def candidates(cls, robot, data):
        if not session_varies(data):
            return []
        L = link_lengths(robot)[0]
        return [cls(joints=j, order=o) for j in range(1, robot.k + 1) if L[j - 1] >= MIN_LENGTH_MM
                for o in (1, 2)]

    def refine(self, robot, data):
        if self.order >= 4:
            return []
        return [type(self)(**{**self.get_params(), "order": self.order + 1})]

    def merge(self, other):
        if type(other) is not type(self) or not self.same_clock(other):
            raise ValueError(f"cannot merge '{self.spec()}' with '{other.spec()}'")
        js = None
        if self.joints is not None and other.joints is not None:
            js = joints_value(as_tuple(self.joints) + as_tuple(other.joints))
        return type(self)(joints=js, order=max(self.order, other.order), clock=self.clock,
                          t0=self.t0, t_scale=self.t_scale)

    def restrict(self, robot, keep):
        orders = range(1, self.order + 1)
        js = [j for j in self._joints(robot) if any(f"j{j}.T{o}_mm" in keep for o in orders)]
        return type(self)(**{**self.get_params(), "joints": joints_value(js)}) if js else None

    def describe(self, robot, values: dict, stderr: dict) -> str:
        """The growth of each link from the start to the end of the session."""
        L = link_lengths(robot)[0]
        parts = []
        for j in self._joints(robot):
            coef = np.array([values.get(f"thermal.j{j}.T{o}_mm", 0.0) for o in range(1, self.order + 1)])
            ends = chebyshev_basis(np.array([-1.0, 1.0]), self.order) @ coef
            se = stderr.get(f"thermal.j{j}.T1_mm")
            pm = f" +/- {2 * se:.3g}" if se is not None and np.isfinite(se) else ""
            grown = ends[1] - ends[0]
            parts.append(f"the link of joint {j} ({L[j - 1]:.1f} mm) grows by {grown:+.4f}{pm} mm from "
                         f"the start to the end of the session ({1e6 * grown / L[j - 1]:+.0f} ppm)")
        return "; ".join(parts)
