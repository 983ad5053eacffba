"""Lookup: an empirical correction table, for structure no physical effect explains."""

from __future__ import annotations

import re

import numpy as np

from calib.effects.base import Effect, Param
from calib.effects.registry import register_effect
from calib.effects.support import JointAngleTerm, as_tuple, joint_list, joints_value, previous_angles

_VAR = re.compile(r"^(q|dq)(\d+)$|^(time|load)$")
#: what a table may leave out (see :class:`Lookup`), least first
DROPS = ("none", "offset", "line")


def variable_values(robot, data, variable: str) -> np.ndarray:
    """Values (n,) of a lookup variable: ``q<i>`` commanded angle of joint i (rad),
    ``dq<i>`` its move from the previous configuration (rad, ``seq`` order), ``time``
    (``time_s``, else ``seq``), ``load`` (kg)."""
    m = _VAR.match(str(variable))
    if not m:
        raise ValueError(f"variable must be q<i>, dq<i>, time or load, got {variable!r}")
    if m.group(3) == "time":
        return np.asarray(data.time_s if data.time_s is not None else data.seq, dtype=float)
    if m.group(3) == "load":
        return np.asarray(data.load_kg, dtype=float)
    i = int(m.group(2))
    if not 1 <= i <= robot.k:
        raise ValueError(f"variable {variable}: joint {i} outside 1..{robot.k}")
    if m.group(1) == "q":
        return data.q_rad[:, i - 1]
    return data.q_rad[:, i - 1] - previous_angles(data)[:, i - 1]


def variable_words(variable: str) -> str:
    """The variable in words."""
    m = _VAR.match(str(variable))
    if m and m.group(1) == "q":
        return f"the angle of joint {m.group(2)}"
    if m and m.group(1) == "dq":
        return f"the move of joint {m.group(2)} from the previous configuration"
    return {"time": "the measurement time", "load": "the payload"}.get(str(variable), str(variable))


