"""Point-cloud geometry for laser-tracker data: plane, line, 3D circle/arc, coaxial arcs, rigid
fit of point sets, common normal of two lines -- each with its uncertainty.

All lengths in mm, angles in rad. Uncertainties are first-order: the covariance of the
least-squares estimate, ``(J^T W J)^-1`` at the solution, with ``W`` from the point sigma
when it is given (``sigma_source = "given"``) or scaled by the residual variance
``RSS / (m - p)`` when it is not (``"residuals"``). The tests check them against Monte Carlo.

Degenerate point sets raise :class:`DegenerateFitError` (an ``InputError``) whose message
says what is degenerate and the uncertainty it implies (for example "points are collinear:
the plane normal is undetermined about the line (sigma 3.2e+02 mrad)").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from calib.utils import se3
from calib.utils.errors import InputError

__all__ = [
    "AxisFit",
    "CircleFit",
    "DegenerateFitError",
    "LineFit",
    "PlaneFit",
    "RigidFit",
    "arc_span_rad",
    "common_normal",
    "fit_circle",
    "fit_coaxial_circles",
    "fit_line",
    "fit_plane",
    "fit_rigid",
    "perpendicular_basis",
    "taubin_circle_2d",
]


class DegenerateFitError(InputError):
    """A point set that cannot determine the fitted shape (collinear, coincident, ...)."""


def _points(P, what="points", min_n=1) -> np.ndarray:
    P = np.asarray(P, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3:
        raise InputError(f"{what}: expected an (n, 3) array of points, got shape {P.shape}")
    if not np.all(np.isfinite(P)):
        raise InputError(f"{what}: points contain NaN or infinite values")
    if P.shape[0] < min_n:
        raise InputError(f"{what}: {P.shape[0]} point(s), at least {min_n} needed")
    return P


def perpendicular_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors ``u, v`` with ``(u, v, n)`` right-handed and orthonormal."""
    n = np.asarray(n, dtype=float) / np.linalg.norm(n)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(helper, n)
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    return u, v


def _centred_svd(P):
    """Centroid (3,), singular values (3,) and right singular vectors (3, 3) of the centred
    points: their principal directions, largest spread first."""
    c = P.mean(axis=0)
    _, s, Vt = np.linalg.svd(P - c, full_matrices=False)
    return c, s, Vt


def _towards(vec: np.ndarray, hint) -> np.ndarray:
    """``vec`` or ``-vec``, whichever has a non-negative dot product with ``hint`` (if given)."""
    if hint is not None and np.dot(vec, hint) < 0:
        return -vec
    return vec


def _sigma2(sigma, rss: float, dof: int) -> tuple[float, str]:
    if sigma is not None:
        return float(sigma) ** 2, "given"
    if dof <= 0:
        return math.nan, "residuals"
    return rss / dof, "residuals"


# ---------------------------------------------------------------------------- plane, line


@dataclass(frozen=True)
class PlaneFit:
    """Plane through ``point`` with unit ``normal`` (sign: as chosen by the caller, see
    :func:`fit_plane`). ``sigma_offset_mm`` is the 1-sigma of the plane position along the
    normal at ``point``; ``sigma_tilt_rad`` (2,) the 1-sigma of the normal's tilt towards
    ``axes[0]`` and ``axes[1]`` (the in-plane principal directions of the points)."""

    point: np.ndarray
    normal: np.ndarray
    axes: np.ndarray
    rms_mm: float
    n: int
    sigma_offset_mm: float
    sigma_tilt_rad: np.ndarray
    sigma_source: str


