"""Harmonic: a periodic error in one joint's own angle (gear transmission, eccentricity)."""

from __future__ import annotations

import numpy as np

from calib.effects.base import Effect, Param, ShapeStep
from calib.effects.registry import register_effect
from calib.effects.support import JointAngleTerm, as_tuple, fmt_num, joint_list, joints_value

#: harmonic numbers (cycles per joint revolution) the model lab scans on every joint
SCAN_HARMONICS = tuple(range(1, 33))
#: decimals a fitted harmonic number keeps in the spec (0.001 cycles per revolution)
CYCLES_DECIMALS = 3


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
    #: the model lab takes a harmonic whose fit its model mimics up to this share (the
    #: default is 0.99): a low harmonic over a limited range is mostly the joint's
    #: Chebyshev term, and the part left can still be what brings the fit to the floor
    #: (the held-out check decides; the amplitude is that of the part left)
    max_absorption = 0.999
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

    def shape_columns(self, robot, p):
        """The harmonic numbers as shape options: an effect whose parameters are changes of
        each harmonic number (cycles per revolution), with the joint-angle change they cause
        at this term's amplitudes ``p`` (rad). The model lab fits the numbers by
        Gauss-Newton jointly with the amplitudes, from the best value of its grid."""
        return HarmonicRate(self, np.asarray(p, dtype=float))

    def shape_step(self, robot, delta):
        """This effect with its harmonic numbers moved by ``delta`` (cycles per revolution,
        one per harmonic), rounded to :data:`CYCLES_DECIMALS` for the spec; ValueError when
        a number would not stay positive."""
        h = np.round(self._h() + np.asarray(delta, dtype=float).reshape(-1), CYCLES_DECIMALS)
        if np.any(h <= 0):
            raise ValueError(f"harmonic numbers must stay positive, got {h.tolist()}")
        hs = tuple(float(x) for x in h)
        return type(self)(joints=self.joints, harmonics=hs[0] if len(hs) == 1 else hs)

    def rate_basis(self, robot, data, p) -> tuple[np.ndarray, np.ndarray]:
        """0-based joints (m,) and the derivative (n, m, H) of each joint's angle error (rad)
        with respect to each harmonic number (cycles per revolution) at amplitudes ``p``:
        ``d/dh [a sin(h q) + b cos(h q)] = q (a cos(h q) - b sin(h q))``."""
        js = np.array(joint_list(self.joints, robot.k)) - 1
        h = self._h()
        ab = np.asarray(p, dtype=float).reshape(js.size, h.size, 2)
        q = data.q_rad[:, js, None]  # (n, m, 1)
        hq = q * h[None, None, :]
        return js, q * (ab[None, :, :, 0] * np.cos(hq) - ab[None, :, :, 1] * np.sin(hq))

    def merge(self, other):
        if type(other) is not type(self):
            raise ValueError(f"cannot merge '{self.spec()}' with '{other.spec()}'")
        js = None
        if self.joints is not None and other.joints is not None:
            js = joints_value(as_tuple(self.joints) + as_tuple(other.joints))
        hs = tuple(sorted(set(as_tuple(self.harmonics)) | set(as_tuple(other.harmonics))))
        return type(self)(joints=js, harmonics=hs[0] if len(hs) == 1 else hs)


class HarmonicRate(ShapeStep):
    """Changes of a harmonic term's numbers (not a model term: the model lab's shape fit
    uses its columns). One parameter per harmonic number, ``h<h>_cycles`` (cycles per
    revolution; shared by every joint of the term); the joint-angle change it causes is
    :meth:`Harmonic.rate_basis` at the term's amplitudes."""

    name = "harmonic-rate"
    explanation = "Changes of the number of cycles per revolution of a harmonic term."

    def parameters(self, robot):
        return [Param(f"h{fmt_num(h)}_cycles", "cycles/rev", group="theta",
                      description=f"change of the harmonic number {h:g}") for h in self.term._h()]

    def pose_jacobian(self, robot, data, p, J_mdh):
        js, D = self.term.rate_basis(robot, data, self.p)  # (n, m, H)
        return np.einsum("nrm,nmh->nrh", J_mdh[:, :, js, 2], D)
