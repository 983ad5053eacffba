"""The synthetic world's own lens: projection, distortion and its inversion, written apart
from vision (the code the world validates).

``vision.camera.Camera`` is read as a *format* only (fx, fy, cx, cy, the OpenCV-ordered
coefficients k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4); nothing here calls its
``project`` / ``undistort_pixels`` or OpenCV's projection. Both renderers (render.py for
the markers, board_render.py for the calibration board) project through this module.

Distortion of ideal normalised coordinates ``(x, y) = (X/Z, Y/Z)``:

1. OpenCV's rational + tangential + thin-prism model (:func:`distort`), the model vision
   fits;
2. plus, for the lab world's true lens, a term that model cannot represent
   (:class:`LensField`): a *trefoil* (3-fold) field ``dx + i dy = c * conj(x + i y)^2``
   with a complex coefficient ``c``, the distortion left by a slightly decentred or
   stressed element (Brown-Conrady's tangential and thin-prism terms span only four of the
   six quadratic vector fields; this one is outside them). Its best fit in vision's full
   model leaves about a third of it -- measured in tests/test_lens.py and
   ``benchmarks/bench_repeatability.py --lens``.

A camera carries its field in ``camera.extra["lens_field"]`` (a :class:`LensField`; the
``extra`` dict is not part of camera.json, so a true camera's file stays readable as
before; the dataset writes the field to ``truth/truth.json`` under ``lens_beyond_model``).

Pixels follow OpenCV: pixel (u, v) covers ``[u-0.5, u+0.5] x [v-0.5, v+0.5]``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from calib.utils.errors import InputError

__all__ = [
    "LensField",
    "camera_key",
    "distort",
    "distort_jacobian",
    "lens_field",
    "project_points",
    "ray_map",
    "undistort",
    "undistort_pixels",
    "with_lens_field",
]

FIELD_KEY = "lens_field"


@dataclass(frozen=True)
class LensField:
    """Distortion beyond OpenCV's model, on ideal normalised coordinates: the trefoil
    ``dx + i dy = (a + i b) * conj(x + i y)^2`` (``trefoil = (a, b)``, dimensionless; at
    the paper camera's image corner, r = 0.567, 1e-5 is 0.021 px)."""

    trefoil: tuple = (0.0, 0.0)

    @property
    def is_zero(self) -> bool:
        return not any(self.trefoil)

    def displacement(self, x, y):
        """(dx, dy) the field adds at ideal normalised (x, y)."""
        a, b = self.trefoil
        q, s = x * x - y * y, 2 * x * y
        return a * q + b * s, b * q - a * s

    def jacobian(self, x, y):
        """d(dx, dy)/d(x, y) as (a11, a12, a21, a22)."""
        a, b = self.trefoil
        return (2 * (a * x + b * y), 2 * (b * x - a * y), 2 * (b * x - a * y),
                -2 * (a * x + b * y))

    def to_dict(self) -> dict:
        return {"model": "trefoil", "trefoil": [float(v) for v in self.trefoil],
                "definition": "dx + i dy = (trefoil[0] + i trefoil[1]) * conj(x + i y)^2 on "
                "ideal normalised coordinates, added to OpenCV's distortion"}

    @classmethod
    def from_dict(cls, d: dict | None) -> LensField | None:
        if not d:
            return None
        if d.get("model", "trefoil") != "trefoil":
            raise InputError(f"lens field: unknown model {d.get('model')!r}")
        a, b = (float(v) for v in d["trefoil"])
        return cls((a, b))


def lens_field(camera) -> LensField | None:
    """The beyond-model field a camera carries (None: the plain model)."""
    f = (getattr(camera, "extra", None) or {}).get(FIELD_KEY)
    return None if f is None or f.is_zero else f


def with_lens_field(camera, field: LensField | None):
    """A copy of ``camera`` (vision.camera.Camera) whose lens has ``field`` too."""
    extra = {k: v for k, v in (camera.extra or {}).items() if k != FIELD_KEY}
    if field is not None and not field.is_zero:
        extra[FIELD_KEY] = field
    return replace(camera, extra=extra)


# --------------------------------------------------------------------------- distortion


def _coeffs(dist) -> np.ndarray:
    d = np.zeros(12)
    d[:len(dist)] = np.asarray(dist, float)[:12]
    if len(dist) > 12 and np.any(np.asarray(dist[12:], float) != 0):
        raise InputError("the synthetic lens has no tilted-sensor model (tx, ty must be 0)")
    return d


def distort(x: np.ndarray, y: np.ndarray, dist, field: LensField | None = None,
            ) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's distortion of ideal normalised coordinates (k1, k2, p1, p2, k3, k4, k5, k6,
    s1, s2, s3, s4; missing ones are 0), plus ``field``: distorted normalised ``(xd, yd)``."""
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = _coeffs(dist)
    r2 = x * x + y * y
    r4 = r2 * r2
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) + s1 * r2 + s2 * r4
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y + s3 * r2 + s4 * r4
    if field is not None:
        dx, dy = field.displacement(x, y)
        xd, yd = xd + dx, yd + dy
    return xd, yd


def distort_jacobian(x, y, dist, field: LensField | None = None):
    """d(xd, yd)/d(x, y) of :func:`distort` as (a11, a12, a21, a22), analytic."""
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = _coeffs(dist)
    r2 = x * x + y * y
    num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
    dnum = k1 + r2 * (2 * k2 + 3 * k3 * r2)
    dden = k4 + r2 * (2 * k5 + 3 * k6 * r2)
    R = num / den
    dR = (dnum * den - num * dden) / (den * den)  # d radial / d r2
    px = s1 + 2 * s2 * r2
    py = s3 + 2 * s4 * r2
    a = R + 2 * x * x * dR + 2 * p1 * y + 6 * p2 * x + 2 * x * px
    b = 2 * x * y * dR + 2 * p1 * x + 2 * p2 * y + 2 * y * px
    c = 2 * x * y * dR + 2 * p1 * x + 2 * p2 * y + 2 * x * py
    d = R + 2 * y * y * dR + 6 * p1 * y + 2 * p2 * x + 2 * y * py
    if field is not None:
        fa, fb, fc, fd = field.jacobian(x, y)
        a, b, c, d = a + fa, b + fb, c + fc, d + fd
    return a, b, c, d


def undistort(xd: np.ndarray, yd: np.ndarray, dist, iterations: int = 30, tol: float = 1e-14,
              start=None, field: LensField | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Ideal normalised coordinates whose distortion (with ``field``) is ``(xd, yd)``
    (Newton's method from ``start`` = (x0, y0), default the distorted coordinates)."""
    x, y = (np.array(xd, float), np.array(yd, float)) if start is None else (
        np.array(start[0], float), np.array(start[1], float))
    for _ in range(iterations):
        fx, fy = distort(x, y, dist, field)
        ex, ey = fx - xd, fy - yd
        a, b, c, d = distort_jacobian(x, y, dist, field)
        det = a * d - b * c
        dx = (d * ex - b * ey) / det
        dy = (a * ey - c * ex) / det
        x -= dx
        y -= dy
        if x.size == 0 or np.abs(dx).max() + np.abs(dy).max() < tol:
            break
    return x, y