def fit_plane(P, sigma_mm: float | None = None, normal_hint=None,
              min_spread_mm: float = 1e-3) -> PlaneFit:
    """Least-squares plane (SVD of the centred points), normal sign towards ``normal_hint``.

    P : (n, 3) mm, n >= 3. Raises :class:`DegenerateFitError` when the points are
    (nearly) collinear: their spread across the best line is below ``min_spread_mm``.
    """
    P = _points(P, "plane fit", 3)
    c, s, Vt = _centred_svd(P)
    normal = _towards(Vt[2], normal_hint)
    n = P.shape[0]
    rss = float(s[2] ** 2) if s.size > 2 else 0.0
    s2, src = _sigma2(sigma_mm, rss, n - 3)
    sig = math.sqrt(s2) if np.isfinite(s2) else math.nan
    tilt = np.array([sig / s[0], sig / s[1]]) if s[1] > 0 else np.array([sig / s[0], math.inf])
    if s[1] / math.sqrt(n) < min_spread_mm:
        raise DegenerateFitError(
            f"plane fit: the {n} points are (nearly) collinear (spread across the line "
            f"{1e3 * s[1] / math.sqrt(n):.3g} um): the plane normal is undetermined about "
            f"the line (sigma {1e3 * tilt[1]:.3g} mrad)"
        )
    rms = math.sqrt(rss / n)
    return PlaneFit(c, normal, Vt[:2].copy(), rms, n, sig / math.sqrt(n), tilt, src)


@dataclass(frozen=True)
class LineFit:
    """Line through ``point`` (the centroid) along unit ``direction``.

    ``sigma_position_mm`` (2,) and ``sigma_tilt_rad`` (2,): 1-sigma of the line's position
    at ``point`` and of its direction, across the line along ``axes[0]`` and ``axes[1]``."""

    point: np.ndarray
    direction: np.ndarray
    axes: np.ndarray
    rms_mm: float
    n: int
    length_mm: float
    sigma_position_mm: np.ndarray
    sigma_tilt_rad: np.ndarray
    sigma_source: str


def fit_line(P, sigma_mm: float | None = None, direction_hint=None,
             min_length_mm: float = 1e-3) -> LineFit:
    """Least-squares 3D line (first principal direction), sign towards ``direction_hint``.

    P : (n, 3) mm, n >= 2. Raises :class:`DegenerateFitError` for (nearly) coincident points.
    """
    P = _points(P, "line fit", 2)
    c, s, Vt = _centred_svd(P)
    d = _towards(Vt[0], direction_hint)
    n = P.shape[0]
    t = (P - c) @ d
    length = float(t.max() - t.min())
    rss = float(np.sum(s[1:] ** 2))
    s2, src = _sigma2(sigma_mm, rss, 2 * n - 4)
    sig = math.sqrt(s2) if np.isfinite(s2) else math.nan
    if length < min_length_mm:
        raise DegenerateFitError(
            f"line fit: the {n} points are (nearly) coincident (extent {1e3 * length:.3g} um): "
            "the line direction is undetermined"
        )
    u, v = perpendicular_basis(d)
    tilt = sig / s[0]
    return LineFit(c, d, np.stack([u, v]), math.sqrt(rss / n), n, length,
                   np.full(2, sig / math.sqrt(n)), np.full(2, tilt), src)


# ---------------------------------------------------------------------------- circles


def taubin_circle_2d(xy) -> tuple[np.ndarray, float]:
    """Algebraic circle fit of 2D points (Taubin's method, SVD form after Chernov).

    xy : (n, 2), n >= 3. Returns (centre (2,), radius). Exact for points on a circle.
    """
    xy = np.asarray(xy, dtype=float)
    m = xy.mean(axis=0)
    X, Y = xy[:, 0] - m[0], xy[:, 1] - m[1]
    Z = X * X + Y * Y
    zm = Z.mean()
    if zm <= 0:
        raise DegenerateFitError("circle fit: all points coincide")
    Z0 = (Z - zm) / (2.0 * math.sqrt(zm))
    _, _, Vt = np.linalg.svd(np.column_stack([Z0, X, Y]), full_matrices=False)
    A = Vt[2].copy()
    A0 = A[0] / (2.0 * math.sqrt(zm))
    if abs(A0) < 1e-300:
        raise DegenerateFitError("circle fit: the points are collinear (infinite radius)")
    A3 = -zm * A0
    centre = -A[1:3] / (2.0 * A0) + m
    r = math.sqrt(max(A[1] ** 2 + A[2] ** 2 - 4.0 * A0 * A3, 0.0)) / (2.0 * abs(A0))
    return centre, r


