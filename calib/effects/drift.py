"""Drift: slow change of the joint zero offsets over the measurement session (thermal)."""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .base import Effect, Param
from .chebyshev import chebyshev_basis
from .registry import register_effect
from .support import JointAngleTerm, as_tuple, joint_list, joints_value

CLOCKS = ("auto", "time_s", "seq")


@register_effect
class Drift(JointAngleTerm, Effect):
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
        if self.clock not in CLOCKS:
            raise ValueError(f"clock must be one of {', '.join(CLOCKS)}, got {self.clock!r}")
        if self.t_scale is not None and not self.t_scale > 0:
            raise ValueError(f"t_scale must be positive, got {self.t_scale!r}")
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

    def _clock(self, data) -> str:
        if self.clock == "auto":
            return "time_s" if data.time_s is not None else "seq"
        return self.clock

    def check_data(self, data):
        if self._clock(data) == "time_s" and data.time_s is None:
            raise InputError(f"effect '{self.spec()}' needs the 'time_s' column", path=data.source)

    def times(self, data) -> np.ndarray:
        """Clock readings (n,) (s or seq units)."""
        return np.asarray(data.time_s if self._clock(data) == "time_s" else data.seq, dtype=float)

    def bind(self, robot, data):
        if self.clock != "auto" and self.t0 is not None and self.t_scale is not None:
            return self
        self.check_data(data)
        t = self.times(data)
        lo, hi = float(np.min(t)), float(np.max(t))
        t0 = self.t0 if self.t0 is not None else 0.5 * (lo + hi)
        ts = self.t_scale if self.t_scale is not None else (0.5 * (hi - lo) if hi > lo else 1.0)
        return type(self)(joints=self.joints, order=self.order, clock=self._clock(data),
                          t0=float(t0), t_scale=float(ts), channel=self.channel)

    def tau(self, data) -> np.ndarray:
        """Normalised session time (n,): -1 at the start, +1 at the end of the training data."""
        b = self if (self.t0 is not None and self.t_scale is not None) else self.bind(None, data)
        return (b.times(data) - b.t0) / b.t_scale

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
        t = np.asarray(data.time_s if data.time_s is not None else data.seq, dtype=float)
        if np.ptp(t) <= 0:
            return []
        return ([cls(joints=j, order=o) for j in range(1, robot.k + 1) for o in (1, 2)]
                + [cls(channel="length", order=o) for o in (1, 2)])

    def refine(self, robot, data):
        if self.order >= 6:
            return []
        return [type(self)(joints=self.joints, order=self.order + 1, clock=self.clock, t0=self.t0,
                           t_scale=self.t_scale, channel=self.channel)]

    def merge(self, other):
        if type(other) is not type(self) or (other.clock, other.t0, other.t_scale, other.channel) != (
                self.clock, self.t0, self.t_scale, self.channel):
            raise ValueError(f"cannot merge '{self.spec()}' with '{other.spec()}'")
        js = None
        if self.joints is not None and other.joints is not None:
            js = joints_value(as_tuple(self.joints) + as_tuple(other.joints))
        return type(self)(joints=js, order=max(self.order, other.order), clock=self.clock,
                          t0=self.t0, t_scale=self.t_scale, channel=self.channel)
