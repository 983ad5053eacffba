"""Camera scale: a depth-scale error of the camera measurement along its optical axis."""

from __future__ import annotations

import numpy as np

from calib.effects.base import Effect, Param
from calib.effects.registry import register_effect
from calib.effects.support import check_camera_mm, unit
from calib.utils import se3
from calib.utils.errors import InputError

MODES = ("depth", "range")


def camera_from_T_c_0(T_c_0) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Camera centre (mm) and optical axis (unit) in the base frame from ``^cT_0``."""
    T_0_c = se3.inv(np.asarray(T_c_0, dtype=float).reshape(-1, 4, 4)[0])
    return tuple(T_0_c[:3, 3].tolist()), tuple(T_0_c[:3, 2].tolist())


def camera_of_data(data, missing: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Camera centre (mm) and axis (unit) in the base frame from the table's
    ``extra["T_c_0"]``; InputError ``missing`` (naming the table) when it has none."""
    T_c_0 = getattr(data, "extra", {}).get("T_c_0")
    if T_c_0 is None:
        raise InputError(missing, path=data.source)
    return camera_from_T_c_0(T_c_0)


def fibonacci_hemisphere(n: int) -> np.ndarray:
    """``n`` nearly uniform unit vectors (n, 3) with z >= 0 (a direction and its opposite
    are the same camera axis for a depth scale)."""
    i = np.arange(n) + 0.5
    z = 1.0 - i / n
    r = np.sqrt(1 - z**2)
    phi = np.pi * (1 + 5**0.5) * i
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


@register_effect
class CameraScale(Effect):
    """Measured positions stretched along the camera axis; orientations unchanged.

    ``mode="depth"``: ``p' = p + s ((p - c) . a) a`` -- the depth (distance along the
    optical axis ``a`` from the camera centre ``c``) is read ``1 + s`` times too long, as
    from a wrong marker size or focal length in the depth direction. ``mode="range"``:
    ``p' = p + s (p - c)`` (the whole camera-frame position scaled; needs ``camera_mm``).

    ``axis`` (unit 3-vector) and ``camera_mm`` (3-vector, mm) are in the base frame.
    Where they come from: give them as options (``camera-scale:axis=0.94+0+0.33:
    camera_mm=760+0+240``); or let the pipeline put ``^cT_0`` into the pose table's
    ``extra["T_c_0"]`` (``bind`` reads it); or let ``elastocal diagnose`` estimate the
    axis from the residuals (it then writes it into the suggested spec). Without
    ``camera_mm`` the centre's position along the axis is a parameter too
    (``camera-scale.offset_mm``, a translation along the axis). Names:
    ``camera-scale.depth_scale`` (dimensionless; 1e-3 = 1 mm per metre of depth).
    """

    name = "camera-scale"
    explanation = (
        "The camera reads distances along its line of sight slightly too long or too short "
        "(a marker-size or focal-length error), so measured positions are stretched along "
        "the camera axis in proportion to their depth."
    )
    has_pose_map = True

    def __init__(self, mode="depth", axis=None, camera_mm=None):
        self.mode = mode
        self.axis = axis
        self.camera_mm = camera_mm

    def _check(self):
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.mode == "range" and self.camera_mm is None:
            raise ValueError("mode=range needs camera_mm=x+y+z (camera centre in the base frame)")
        if self.axis is not None:
            unit(self.axis, "axis")
        check_camera_mm(self.camera_mm)

    def parameters(self, robot):
        self._check()
        out = [Param("depth_scale", "1", group="length",
                     description="relative depth error (1e-3 = 1 mm per m of depth)")]
        if self.camera_mm is None:
            out.append(Param("offset_mm", "mm", group="length",
                             description="translation along the camera axis (unknown centre)"))
        return out

    def bind(self, robot, data):
        self._check()
        need_axis = self.axis is None and self.mode == "depth"
        if not need_axis:
            return self
        c, a = camera_of_data(
            data, "effect 'camera-scale' needs the camera axis in the base frame: give "
            "axis=ax+ay+az (and camera_mm=x+y+z), or let 'elastocal diagnose' estimate it")
        return type(self)(mode=self.mode, axis=a, camera_mm=self.camera_mm or c)

    def check_data(self, data):
        self._check()

    def _geometry(self):
        if self.axis is None:
            raise ValueError("camera-scale has no axis (bind it to data or give axis=...)")
        a = unit(self.axis, "axis")
        c = None if self.camera_mm is None else np.asarray(self.camera_mm, dtype=float)
        return a, c

    def _M(self, s):
        a, _ = self._geometry()
        if self.mode == "depth":
            return np.eye(3) + s * np.outer(a, a)
        return (1.0 + s) * np.eye(3)

    def _dp(self, pos):
        """Derivatives (n, 3, P) of the measured position w.r.t. the parameters."""
        a, c = self._geometry()
        rel = pos if c is None else pos - c
        if self.mode == "depth":
            ds = (rel @ a)[:, None] * a[None, :]
        else:
            ds = rel
        cols = [ds]
        if c is None:
            cols.append(np.broadcast_to(a, pos.shape))
        return np.stack(cols, axis=-1)

    def map_pose(self, robot, data, p, T):
        out = np.array(T, dtype=float, copy=True)
        out[:, :3, 3] = T[:, :3, 3] + self._dp(T[:, :3, 3]) @ np.asarray(p, dtype=float)
        return out

    def map_pose_jacobian(self, robot, data, p, T):
        dp = self._dp(T[:, :3, 3])  # base frame
        Rt = np.swapaxes(T[:, :3, :3], -1, -2)
        out = np.zeros((T.shape[0], 6, dp.shape[-1]))
        out[:, :3] = Rt @ dp
        return out

    def map_twist(self, robot, data, p, T, J):
        R = T[:, :3, :3]
        A = np.swapaxes(R, -1, -2) @ self._M(float(p[0])) @ R  # (n, 3, 3)
        out = np.array(J, copy=True)
        out[:, :3] = A @ J[:, :3]
        return out

    @classmethod
    def candidates(cls, robot, data):
        T_c_0 = getattr(data, "extra", {}).get("T_c_0")
        if T_c_0 is None:
            return []  # the axis is unknown: see search()
        c, a = camera_from_T_c_0(T_c_0)
        return [cls(axis=a, camera_mm=c)]

    @classmethod
    def search(cls, robot, data, score):
        """Estimate the camera axis from the residual when no camera pose is known: try
        directions over a hemisphere, then polish the best with Nelder-Mead."""
        if getattr(data, "extra", {}).get("T_c_0") is not None:
            return []
        from scipy.optimize import minimize

        dirs = fibonacci_hemisphere(120)
        vals = np.array([score(cls(axis=tuple(d))) for d in dirs])
        best = dirs[int(np.argmax(vals))]
        th0, ph0 = np.arccos(np.clip(best[2], -1, 1)), np.arctan2(best[1], best[0])

        def axis_of(x):
            th, ph = x
            return np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])

        res = minimize(lambda x: -score(cls(axis=tuple(axis_of(x)))), [th0, ph0],
                       method="Nelder-Mead", options={"xatol": 1e-4, "fatol": 1e-3, "maxiter": 200})
        a = axis_of(res.x)
        a = a if a[2] >= 0 else -a
        return [cls(axis=tuple(float(round(v, 5)) for v in a))]