def arc_span_rad(angles) -> float:
    """Angular extent (rad) covered by points at ``angles`` on a circle: 2 pi minus the
    largest gap between neighbours."""
    a = np.sort(np.mod(np.asarray(angles, dtype=float), 2 * np.pi))
    if a.size < 2:
        return 0.0
    gaps = np.diff(np.concatenate([a, a[:1] + 2 * np.pi]))
    return float(2 * np.pi - gaps.max())


@dataclass(frozen=True)
class AxisFit:
    """Common axis of coaxial circular arcs (one arc per moving point).

    point : (3,) point on the axis nearest the centroid of all points (mm)
    direction : (3,) unit axis direction (sign: see :func:`fit_coaxial_circles`)
    axes : (2, 3) unit vectors u, v across the axis in which the sigmas are given
    cov : (4, 4) covariance of [position along u, along v (mm), tilt towards u, v (rad)]
    heights_mm, radii_mm : (m,) each arc's plane height along the axis from ``point`` and
        its radius; sigma_heights_mm, sigma_radii_mm their 1-sigma
    arc_spans_rad : (m,) angular extent of each arc
    angles_rad : list of (n_i,) angular position of each point about the axis (from u)
    rms_mm : RMS of the whitened-back residuals (mm); chi2_ratio: RMS / sigma (when given)
    """

    point: np.ndarray
    direction: np.ndarray
    axes: np.ndarray
    cov: np.ndarray
    heights_mm: np.ndarray
    radii_mm: np.ndarray
    sigma_heights_mm: np.ndarray
    sigma_radii_mm: np.ndarray
    arc_spans_rad: np.ndarray
    angles_rad: list
    rms_mm: float
    n_points: int
    sigma_source: str
    chi2_ratio: float = math.nan
    cov_full: np.ndarray = field(default=None, repr=False)
    residuals_mm: np.ndarray = field(default=None, repr=False)  # (2, N) axial, radial
    set_index: np.ndarray = field(default=None, repr=False)  # (N,) set of each point

    @property
    def sigma_position_mm(self) -> np.ndarray:
        return np.sqrt(np.diag(self.cov)[:2])

    @property
    def sigma_tilt_rad(self) -> np.ndarray:
        return np.sqrt(np.diag(self.cov)[2:4])

    @property
    def arc_span_deg(self) -> float:
        return float(np.degrees(np.max(self.arc_spans_rad)))

    def flipped(self) -> AxisFit:
        """The same axis with the opposite direction (angles and u, v frame adjusted)."""
        u, v = self.axes
        # new frame (u, -v, -n): position along -v and the tilt towards u change sign
        S = np.diag([1.0, -1.0, -1.0, 1.0])
        m = self.radii_mm.size
        Sf = np.diag(np.concatenate([np.diag(S), np.tile([-1.0, 1.0], m)]))
        full = None if self.cov_full is None else Sf @ self.cov_full @ Sf
        return AxisFit(self.point, -self.direction, np.stack([u, -v]), S @ self.cov @ S,
                       -self.heights_mm, self.radii_mm, self.sigma_heights_mm,
                       self.sigma_radii_mm, self.arc_spans_rad,
                       [-a for a in self.angles_rad], self.rms_mm, self.n_points,
                       self.sigma_source, self.chi2_ratio, full,
                       None if self.residuals_mm is None
                       else self.residuals_mm * np.array([[-1.0], [1.0]]), self.set_index)


@dataclass(frozen=True)
class CircleFit:
    """3D circle: ``centre`` (3,), unit ``normal`` (3,), ``radius_mm``; ``sigma_centre_mm``
    (3,) per base-frame axis, ``sigma_tilt_rad`` (2,) of the normal, ``sigma_radius_mm``,
    ``arc_span_deg`` (angular extent of the points), ``rms_mm``; ``axis`` the underlying
    :class:`AxisFit`."""

    centre: np.ndarray
    normal: np.ndarray
    radius_mm: float
    cov_centre: np.ndarray
    sigma_tilt_rad: np.ndarray
    sigma_radius_mm: float
    arc_span_deg: float
    rms_mm: float
    n: int
    axis: AxisFit

    @property
    def sigma_centre_mm(self) -> np.ndarray:
        return np.sqrt(np.diag(self.cov_centre))