def hat_basis(x: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """Piecewise-linear interpolation weights (n, K) on sorted ``knots`` (clamped ends)."""
    x = np.clip(np.asarray(x, dtype=float), knots[0], knots[-1])
    i = np.clip(np.searchsorted(knots, x, side="right") - 1, 0, knots.size - 2)
    t = (x - knots[i]) / (knots[i + 1] - knots[i])
    B = np.zeros((x.size, knots.size))
    rows = np.arange(x.size)
    B[rows, i] = 1 - t
    B[rows, i + 1] = t
    return B


@register_effect
class Lookup(JointAngleTerm, Effect):
    """``dth_j = sum_l v_jl h_l(u)``: joint j's angle error as a piecewise-linear function
    of one variable ``u`` (``variable``: ``q5``, ``dq5``, ``time`` or ``load``, see
    :func:`variable_values`), with values ``lookup-<variable>.j<j>.k<l>_rad`` at ``knots``
    (fixed by ``bind`` at quantiles of the training data, ``n_knots`` of them).

    Not a physical effect: the model lab never suggests it, but uses it to localise
    structure the library cannot explain, and users may add it to absorb such structure
    empirically. Its label includes the variable, so several tables can coexist.

    ``drop`` leaves out what the paper's Chebyshev term already has (the tables of hat
    functions reproduce constants and straight lines exactly): ``"offset"`` fixes the first
    knot's value at zero (the joint's zero offset ``z0`` stays the Chebyshev term's),
    ``"line"`` fixes both end knots at zero (the straight line through the ends, the
    Chebyshev ``T1`` of the variable, too); the table then holds only what bends away from
    it. The diagnosis writes the ``drop`` a printed spec needs to be identifiable.
    """

    name = "lookup"
    explanation = (
        "An empirical correction table: the joint's angle error read off a piecewise-linear "
        "curve of one variable, for structure no physical effect of the library explains."
    )

    def __init__(self, joints=None, variable="q1", knots=None, n_knots=8, drop="none"):
        self.joints = joints
        self.variable = variable
        self.knots = knots
        self.n_knots = n_knots
        self.drop = drop

    @property
    def label(self) -> str:
        return f"lookup-{self.variable}"

    def _check(self, robot):
        if not _VAR.match(str(self.variable)):
            raise ValueError(f"variable must be q<i>, dq<i>, time or load, got {self.variable!r}")
        n = self.n_knots
        if isinstance(n, bool) or not isinstance(n, int) or n < 2:
            raise ValueError(f"n_knots must be an integer >= 2, got {n!r}")
        if self.knots is not None:
            kn = np.asarray(as_tuple(self.knots), dtype=float)
            if kn.size < 2 or not np.all(np.diff(kn) > 0):
                raise ValueError("knots must be at least two increasing numbers")
        if self.drop not in DROPS:
            raise ValueError(f"drop must be one of {', '.join(DROPS)}, got {self.drop!r}")
        if self.drop == "line" and self._n() < 3:
            raise ValueError("drop=line needs at least three knots")
        return joint_list(self.joints, robot.k)

    def _n(self) -> int:
        return len(as_tuple(self.knots)) if self.knots is not None else self.n_knots

    def _kept(self) -> list[int]:
        """Knot indices whose values are parameters (``drop`` fixes the others at zero)."""
        n = self._n()
        return {"none": list(range(n)), "offset": list(range(1, n)), "line": list(range(1, n - 1))}[self.drop]

    def parameters(self, robot):
        return [Param(f"j{j}.k{i}_{robot.joint_unit(j)}", robot.joint_unit(j), group="theta",
                      description=f"joint {j} error at knot {i} of {variable_words(self.variable)}")
                for j in self._check(robot) for i in self._kept()]

    def bind(self, robot, data):
        if self.knots is not None:
            return self
        self._check(robot)
        u = variable_values(robot, data, self.variable)
        kn = np.unique(np.round(np.quantile(u, np.linspace(0, 1, self.n_knots)), 12))
        if kn.size < 2:
            kn = np.array([kn[0] - 1.0, kn[0] + 1.0])
        return type(self)(joints=self.joints, variable=self.variable,
                          knots=tuple(float(v) for v in kn), n_knots=int(kn.size), drop=self.drop)

    def _basis(self, robot, data):
        js = np.array(self._check(robot)) - 1
        b = self if self.knots is not None else self.bind(robot, data)
        B = hat_basis(variable_values(robot, data, self.variable), np.asarray(b.knots, dtype=float))
        if B.shape[1] != self._n():  # unbound table whose data-quantiles collapsed
            B = np.pad(B, ((0, 0), (0, self._n() - B.shape[1])))
        B = B[:, self._kept()]
        return js, np.broadcast_to(B[:, None, :], (data.n, js.size, B.shape[1]))

    @classmethod
    def candidates(cls, robot, data):
        return []

    def refine(self, robot, data):
        """A two-knot table is a hinge (a change of slope at its first knot): move it."""
        kn = as_tuple(self.knots)
        if len(kn) != 2:
            return []
        span = kn[1] - kn[0]
        out = []
        for step in (-0.12, -0.06, -0.03, 0.03, 0.06, 0.12):
            q0 = kn[0] + step * max(span, 0.1)
            if q0 < kn[1]:
                out.append(type(self)(joints=self.joints, variable=self.variable,
                                      knots=(round(float(q0), 6), kn[1]), n_knots=2, drop=self.drop))
        return out

    def merge(self, other):
        if type(other) is not type(self) or (other.variable, other.knots, other.n_knots, other.drop) != (
                self.variable, self.knots, self.n_knots, self.drop):
            raise ValueError(f"cannot merge '{self.spec()}' with '{other.spec()}'")
        js = None
        if self.joints is not None and other.joints is not None:
            js = joints_value(as_tuple(self.joints) + as_tuple(other.joints))
        return type(self)(joints=js, variable=self.variable, knots=self.knots, n_knots=self.n_knots,
                          drop=self.drop)

    def with_drop(self, drop: str) -> Lookup:
        """The same table with another ``drop``."""
        return type(self)(joints=self.joints, variable=self.variable, knots=self.knots,
                          n_knots=self.n_knots, drop=drop)

