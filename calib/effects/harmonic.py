"""Harmonic: a periodic error in one joint's own angle (gear transmission, eccentricity)."""

from __future__ import annotations

import numpy as np

from calib.effects.base import Effect, Param
from calib.effects.registry import register_effect
from calib.effects.support import JointAngleTerm, as_tuple, fmt_num, joint_list, joints_value

#: harmonic numbers (cycles per joint revolution) the model lab scans on every joint
SCAN_HARMONICS = tuple(range(1, 33))


@register_effect
class Harmonic(JointAngleTerm, Effect):
    """``dth_j = sum_h [a_jh sin(h q_j) + b_jh cos(h q_j)]`` in the commanded angle q_j.

    ``harmonics`` are cycles per joint revolution (positive numbers, not necessarily
    integers: a gear stage with ratio 1:N gives h = N; an eccentric encoder h = 1). For a
    prismatic joint (q in mm) they are cycles per 2*pi mm: a lead screw of pitch P mm has
    h = 2*pi / P.
    Every listed joint gets every listed harmonic. Names: ``harmonic.j<j>.h<h>_sin_rad``,
    ``harmonic.j<j>.h<h>_cos_rad``. Low harmonics over a limited joint range look like the
    Chebyshev term of the joint's own angle, which absorbs them (the lab reports that).
    """

    search_dof = 1
    name = "harmonic"
    explanation = (
        "A periodic error in the joint's own angle, repeating a whole number of times per "
        "revolution: transmission error of a gear stage, or an encoder mounted off-centre."
    )

    def __init__(self, joints=None, harmonics=(1, 2)):
        self.joints = joints
        self.harmonics = harmonics

    def _h(self) -> np.ndarray:
        hs = as_tuple(self.harmonics)
        if not hs:
            raise ValueError("harmonics must list at least one harmonic number")
        for h in hs:
            if isinstance(h, bool) or not isinstance(h, int | float) or not h > 0:
                raise ValueError(f"harmonic numbers must be positive, got {h!r}")
        if len(set(hs)) != len(hs):
            raise ValueError(f"repeated harmonic number in {hs}")
        return np.array(hs, dtype=float)

    def parameters(self, robot):
        out = []
        for j in joint_list(self.joints, robot.k):
            for h in self._h():
                for f in ("sin", "cos"):
                    u = robot.joint_unit(j)
                    out.append(Param(f"j{j}.h{fmt_num(h)}_{f}_{u}", u, group="theta",
                                     description=f"{f} of {h:g} x angle of joint {j}"))
        return out

    def _basis(self, robot, data):
        js = np.array(joint_list(self.joints, robot.k)) - 1
        hq = data.q_rad[:, js, None] * self._h()[None, None, :]  # (n, m, H)
        B = np.stack([np.sin(hq), np.cos(hq)], axis=-1)  # (n, m, H, 2)
        return js, B.reshape(data.n, js.size, -1)

    @classmethod
    def candidates(cls, robot, data):
        return [cls(joints=j, harmonics=h) for j in range(1, robot.k + 1) for h in SCAN_HARMONICS]

    def shape_scan(self, robot, data):
        """Harmonic numbers 0.25-8 by 0.125 and 9-32: how many cycles per revolution the
        data support (a low harmonic over a limited joint range is mostly the Chebyshev
        term's, and what is left looks alike for many numbers)."""
        if len(as_tuple(self.harmonics)) != 1:
            return None
        grid = np.concatenate([np.arange(0.25, 8.0 + 1e-9, 0.125), np.arange(9.0, 33.0)])
        return "harmonics", [(float(h), type(self)(joints=self.joints, harmonics=float(h))) for h in grid]

    def refine(self, robot, data):
        hs = as_tuple(self.harmonics)
        if len(hs) != 1:
            return []
        h = float(hs[0])
        return [type(self)(joints=self.joints, harmonics=round(h + d, 4))
                for d in (-0.5, -0.25, -0.125, 0.125, 0.25, 0.5) if h + d > 0]

    def merge(self, other):
        if type(other) is not type(self):
            raise ValueError(f"cannot merge '{self.spec()}' with '{other.spec()}'")
        js = None
        if self.joints is not None and other.joints is not None:
            js = joints_value(as_tuple(self.joints) + as_tuple(other.joints))
        hs = tuple(sorted(set(as_tuple(self.harmonics)) | set(as_tuple(other.harmonics))))
        return type(self)(joints=js, harmonics=hs[0] if len(hs) == 1 else hs)