def _initial_circle(P, what: str, min_spread_mm: float):
    """Plane + Taubin start of one arc: centre, normal, radius."""
    c, s, Vt = _centred_svd(P)
    n = P.shape[0]
    if s[1] / math.sqrt(n) < min_spread_mm:
        raise DegenerateFitError(
            f"{what}: the {n} points are (nearly) collinear (spread across the line "
            f"{1e3 * s[1] / math.sqrt(n):.3g} um): no circle through them"
        )
    normal = Vt[2]
    u, v = Vt[0], Vt[1]
    xy = np.column_stack([(P - c) @ u, (P - c) @ v])
    c2, r = taubin_circle_2d(xy)
    return c + c2[0] * u + c2[1] * v, normal, r


def _start_from_arcs(sets, centroid, direction_hint, what: str, min_spread_mm: float):
    """Axis start from the arcs alone: the normals of the arc planes weighted by points x
    radius, through the mean of the arc centres at the centroid's height.
    Returns (direction n0, axis point c0, [(centre, normal, radius)] per arc)."""
    inits = [_initial_circle(S, f"{what} (set {i + 1})", min_spread_mm)
             for i, S in enumerate(sets)]
    big = int(np.argmax([len(S) * r for S, (_, _, r) in zip(sets, inits)]))
    n0 = _towards(inits[big][1].copy(), direction_hint)
    normals = np.array([nn if np.dot(nn, n0) >= 0 else -nn for _, nn, _ in inits])
    w = np.array([len(S) * r for S, (_, _, r) in zip(sets, inits)])
    n0 = (normals * w[:, None]).sum(axis=0)
    n0 /= np.linalg.norm(n0)
    centres = np.array([cc for cc, _, _ in inits])
    # axis point: through the centres along n0, taken at the centroid's height
    c0 = centres.mean(axis=0)
    c0 = c0 + n0 * np.dot(centroid - c0, n0)
    return n0, c0, inits


def _start_from_fit(start: AxisFit, centroid, m: int):
    """Axis start from an earlier fit of nearby data (same number of arcs)."""
    n0 = start.direction.copy()
    c0 = start.point + n0 * np.dot(centroid - start.point, n0)
    inits = [(c0 + start.heights_mm[i] * n0 - n0 * np.dot(c0 - start.point, n0), n0,
              start.radii_mm[i]) for i in range(m)]
    return n0, c0, inits


def _arc_geometry(P, c, n):
    """Offsets ``d`` (N, 3) of the points from the axis point ``c``, their heights ``ax``
    (N,) along ``n``, radial parts (N, 3) and radii (N,)."""
    d = P - c
    ax = d @ n
    radial = d - np.outer(ax, n)
    return d, ax, radial, np.linalg.norm(radial, axis=1)


def _arc_jacobian(d, ax, e_r, shift_dirs, tilt_dirs, idx, m: int, wts, axial_shift=(0.0, 0.0)):
    """Weighted Jacobian (2N, 4 + 2m) of the arc residuals [axial (N); radial (N)] w.r.t.
    [axis point along shift_dirs (2), tilt along tilt_dirs (2), h_1, r_1, ..., h_m, r_m].

    Moving the axis point by du changes the radii by -e_r . du (and the heights by
    ``axial_shift``, zero when du is across the axis); tilting the axis by t changes the
    heights by t (d . g) and the radii by -ax t (e_r . g)."""
    N = d.shape[0]
    rows = np.arange(N)
    J = np.zeros((2 * N, 4 + 2 * m))
    J[:N, 0], J[:N, 1] = axial_shift
    J[N:, 0] = -e_r @ shift_dirs[0]
    J[N:, 1] = -e_r @ shift_dirs[1]
    J[:N, 2] = d @ tilt_dirs[0]
    J[:N, 3] = d @ tilt_dirs[1]
    J[N:, 2] = -ax * (e_r @ tilt_dirs[0])
    J[N:, 3] = -ax * (e_r @ tilt_dirs[1])
    J[rows, 4 + 2 * idx] = -1.0
    J[N + rows, 5 + 2 * idx] = -1.0
    return J * np.concatenate([wts, wts])[:, None]


