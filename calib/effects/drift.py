"""Drift: slow change of the joint zero offsets over the measurement session (thermal)."""

from __future__ import annotations

import numpy as np

from calib.effects.base import Effect, Param
from calib.effects.chebyshev import chebyshev_basis
from calib.effects.registry import register_effect
from calib.effects.session import SessionClock, session_varies
from calib.effects.support import JointAngleTerm, as_tuple, joint_list, joints_value


@register_effect
class Drift(SessionClock, JointAngleTerm, Effect):
    """``dth_j = sum_o d_jo T_o(tau)``, ``tau = (t - t0) / t_scale`` (Chebyshev in time).

    ``channel="length"`` instead drifts the link lengths: every ``a_i`` and ``d_i`` of the
    selected joints (default all) grows by the same relative amount ``sum_o s_o T_o(tau)``
    (thermal expansion of the links; ``drift.length_T<o>``, dimensionless).

    ``clock``: ``"time_s"`` (the table's ``time_s`` column), ``"seq"`` (measurement order)
    or ``"auto"`` (time_s when present). ``bind`` fixes the clock and maps the training
    session to ``tau`` in [-1, 1] (``t0`` its middle, ``t_scale`` half its length, in the
    clock's unit); later data are extrapolated with the same origin. ``order`` 1 is a
    linear drift, 2 adds curvature (warm-up that levels off). Names: ``drift.j<j>.T<o>_rad``
    (the error at the end of the session relative to its middle, for order 1).
    """

    name = "drift"
    explanation = (
        "The joint zero offsets creep during the session, typically as motors and gears "
        "warm up: the error depends on when a configuration was measured, not on where."
    )
    needs = ("time_s",)
    cv_groups = "time"

    def __init__(self, joints=None, order=1, clock="auto", t0=None, t_scale=None, channel="theta"):
        self.joints = joints
        self.order = order
        self.clock = clock
        self.t0 = t0
        self.t_scale = t_scale
        self.channel = channel

    def _check(self, robot):
        if isinstance(self.order, bool) or not isinstance(self.order, int) or self.order < 1:
            raise ValueError(f"order must be a positive integer, got {self.order!r}")
        self._check_clock()
        if self.channel not in ("theta", "length"):
            raise ValueError(f"channel must be theta or length, got {self.channel!r}")
        return joint_list(self.joints, robot.k)

    def parameters(self, robot):
        js = self._check(robot)
        if self.channel == "length":
            return [Param(f"length_T{o}", "1", group="length",
                          description=f"relative growth of the link lengths, Chebyshev T{o} of time")
                    for o in range(1, self.order + 1)]
        return [Param(f"j{j}.T{o}_{robot.joint_unit(j)}", robot.joint_unit(j), group="theta",
                      description=f"drift of joint {j}'s zero, Chebyshev T{o} of session time")
                for j in js for o in range(1, self.order + 1)]

    def joints_of(self, robot):
        return [] if self.channel == "length" else joint_list(self.joints, robot.k)

    def _basis(self, robot, data):
        js = np.array(self._check(robot)) - 1
        B = chebyshev_basis(self.tau(data), self.order)  # (n, order)
        return js, np.broadcast_to(B[:, None, :], (data.n, js.size, self.order))

    def _length_basis(self, robot, data):
        js = np.array(self._check(robot)) - 1
        B = chebyshev_basis(self.tau(data), self.order)  # (n, order)
        L = np.zeros((robot.k, 4))
        L[js, 1] = robot.a_mm[js]
        # the fixed d of a revolute joint is column 3, the zero of a prismatic one column 2
        L[js, np.where(robot.prismatic[js], 2, 3)] = robot.d_mm[js]
        return B, L

    def mdh_offsets(self, robot, data, p):
        if self.channel == "length":
            B, L = self._length_basis(robot, data)
            return (B @ p)[:, None, None] * L[None]
        return super().mdh_offsets(robot, data, p)

    def pose_jacobian(self, robot, data, p, J_mdh):
        if self.channel == "length":
            B, L = self._length_basis(robot, data)
            col = np.einsum("nrkc,kc->nr", J_mdh[..., :4], L)  # twist per unit relative growth
            return col[:, :, None] * B[:, None, :]
        return super().pose_jacobian(robot, data, p, J_mdh)

    @classmethod
    def candidates(cls, robot, data):
        if not session_varies(data):
            return []
        return ([cls(joints=j, order=o) for j in range(1, robot.k + 1) for o in (1, 2)]
                + [cls(channel="length", order=o) for o in (1, 2)])

    def refine(self, robot, data):
        if self.order >= 6:
            return []
        return [type(self)(joints=self.joints, order=self.order + 1, clock=self.clock, t0=self.t0,
                           t_scale=self.t_scale, channel=self.channel)]

    def merge(self, other):
        if type(other) is not type(self) or not self.same_clock(other) or other.channel != self.channel:
            raise ValueError(f"cannot merge '{self.spec()}' with '{other.spec()}'")
        js = None
        if self.joints is not None and other.joints is not None:
            js = joints_value(as_tuple(self.joints) + as_tuple(other.joints))
        return type(self)(joints=js, order=max(self.order, other.order), clock=self.clock,
                          t0=self.t0, t_scale=self.t_scale, channel=self.channel)
