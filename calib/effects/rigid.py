"""A constant small rigid transform on one side of the measured pose (hand-eye, marker)."""

from __future__ import annotations

import numpy as np

from calib.effects.base import Effect, Param
from calib.effects.support import as_tuple, right_jacobian_so3
from calib.utils import se3

DOFS = ("tx", "ty", "tz", "rx", "ry", "rz")


def dofs_list(dofs) -> list[str]:
    ds = list(DOFS) if dofs is None else [str(d) for d in as_tuple(dofs)]
    bad = [d for d in ds if d not in DOFS]
    if bad or not ds:
        raise ValueError(f"dofs must be a non-empty list of {'+'.join(DOFS)}, got {dofs!r}")
    if len(set(ds)) != len(ds):
        raise ValueError(f"repeated dof in {dofs!r}")
    return [d for d in DOFS if d in ds]


def _dofs_value(ds):
    ds = [d for d in DOFS if d in ds]
    return None if len(ds) == 6 else (ds[0] if len(ds) == 1 else tuple(ds))


class RigidError(Effect):
    """A constant small rigid transform ``E = [R(w), v]`` (w rotation vector, rad; v mm)
    on one side of the measured pose; ``dofs`` selects which of its six components are
    parameters (the others stay zero)."""

    has_pose_map = True
    _frame_words = ""

    def __init__(self, dofs=None):
        self.dofs = dofs

    def parameters(self, robot):
        return [Param(f"{d}_{'mm' if d[0] == 't' else 'rad'}", "mm" if d[0] == "t" else "rad",
                      group="length" if d[0] == "t" else "alpha",
                      description=f"{'translation' if d[0] == 't' else 'rotation'} "
                                  f"{d[1]} {self._frame_words}")
                for d in dofs_list(self.dofs)]

    def _vw(self, p):
        full = np.zeros(6)
        full[[DOFS.index(d) for d in dofs_list(self.dofs)]] = p
        return full[:3], full[3:]

    def transform(self, p) -> np.ndarray:
        v, w = self._vw(np.asarray(p, dtype=float))
        return se3.make_T(se3.exp_so3(w), v)

    def _unit_twists(self, p) -> np.ndarray:
        """(6, P): the twist ``[dv, dw]`` of E's own frame change per parameter."""
        _, w = self._vw(np.asarray(p, dtype=float))
        Jr = right_jacobian_so3(w)
        cols = []
        for d in dofs_list(self.dofs):
            i = DOFS.index(d)
            c = np.zeros(6)
            if i < 3:
                c[i] = 1.0
            else:
                c[3:] = Jr[:, i - 3]
            cols.append(c)
        return np.array(cols).T

    def restrict(self, robot, keep):
        ds = [d for d in dofs_list(self.dofs) if f"{d}_{'mm' if d[0] == 't' else 'rad'}" in keep]
        return type(self)(dofs=_dofs_value(ds)) if ds else None

    def merge(self, other):
        if type(other) is not type(self):
            raise ValueError(f"cannot merge '{self.spec()}' with '{other.spec()}'")
        return type(self)(dofs=_dofs_value(set(dofs_list(self.dofs)) | set(dofs_list(other.dofs))))


def initial_transform_of(initial) -> np.ndarray:
    """The start transform ``T0`` (4, 4), mm, of a rigid effect's ``initial`` (x, y, z mm,
    rotation vector rad; identity when None, before ``bind``)."""
    if initial is None:
        return np.eye(4)
    v = np.asarray(initial, dtype=float)
    if v.shape != (6,) or not np.all(np.isfinite(v)):
        raise ValueError(f"initial must be 6 numbers (x, y, z mm, rotation vector rad), "
                         f"got {initial!r}")
    return se3.make_T(se3.exp_so3(v[3:]), v[:3])


def restricted_dofs(dofs, keep):
    """The ``dofs`` value of a rigid effect restricted to the parameter names in ``keep``
    (``t<axis>_mm``, ``r<axis>_rad``): None for all six, a name for one, a tuple for
    several; ``False`` when none is kept."""
    ds = [d for d in dofs_list(dofs) if f"{d}_{'mm' if d[0] == 't' else 'rad'}" in keep]
    if not ds:
        return False
    return None if len(ds) == 6 else ds[0] if len(ds) == 1 else tuple(ds)