@dataclass(frozen=True)
class _CoaxialArcs:
    """The least-squares problem of :func:`fit_coaxial_circles` about a start axis (point
    ``c0``, direction ``n0``, basis ``u0, v0`` across it). Unknowns ``x``: [axis point along
    u0, v0 (mm); tilt towards u0, v0; h_1, r_1, ..., h_m, r_m (mm)]."""

    P: np.ndarray  # (N, 3) all points
    idx: np.ndarray  # (N,) arc of each point
    wts: np.ndarray  # (N,) 1 / sigma of each point
    m: int
    c0: np.ndarray
    n0: np.ndarray
    u0: np.ndarray
    v0: np.ndarray

    def unpack(self, x):
        """(axis point, unit direction, heights (m,), radii (m,)) of unknowns ``x``."""
        n = self.n0 + x[2] * self.u0 + x[3] * self.v0
        n = n / np.linalg.norm(n)
        c = self.c0 + x[0] * self.u0 + x[1] * self.v0
        return c, n, x[4::2], x[5::2]

    def residuals(self, x):
        c, n, h, r = self.unpack(x)
        _, ax, _, rad = _arc_geometry(self.P, c, n)
        return np.concatenate([(ax - h[self.idx]) * self.wts, (rad - r[self.idx]) * self.wts])

    def jacobian(self, x):
        mvec = self.n0 + x[2] * self.u0 + x[3] * self.v0
        nm = np.linalg.norm(mvec)
        n = mvec / nm
        c = self.c0 + x[0] * self.u0 + x[1] * self.v0
        d, ax, radial, rad = _arc_geometry(self.P, c, n)
        e = radial / np.maximum(rad, 1e-300)[:, None]
        Pn = np.eye(3) - np.outer(n, n)
        return _arc_jacobian(d, ax, e, (self.u0, self.v0), (Pn @ self.u0 / nm, Pn @ self.v0 / nm),
                             self.idx, self.m, self.wts,
                             (-np.dot(self.u0, n), -np.dot(self.v0, n)))

    def start(self, inits) -> np.ndarray:
        x0 = np.zeros(4 + 2 * self.m)
        for i, (cc, _, r) in enumerate(inits):
            x0[4 + 2 * i] = np.dot(cc - self.c0, self.n0)
            x0[5 + 2 * i] = r
        return x0

    def solve(self, inits) -> np.ndarray:
        """Geometric Levenberg-Marquardt from the start arcs ``inits``."""
        sol = least_squares(self.residuals, self.start(inits), jac=self.jacobian, method="lm",
                            xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=2000)
        return sol.x


