"""Tool points: where the measured points (markers, SMR nests) sit on the last link."""

from __future__ import annotations

import numpy as np

from calib.effects.base import Effect, Param
from calib.effects.point_frames import initial_point_frames, point_ids
from calib.effects.registry import register_effect
from calib.effects.support import as_tuple
from calib.utils import se3
from calib.utils.errors import InputError


def _check_id(pid: str) -> str:
    pid = str(pid)
    if not pid or not all(c.isalnum() or c in "-_" for c in pid):
        raise ValueError(f"point ids must be words of letters, digits, - or _, got {pid!r}")
    return pid


@register_effect
class ToolPoints(Effect):
    """Position ``t_i`` (mm, in the measured frame K) of every measured tool point:
    ``y = T_meas_base T_base_K t_i`` for the rows of point ``i``. ``points`` (the ids) and
    ``initial`` (their closed-form start, 3 numbers per point, mm) are fixed by ``bind``; the
    parameters ``tool-points.p<id>.x_mm, ...y_mm, ...z_mm`` are corrections to it.

    A rotation of the last joint about its own axis only turns the tool points about it,
    so its zero offset is absorbed by them (the identifiable reduction drops it).
    """

    name = "tool-points"
    explanation = (
        "The measured points (markers of a rigid body, tracker nests) sit at unknown places on "
        "the hand, estimated with the robot."
    )
    has_pose_map = True
    needs = ("point",)

    def __init__(self, points=None, initial=None):
        # ids are text even when a spec spells them as numbers (points=1+2)
        self.points = None if points is None else (
            str(points) if not isinstance(points, tuple | list) else tuple(str(p) for p in points))
        self.initial = initial

    def _ids(self) -> list[str]:
        if self.points is None:
            raise ValueError("tool-points: the point ids are unknown before bind (points=1+2)")
        ids = [_check_id(p) for p in as_tuple(self.points)]
        if len(set(ids)) != len(ids):
            raise ValueError(f"repeated point id in {self.points!r}")
        return ids

    def parameters(self, robot):
        return [Param(f"p{i}.{c}_mm", "mm", group="length",
                      description=f"{c} of tool point {i} in the measured frame K (correction)")
                for i in self._ids() for c in "xyz"]

    def check_data(self, data) -> None:
        if not np.any(data.is_point):
            raise InputError(f"effect '{self.name}' needs point rows (a point table)",
                             path=data.source)

    def bind(self, robot, data):
        if self.points is not None and self.initial is not None:
            return self
        self.check_data(data)
        ids = [str(p) for p in as_tuple(self.points)] if self.points is not None else list(point_ids(data))
        _, start = initial_point_frames(robot, data)
        init = tuple(round(float(v), 12) for i in ids for v in start.get(i, np.zeros(3)))
        return type(self)(points=ids[0] if len(ids) == 1 else tuple(ids), initial=init)

    def positions_mm(self, p) -> dict:
        """Tool point id -> position (3,) in frame K, mm, at parameters ``p``."""
        ids = self._ids()
        base = np.zeros(3 * len(ids)) if self.initial is None else np.asarray(self.initial, float)
        if base.shape != (3 * len(ids),):
            raise ValueError(f"initial must have 3 numbers per point ({3 * len(ids)}), "
                             f"got {len(base)}")
        t = (base + np.asarray(p, dtype=float)).reshape(-1, 3)
        return {i: t[k] for k, i in enumerate(ids)}

    def _rows(self, data):
        """(row indices, their point's index) of the point rows measuring known points."""
        ids = self._ids()
        index = {i: k for k, i in enumerate(ids)}
        pts = data.point or ("",) * data.n
        rows = [r for r, pid in enumerate(pts) if pid]
        unknown = sorted({pts[r] for r in rows} - set(index))
        if unknown:
            raise InputError(f"point '{unknown[0]}' is not among the model's tool points "
                             f"({', '.join(ids)})", path=data.source)
        return np.array(rows, dtype=int), np.array([index[pts[r]] for r in rows], dtype=int)

    def map_pose(self, robot, data, p, T):
        rows, which = self._rows(data)
        t = np.array(list(self.positions_mm(p).values()))
        out = np.array(T, dtype=float, copy=True)
        out[rows, :3, 3] = T[rows, :3, 3] + np.einsum("nij,nj->ni", T[rows, :3, :3], t[which])
        return out

    def map_pose_jacobian(self, robot, data, p, T):
        rows, which = self._rows(data)
        J = np.zeros((T.shape[0], 6, p.size))
        for c in range(3):
            J[rows, c, 3 * which + c] = 1.0
        return J

    def map_twist(self, robot, data, p, T, J):
        rows, which = self._rows(data)
        t = np.array(list(self.positions_mm(p).values()))
        out = np.array(J, dtype=float, copy=True)
        Ad = se3.adjoint(se3.make_T(None, -t[which]))  # (m, 6, 6): frame K -> the point
        out[rows] = np.einsum("nab,nbm->nam", Ad, J[rows])
        return out

    @classmethod
    def candidates(cls, robot, data):
        return []

    def merge(self, other):
        raise ValueError("the tool points appear once")