def project_points(camera, P_c: np.ndarray) -> np.ndarray:
    """Distorted pixels (n, 2) of camera-frame points (n, 3) mm, through the camera's whole
    lens (its field included)."""
    P = np.asarray(P_c, float).reshape(-1, 3)
    xd, yd = distort(P[:, 0] / P[:, 2], P[:, 1] / P[:, 2], camera.dist, lens_field(camera))
    return np.column_stack([camera.fx * xd + camera.cx, camera.fy * yd + camera.cy])


def undistort_pixels(camera, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ideal normalised coordinates (x, y) of distorted pixels (u, v) (arrays of one shape)."""
    return undistort((np.asarray(u, float) - camera.cx) / camera.fx,
                     (np.asarray(v, float) - camera.cy) / camera.fy, camera.dist,
                     field=lens_field(camera))


# --------------------------------------------------------------------------- ray maps


def camera_key(camera) -> tuple:
    """Hashable key of everything the ray map depends on (the field included)."""
    f = lens_field(camera)
    return (int(camera.width), int(camera.height), float(camera.fx), float(camera.fy),
            float(camera.cx), float(camera.cy), tuple(float(d) for d in camera.dist),
            None if f is None else tuple(float(t) for t in f.trefoil))


def _ray_map_uncached(key: tuple) -> tuple[np.ndarray, np.ndarray]:
    W, H, fx, fy, cx, cy, dist, tre = key
    field = None if tre is None else LensField(tre)
    u = (np.arange(W + 1) - 0.5 - cx) / fx
    v = (np.arange(H + 1) - 0.5 - cy) / fy
    step = 16  # exact on a coarse lattice, interpolated there as Newton's starting point
    uc, vc = u[::step], v[::step]
    xc, yc = undistort(*np.meshgrid(uc, vc), dist, field=field)
    x = np.empty((H + 1, W + 1))
    y = np.empty((H + 1, W + 1))
    from scipy.interpolate import RectBivariateSpline

    sx = RectBivariateSpline(vc, uc, xc, kx=min(3, len(vc) - 1), ky=min(3, len(uc) - 1))
    sy = RectBivariateSpline(vc, uc, yc, kx=min(3, len(vc) - 1), ky=min(3, len(uc) - 1))
    for r0 in range(0, H + 1, 256):
        rows = v[r0:r0 + 256]
        xd, yd = np.meshgrid(u, rows)
        x0, y0 = sx(rows, u), sy(rows, u)
        x[r0:r0 + len(rows)], y[r0:r0 + len(rows)] = undistort(xd, yd, dist, start=(x0, y0),
                                                               field=field)
    return x, y


@functools.lru_cache(maxsize=2)
def ray_map(key: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Ideal normalised coordinates (H+1, W+1) of every pixel corner of the camera ``key``
    (:func:`camera_key`; Newton to 1e-14 from a spline of an exact coarse lattice), cached
    per process and, for large cameras, in the temporary folder (``elastocal-raymaps``)."""
    import hashlib
    import tempfile

    W, H = key[0], key[1]
    path = None
    if W * H > 2_000_000:
        name = hashlib.sha1(repr(key).encode()).hexdigest()[:16]
        path = Path(tempfile.gettempdir()) / "elastocal-raymaps" / f"{name}.npy"
        if path.is_file():
            try:
                xy = np.load(path)
                if xy.shape == (2, H + 1, W + 1):
                    return xy[0], xy[1]
            except (OSError, ValueError):
                pass
    x, y = _ray_map_uncached(key)
    if path is not None:
        import contextlib
        import os

        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npy")
        with contextlib.suppress(OSError):
            np.save(tmp, np.stack([x, y]))
            os.replace(tmp, path)
    x.flags.writeable = y.flags.writeable = False
    return x, y


# --------------------------------------------------------------------------- fit check


def model_fit_residual_px(camera, n_coeffs: int = 12, grid: int = 41) -> dict:
    """How far the best fit of OpenCV's model with ``n_coeffs`` coefficients (5 Brown, 8
    rational, 12 rational + thin prism; fx, fy, cx, cy free) stays from this camera's whole
    lens: the true rays of a ``grid`` x ``grid`` lattice of pixels over the image are
    projected by the fitted model (``cv2.projectPoints``, OpenCV's own code) in a least-
    squares fit started at the camera's coefficients. Returns ``{"rms_px", "max_px",
    "corner_px"}`` (RMS and largest pixel distance over the lattice; mean over the four
    image corners)."""
    import cv2
    from scipy.optimize import least_squares

    u, v = np.meshgrid(np.linspace(0, camera.width - 1, grid),
                       np.linspace(0, camera.height - 1, grid))
    x, y = undistort_pixels(camera, u, v)
    rays = np.stack([x.ravel(), y.ravel(), np.ones(x.size)], axis=1)
    uv = np.stack([u.ravel(), v.ravel()], axis=1)
    d0 = np.zeros(n_coeffs)
    d0[:min(n_coeffs, len(camera.dist))] = np.asarray(camera.dist, float)[:n_coeffs]
    p0 = np.concatenate([[camera.fx, camera.fy, camera.cx, camera.cy], d0])
    scale = np.concatenate([[camera.fx, camera.fx, camera.fx, camera.fx], np.ones(n_coeffs)])

    def residual(p):
        K = np.array([[p[0], 0, p[2]], [0, p[1], p[3]], [0, 0, 1.0]])
        proj, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), K, p[4:])
        return (proj.reshape(-1, 2) - uv).ravel()

    fit = least_squares(residual, p0, x_scale=scale * 1e-3, method="lm")
    e = np.linalg.norm(fit.fun.reshape(-1, 2), axis=1).reshape(grid, grid)
    return {"rms_px": float(np.sqrt(np.mean(e ** 2))), "max_px": float(e.max()),
            "corner_px": float(np.mean([e[0, 0], e[0, -1], e[-1, 0], e[-1, -1]]))}