def _axis_fit(arcs: _CoaxialArcs, x, sets, centroid, sigma_mm, what: str) -> AxisFit:
    """The solution ``x`` re-expressed at the axis point nearest the centroid, with a basis
    across the axis, its covariance and the per-arc diagnostics."""
    c, n, h, r = arcs.unpack(x)
    idx, wts, m = arcs.idx, arcs.wts, arcs.m
    N = arcs.P.shape[0]
    u, v = perpendicular_basis(n)
    c_star = c + n * np.dot(centroid - c, n)
    h = h - np.dot(c_star - c, n)
    d, ax, radial, rad = _arc_geometry(arcs.P, c_star, n)
    if np.any(rad < 1e-9):
        raise DegenerateFitError(f"{what}: a point lies on the axis (radius 0): it does not "
                                 "move when the axis turns")
    # Jacobian w.r.t. [pos_u, pos_v, tilt_u, tilt_v, h_1, r_1, ...] at the solution (pivot
    # at c_star, so moving the point across the axis leaves the heights unchanged)
    J = _arc_jacobian(d, ax, radial / rad[:, None], (u, v), (u, v), idx, m, wts)
    res = np.concatenate([(ax - h[idx]) * wts, (rad - r[idx]) * wts])
    rss = float(res @ res)
    dof = 2 * N - (4 + 2 * m)
    JtJ = J.T @ J
    cond = np.linalg.cond(JtJ)
    if sigma_mm is None:
        s2, src = _sigma2(None, rss, dof)
    else:
        s2, src = 1.0, "given"
    if not np.isfinite(cond) or cond > 1e14:
        cov = np.full((4 + 2 * m, 4 + 2 * m), np.inf)
    else:
        cov = np.linalg.inv(JtJ) * s2
    angles = []
    spans = []
    for S in sets:
        dd = S - c_star
        a = np.arctan2(dd @ v, dd @ u)
        angles.append(a)
        spans.append(arc_span_rad(a))
    if np.any(r < 0):
        r = np.abs(r)
    rms = math.sqrt(float(np.sum((res / np.concatenate([wts, wts])) ** 2)) / (2 * N))
    chi2 = math.nan if sigma_mm is None else math.sqrt(rss / max(dof, 1))
    return AxisFit(
        point=c_star,
        direction=n,
        axes=np.stack([u, v]),
        cov=cov[:4, :4].copy(),
        heights_mm=np.asarray(h, float),
        radii_mm=np.asarray(r, float),
        sigma_heights_mm=np.sqrt(np.diag(cov)[4::2]),
        sigma_radii_mm=np.sqrt(np.diag(cov)[5::2]),
        arc_spans_rad=np.array(spans),
        angles_rad=angles,
        rms_mm=rms,
        n_points=N,
        sigma_source=src,
        chi2_ratio=chi2,
        cov_full=cov,
        residuals_mm=np.stack([ax - h[idx], rad - r[idx]]),
        set_index=idx,
    )


def fit_coaxial_circles(sets, sigma_mm=None, direction_hint=None, what: str = "arc fit",
                        min_spread_mm: float = 1e-3, start: AxisFit | None = None) -> AxisFit:
    """Common axis of several arcs, each traced by one point turning about the axis.

    sets : list of (n_i, 3) arrays (mm), each n_i >= 3 (one set: an ordinary 3D circle)
    sigma_mm : None, a scalar or one value per set: 1-sigma of each coordinate of the points
        (sets are weighted by 1 / sigma^2); None estimates it from the residuals
    direction_hint : the axis direction is chosen with a positive dot product with it

    Start: each arc's plane (SVD) and Taubin circle; the axis direction from the arc
    normals, its position from the centres (or ``start``, a fit of nearby data). Then
    geometric Levenberg-Marquardt (``scipy.optimize.least_squares``) on the distances of
    every point from its arc (along the axis and radially). Raises :class:`DegenerateFitError` for collinear
    points or a point on the axis.
    """
    sets = [_points(S, f"{what} (set {i + 1})", 3) for i, S in enumerate(sets)]
    if not sets:
        raise InputError(f"{what}: no point sets")
    m = len(sets)
    sig = np.broadcast_to(np.ones(m) if sigma_mm is None else np.asarray(sigma_mm, float),
                          (m,)).astype(float)
    allP = np.vstack(sets)
    centroid = allP.mean(axis=0)
    if start is not None and start.radii_mm.size == m:
        n0, c0, inits = _start_from_fit(start, centroid, m)
    else:
        n0, c0, inits = _start_from_arcs(sets, centroid, direction_hint, what, min_spread_mm)
    u0, v0 = perpendicular_basis(n0)
    arcs = _CoaxialArcs(allP, np.concatenate([np.full(len(S), i) for i, S in enumerate(sets)]),
                        np.repeat(1.0 / sig, [len(S) for S in sets]), m, c0, n0, u0, v0)
    return _axis_fit(arcs, arcs.solve(inits), sets, centroid, sigma_mm, what)