def body_shape(data, ids) -> np.ndarray:
    """Mean shape (m, 3) of the points ``ids`` of a rigid body, mm, centred: the generalised
    Procrustes mean over the configurations that measure all of them."""
    from scipy.spatial.transform import Rotation

    pts = data.point or ()
    sets = {}
    for r, pid in enumerate(pts):
        if pid in ids:
            sets.setdefault(int(data.seq[r]), {})[pid] = data.T_0_K[r, :3, 3]
    full = [np.array([s[i] for i in ids]) for s in sets.values() if len(s) == len(ids)]
    if len(full) < 1 or len(ids) < 3:
        raise InputError("a rigid tool body needs at least 3 points measured together in one "
                         "configuration", path=data.source)
    P = np.array(full) - np.array(full).mean(axis=1, keepdims=True)
    ref = P[0]
    for _ in range(5):
        aligned = [Rotation.align_vectors(ref, p)[0].apply(p) for p in P]
        ref = np.mean(aligned, axis=0)
    return ref


@register_effect
class ToolBody(ToolPoints):
    """The measured points as one rigid body of known shape (a motion-capture rigid body):
    ``t_i = T_K_body s_i``, with the body's shape ``s_i`` (``shape``, mm, the Procrustes
    mean of the training data, fixed by ``bind``) and its pose ``T_K_body`` in the measured
    frame K: the closed-form start (``initial``: x, y, z mm, rotation vector rad) corrected
    by ``tool-body.tx_mm ... tool-body.rz_rad`` (frame K axes). Six parameters however many
    points the body carries (``tool-points`` has three per point).
    """

    name = "tool-body"
    explanation = (
        "The measured points are markers of one rigid body of known shape on the hand; only "
        "the body's pose on the hand is unknown."
    )

    def __init__(self, points=None, initial=None, shape=None):
        super().__init__(points=points, initial=initial)
        self.shape = shape

    def parameters(self, robot):
        self._ids()
        return [Param(f"{c}_{'mm' if c[0] == 't' else 'rad'}", "mm" if c[0] == "t" else "rad",
                      group="length" if c[0] == "t" else "alpha",
                      description=f"{c} of the tool body's pose in the measured frame K")
                for c in ("tx", "ty", "tz", "rx", "ry", "rz")]

    def bind(self, robot, data):
        if self.points is not None and self.initial is not None and self.shape is not None:
            return self
        self.check_data(data)
        from scipy.spatial.transform import Rotation

        ids = ([str(p) for p in as_tuple(self.points)] if self.points is not None
               else list(point_ids(data)))
        s = body_shape(data, ids)
        _, start = initial_point_frames(robot, data)
        t = np.array([start[i] for i in ids])
        rot = Rotation.align_vectors(t - t.mean(axis=0), s)[0]
        init = np.r_[t.mean(axis=0) - rot.apply(s.mean(axis=0)), rot.as_rotvec()]
        return type(self)(points=tuple(ids), initial=tuple(round(float(v), 12) for v in init),
                          shape=tuple(round(float(v), 12) for v in s.reshape(-1)))

    def _body(self, p):
        ids = self._ids()
        if self.shape is None or self.initial is None:
            raise ValueError("tool-body: bind it to data first (shape and initial unknown)")
        s = np.asarray(self.shape, dtype=float).reshape(len(ids), 3)
        v0 = np.asarray(self.initial, dtype=float)
        T0 = se3.make_T(se3.exp_so3(v0[3:]), v0[:3])
        p = np.asarray(p, dtype=float)
        E = se3.make_T(se3.exp_so3(p[3:]), p[:3])
        return s, T0, E

    def positions_mm(self, p) -> dict:
        s, T0, E = self._body(p)
        t = (E @ T0 @ np.c_[s, np.ones(len(s))].T).T[:, :3]
        return {i: t[k] for k, i in enumerate(self._ids())}

    def map_pose_jacobian(self, robot, data, p, T):
        from calib.effects.support import right_jacobian_so3

        rows, which = self._rows(data)
        t = np.array(list(self.positions_mm(p).values()))
        _, _, E = self._body(p)
        u = t - E[:3, 3]  # R(w) applied to the body points, before the translation
        Jr = right_jacobian_so3(np.asarray(p, dtype=float)[3:])
        J = np.zeros((T.shape[0], 6, 6))
        J[rows, :3, :3] = np.eye(3)
        # R(w + dw) = R(w) exp(Jr dw): the point moves by R(w) (Jr dw x R(w)^T u)
        R = E[:3, :3]
        J[rows, :3, 3:] = np.einsum("ij,njk,kl->nil", R, -se3.hat(u[which] @ R), Jr)
        return J
