"""Coupling: joint-angle errors from products of two joints' normalised angles."""

from __future__ import annotations

import re

import numpy as np

from calib.effects.base import Effect, Param
from calib.effects.registry import register_effect
from calib.effects.support import as_tuple

_PAIR = re.compile(r"^\s*(\d+)\s*x\s*(\d+)\s*$")


def parse_pairs(pairs, k: int) -> list[tuple[int, int]]:
    """Pairs ``"3x4"`` (or ``(3, 4)``) -> sorted list of (a, b), a < b; None = adjacent."""
    if pairs is None:
        return [(j, j + 1) for j in range(1, k)]
    out = []
    for item in as_tuple(pairs):
        if isinstance(item, str):
            m = _PAIR.match(item)
            if not m:
                raise ValueError(f"pair '{item}' must look like 3x4")
            a, b = int(m.group(1)), int(m.group(2))
        else:
            a, b = (int(x) for x in item)
        if a == b or not (1 <= a <= k and 1 <= b <= k):
            raise ValueError(f"pair {a}x{b}: two different joints in 1..{k} needed")
        out.append((min(a, b), max(a, b)))
    if not out:
        raise ValueError("empty pair list")
    if len(set(out)) != len(out):
        raise ValueError(f"repeated pair in {pairs!r}")
    return sorted(out)


def pairs_value(pairs: list[tuple[int, int]]):
    names = [f"{a}x{b}" for a, b in sorted(set(pairs))]
    return names[0] if len(names) == 1 else tuple(names)


@register_effect
class Coupling(Effect):
    """``dth_a += c_ab,a x_a x_b`` and ``dth_b += c_ab,b x_a x_b`` for each pair (a, b).

    ``x`` are the normalised angles of eq. 3 (so the coefficients are in rad at the joint
    limits). ``pairs``: ``"3x4"`` or a list (``pairs=3x4+5x6``); default every adjacent
    pair. Names: ``coupling.q3xq4.j3_rad``, ``coupling.q3xq4.j4_rad``. The paper's
    Chebyshev term is a sum of functions of one angle each and cannot represent products.
    """

    name = "coupling"
    explanation = (
        "The flexibility of one joint depends on the angle of its neighbour (a hinge that "
        "bends differently when the perpendicular joint turns), giving an error that goes "
        "with the product of the two angles."
    )

    def __init__(self, pairs=None):
        self.pairs = pairs

    def parameters(self, robot):
        out = []
        for a, b in parse_pairs(self.pairs, robot.k):
            for j in (a, b):
                u = robot.joint_unit(j)
                out.append(Param(f"q{a}xq{b}.j{j}_{u}", u, group="theta",
                                 description=f"error of joint {j} per unit x{a}*x{b}"))
        return out

    def _terms(self, robot, data):
        pr = parse_pairs(self.pairs, robot.k)
        x = robot.normalised_angles(data.q_rad)
        prod = np.stack([x[:, a - 1] * x[:, b - 1] for a, b in pr], axis=1)  # (n, npairs)
        targets = np.array([j - 1 for a, b in pr for j in (a, b)])
        basis = np.repeat(prod, 2, axis=1)  # (n, 2*npairs), column order = parameters
        return targets, basis

    def mdh_offsets(self, robot, data, p):
        targets, basis = self._terms(robot, data)
        off = np.zeros((data.n, robot.k, 4))
        np.add.at(off[..., 2], (slice(None), targets), basis * p[None, :])
        return off

    def pose_jacobian(self, robot, data, p, J_mdh):
        targets, basis = self._terms(robot, data)
        return J_mdh[:, :, targets, 2] * basis[:, None, :]

    def joints_of(self, robot):
        return sorted({j for pr in parse_pairs(self.pairs, robot.k) for j in pr})

    @classmethod
    def candidates(cls, robot, data):
        return [cls(pairs=f"{a}x{b}") for a in range(1, robot.k + 1) for b in range(a + 1, robot.k + 1)]

    def merge(self, other):
        if type(other) is not type(self):
            raise ValueError(f"cannot merge '{self.spec()}' with '{other.spec()}'")
        if self.pairs is None or other.pairs is None:
            raise ValueError("merge coupling terms with explicit pairs")
        k = 10**6
        return type(self)(pairs=pairs_value(parse_pairs(self.pairs, k) + parse_pairs(other.pairs, k)))