def fit_circle(P, sigma_mm: float | None = None, normal_hint=None,
               min_spread_mm: float = 1e-3) -> CircleFit:
    """3D circle through points P (n, 3), n >= 3: Taubin start, geometric LM refinement.

    The normal sign follows ``normal_hint`` (else the SVD's). See
    :func:`fit_coaxial_circles` for the method and the uncertainty.
    """
    ax = fit_coaxial_circles([P], sigma_mm, normal_hint, "circle fit", min_spread_mm)
    h, r = float(ax.heights_mm[0]), float(ax.radii_mm[0])
    centre = ax.point + h * ax.direction
    # centre = point + h n: covariance from [pos_u, pos_v, tilt_u, tilt_v, h]
    u, v = ax.axes
    C = ax.cov_full[:5, :5]
    # moving point along u/v moves the centre; tilting n by t moves the centre by h t
    G = np.column_stack([u, v, h * u, h * v, ax.direction])
    cov_c = G @ C @ G.T
    return CircleFit(centre, ax.direction, r, cov_c, ax.sigma_tilt_rad,
                     float(ax.sigma_radii_mm[0]), float(np.degrees(ax.arc_spans_rad[0])),
                     ax.rms_mm, ax.n_points, ax)


# ---------------------------------------------------------------------------- rigid, lines


@dataclass(frozen=True)
class RigidFit:
    """Rigid transform ``T`` (4, 4) with ``dst ~= T @ src``; ``cov`` (6, 6) of its body twist
    ``[v, w]`` (``T_true = T exp(xi)``); ``rms_mm`` of the point residuals."""

    T: np.ndarray
    cov: np.ndarray
    rms_mm: float
    n: int


def fit_rigid(src, dst, sigma_mm: float | None = None) -> RigidFit:
    """Least-squares rigid transform mapping points ``src`` onto ``dst`` (Kabsch / SVD).

    Both (n, 3), n >= 3 non-collinear. ``sigma_mm`` is the 1-sigma of each coordinate of the
    *difference* of corresponding points (None: from the residuals).
    """
    A = _points(src, "rigid fit (source)", 3)
    B = _points(dst, "rigid fit (target)", 3)
    if A.shape != B.shape:
        raise InputError(f"rigid fit: {len(A)} source points but {len(B)} target points")
    ca, cb = A.mean(axis=0), B.mean(axis=0)
    _, s, _ = np.linalg.svd(A - ca, full_matrices=False)
    n = A.shape[0]
    if s[1] / math.sqrt(n) < 1e-3:
        raise DegenerateFitError(
            f"rigid fit: the {n} points are (nearly) collinear: rotation about their line "
            "is undetermined")
    H = (A - ca).T @ (B - cb)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    t = cb - R @ ca
    T = se3.make_T(R, t)
    res = B - (A @ R.T + t)
    rss = float(np.sum(res**2))
    s2, _ = _sigma2(sigma_mm, rss, 3 * n - 6)
    # body twist: dst = T exp(xi) src ~ T src + R (v + w x src): d/d[v,w] = R [I, -[src]x]
    Jb = np.zeros((3 * n, 6))
    for i in range(n):
        Jb[3 * i:3 * i + 3, :3] = R
        Jb[3 * i:3 * i + 3, 3:] = -R @ se3.hat(A[i])
    cov = np.linalg.inv(Jb.T @ Jb) * s2
    return RigidFit(T, cov, math.sqrt(rss / n), n)


def common_normal(p1, d1, p2, d2, min_angle_rad: float = 1e-3):
    """Common normal of two lines ``p + t d``.

    Returns (foot1 (3,), foot2 (3,), angle_rad between the directions, in (0, pi)).
    Raises :class:`DegenerateFitError` when the lines are (nearly) parallel, where the
    common normal is not unique.
    """
    p1, d1, p2, d2 = (np.asarray(x, dtype=float) for x in (p1, d1, p2, d2))
    d1 = d1 / np.linalg.norm(d1)
    d2 = d2 / np.linalg.norm(d2)
    w = np.cross(d1, d2)
    sw = np.linalg.norm(w)
    ang = math.atan2(sw, float(np.dot(d1, d2)))
    if sw < math.sin(min_angle_rad):
        raise DegenerateFitError(
            f"the two axes are (nearly) parallel ({math.degrees(ang):.3f} deg apart): "
            "their common normal is not unique")
    # solve p1 + s d1 + k w = p2 + t d2
    M = np.column_stack([d1, -d2, w])
    s_, t_, _ = np.linalg.solve(M, p2 - p1)
    return p1 + s_ * d1, p2 + t_ * d2, ang
