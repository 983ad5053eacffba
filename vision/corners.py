"""Unbiased marker corners from the four edges of the black square (partial-area method).

Why: sub-pixel corner refinement (``cv2.cornerSubPix``, ArUco's ``CORNER_REFINE_SUBPIX``)
looks for the point where image gradients are orthogonal to the lines to the pixel; at a
blurred *convex* corner that point lies inside the square (0.15-0.85 px here), and
averaging frames does not remove a bias. Edges carry no such bias, and their position can
be measured without assuming a blur shape: area sampling by the pixels and any normalised
point-spread function (continuous or discrete, symmetric or not along the edge) conserve
the dark area, so the sum of the normalised grey levels across a straight edge equals the
edge position exactly (the "partial area effect"). A fitted erf profile, by contrast,
carries a phase-dependent bias of up to 0.02 px when the true blur is not the model's.

Method (per marker, at full resolution, only in thin windows along the edges):

1. From coarse corners (distorted pixels) each edge is the image of a straight line of the
   *ideal* (undistorted) image. For every pixel column (or row, whichever crosses the edge
   more steeply) a window of ``2R + 1`` pixels straddles the (curved) edge in the distorted
   image; columns whose window comes within ``3 sigma + 1.5`` px of a neighbouring edge are
   dropped (no corner pixels are used). Windows stay within the narrowest width of the
   black border and of the quiet zone *across that edge* (:func:`local_widths`, from the
   perspective map of the corners: a steep view foreshortens the cells across some edges
   to a fraction of ``side / 6``, and windows sized by the side mixed in the inner bits or
   the background -- corners several px off, the fitted blur doubled), their level tails
   ending ``3 sigma + 1`` px before the next boundary; where the image border cuts the quiet
   zone the windows shorten down to the transition.
2. Black and white levels are fitted in the window tails, each linear along the edge
   (vignetting, uneven light); the normalised levels ``f = (I - black) / (white - black)``
   of a window sum to the white length it contains, which places the edge in that column
   (distorted px). The transition width gives the blur (``sigma``, pixel box included).
3. Edge points are mapped to ideal pixels (first-order expansion of the undistortion about
   an anchor in each column: exact to ~1e-6 px) and a straight line is fitted to them
   (orthogonal regression, MAD-based rejection of outlier columns). Passes: a wide window
   about the coarse edge, then windows of ``R = 3 sigma + 2`` about the fitted lines until
   the corners move by less than 0.1 px (two passes on ordinary views; a fixed two left
   steep views unconverged).
4. Corners are the intersections of adjacent lines (ideal pixels, so PnP needs no
   distortion); their covariance (8, 8) comes from the line-parameter covariances, which
   come from the scatter of the edge points about their lines (columns are independent:
   noise is independent per pixel).
5. Self-consistency figures for the gate (vision/gate.py): per edge, the chi-square of the
   edge points about their line against their variance predicted from the pixel noise
   (the level fits' residual variance), the same for the level-tail pixels, the coverage,
   and how the noise grows from the black to the white level (:func:`noise_index`: a
   linear sensor's shot noise against a gamma).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vision.camera import Camera


@dataclass(frozen=True)
class EdgeCorners:
    """Refined corners of one marker.

    ``corners_ideal`` (4, 2) ideal pixels, ``corners_px`` (4, 2) the same in distorted
    pixels (OpenCV convention), ``cov_ideal`` (8, 8) px^2 stacked u0, v0, u1, ...,
    ``lines`` (4, 3) ideal-pixel lines ``[nx, ny, rho]`` with outward normals (edge k runs
    from corner k to corner k+1), ``sigma_px`` (4,) fitted blur of each edge, ``contrast``
    (4,) white minus black level, ``n_points`` (4,) edge points (columns) used, ``rms_px``
    (4,) RMS scatter of the edge points about their line (ideal px); self-consistency (the
    gate of vision/gate.py): ``chi2_dof`` (4,) the edge points' squared residuals about their
    line over their variance predicted from the pixel noise (about 1 when the straight-edge
    model holds), ``coverage`` (4,) fraction of the pixel lines along the edge that gave an
    edge point, ``passes`` window passes run before convergence, ``level_chi2_dof`` (4,) the
    mean squared residual of each edge's level-tail pixels (outliers included) about the
    fitted level surfaces over the pixel noise (about 1; a shadow, cable or smudge beside
    an edge raises it far above); ``chi2_n_dof`` and ``level_n_dof`` (4,) their degrees of
    freedom (edge points less 2; tail pixels less their share of the 12 level
    coefficients), for the gate's chi-square quantiles; ``noise_index`` how the pixel variance
    grows from the black to the white level (:func:`noise_index`: about 1 on a linear,
    shot-noise-limited sensor, ``2 - g`` with a display gamma ``g``)."""

    corners_ideal: np.ndarray
    corners_px: np.ndarray
    cov_ideal: np.ndarray
    lines: np.ndarray
    sigma_px: np.ndarray
    contrast: np.ndarray
    n_points: np.ndarray
    rms_px: np.ndarray
    chi2_dof: np.ndarray | None = None
    coverage: np.ndarray | None = None
    passes: int = 0
    level_chi2_dof: np.ndarray | None = None
    chi2_n_dof: np.ndarray | None = None
    level_n_dof: np.ndarray | None = None
    noise_index: float = float("nan")


class RefinementError(ValueError):
    """The edge fit failed (marker too close to the image border, too small, no contrast)."""


def _ideal(camera: Camera, pts: np.ndarray) -> np.ndarray:
    if not camera.has_distortion:
        return np.asarray(pts, float)
    import cv2

    out = cv2.undistortPoints(np.asarray(pts, float).reshape(-1, 1, 2), camera.K,
                              camera.dist_coeffs, None, camera.K,
                              criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-10))
    return out.reshape(np.shape(pts))


def _distorted(camera: Camera, uv_ideal: np.ndarray) -> np.ndarray:
    return camera.distort_pixels(uv_ideal) if camera.has_distortion else np.asarray(uv_ideal, float)


def _intersect(l1: np.ndarray, l2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Intersection x (2,) of lines ``n1.x = r1``, ``n2.x = r2`` given as [theta, rho], and
    d x / d [theta1, rho1, theta2, rho2] (2, 4)."""
    t1, r1 = l1
    t2, r2 = l2
    N = np.array([[np.cos(t1), np.sin(t1)], [np.cos(t2), np.sin(t2)]])
    Ni = np.linalg.inv(N)
    x = Ni @ np.array([r1, r2])
    p1 = np.array([-np.sin(t1), np.cos(t1)])
    p2 = np.array([-np.sin(t2), np.cos(t2)])
    D = np.column_stack([-Ni @ np.array([p1 @ x, 0.0]), Ni[:, 0],
                         -Ni @ np.array([0.0, p2 @ x]), Ni[:, 1]])
    return x, D




@dataclass
class _Window:
    """Pixel windows across one edge: one row of ``V`` per pixel line (column or row)."""

    V: np.ndarray  # (n, 2Rg+1) grey levels, ordered black -> white
    xy: np.ndarray  # (n, 2Rg+1, 2) distorted pixel coordinates of V
    U0: np.ndarray  # (n, 2) ideal px of the anchor (window centre line)
    J1: np.ndarray  # (n, 2) d ideal / d (window offset), per px
    c: np.ndarray  # (n,) minor coordinate of the anchor
    ci: np.ndarray  # (n,) integer window centre
    flip: bool  # window runs towards decreasing minor index
    R: int  # summed half-window
    Rg: int  # gathered half-window (levels from R+1..Rg)
    n_out: np.ndarray
    n_lines: int  # pixel lines along the edge before the neighbour exclusion


def _gather(image, camera: Camera, a_id, b_id, line, half_width, level_width, neighbours,
            keep_off, step, min_half_width=0.0) -> _Window:
    """Windows across the edge a->b (ideal px) about the current ``line`` (theta, rho).

    An edge running along the image border (its quiet zone cut by it) gets shorter windows,
    down to ``min_half_width`` (px across the edge) for the summed part plus one level
    pixel: the levels are common to the four edges, the sum only needs the transition."""
    H, W = image.shape[:2]
    n_out = np.array([np.cos(line[0]), np.sin(line[0])])
    L = float(np.linalg.norm(b_id - a_id))
    tdir = (b_id - a_id) / L
    foot = a_id - (a_id @ n_out - line[1]) * n_out
    k = max(8, int(L / 40.0))
    s_par = np.linspace(0.0, L, k)
    poly = _distorted(camera, foot[None, :] + s_par[:, None] * tdir[None, :])
    d = poly[-1] - poly[0]
    major = 0 if abs(d[0]) >= abs(d[1]) else 1  # 0: one window per pixel column
    minor = 1 - major
    order = np.argsort(poly[:, major])
    pm, pn = poly[order, major], poly[order, minor]
    n_major, n_minor = (H, W) if major == 1 else (W, H)
    lo = max(int(np.ceil(pm[0])), 0)
    hi = min(int(np.floor(pm[-1])), n_major - 1)
    if hi - lo < 8:
        raise RefinementError("edge too short or outside the image")
    step = max(1, min(step, (hi - lo) // 16))  # short edges (small markers): denser lines
    m = np.arange(lo, hi + 1, step, dtype=float)
    n_lines = len(m)
    c = np.interp(m, pm, pn)
    stretch = np.sqrt(1.0 + (d[minor] / d[major]) ** 2)
    R = int(np.ceil(half_width * stretch))
    Rg = max(int(np.ceil(level_width * stretch)), R + 2)
    ci = np.rint(c).astype(np.intp)
    anchor = np.zeros((len(m), 2))
    anchor[:, major] = m
    anchor[:, minor] = c
    if camera.has_distortion:
        plus = anchor.copy()
        plus[:, minor] += 1.0
        U = _ideal(camera, np.concatenate([anchor, plus]))
        U0, J1 = U[: len(m)], U[len(m):] - U[: len(m)]
    else:
        U0 = anchor
        J1 = np.zeros((len(m), 2))
        J1[:, minor] = 1.0
    # distances are linear in the offset along a window: testing its two ends is enough
    room = np.minimum(ci, n_minor - 1 - ci)
    if np.mean(room >= Rg) < 0.5 and min_half_width > 0:
        Rg = int(np.median(room))
        R = min(R, Rg - 1)
        if R < min_half_width * stretch:
            raise RefinementError("edge too close to the image border")
    lo_off, hi_off = ci - Rg - c, ci + Rg - c
    ok = room >= Rg
    for n_nb, r_nb in neighbours:
        d0, dg = U0 @ n_nb - r_nb, J1 @ n_nb
        ok &= np.maximum(d0 + lo_off * dg, d0 + hi_off * dg) < -keep_off
    if ok.sum() < 8:
        raise RefinementError("too few clean pixel lines along an edge")
    m, c, ci, U0, J1 = m[ok], c[ok], ci[ok], U0[ok], J1[ok]
    jn = J1 @ n_out
    if np.any(jn > 0) and np.any(jn < 0):
        raise RefinementError("edge direction ambiguous (folded distortion?)")
    flip = bool(jn[0] < 0)  # order each window from black to white
    offs = np.arange(-Rg, Rg + 1)
    if flip:
        offs = offs[::-1]
    rows = ci[:, None] + offs[None, :]
    mi = np.broadcast_to(m.astype(np.intp)[:, None], rows.shape)
    V = (image[rows, mi] if major == 0 else image[mi, rows]).astype(np.float64)
    xy = np.stack([mi, rows] if major == 0 else [rows, mi], axis=-1).astype(np.float64)
    return _Window(V, xy, U0, J1, c, ci, flip, R, Rg, n_out, n_lines)


def _basis(xy: np.ndarray, centre: np.ndarray, scale: float) -> np.ndarray:
    """Quadratic polynomial basis (..., 6) in normalised image coordinates."""
    x = (xy[..., 0] - centre[0]) / scale
    y = (xy[..., 1] - centre[1]) / scale
    return np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], axis=-1)


def _tail_slices(w: _Window) -> tuple[slice, slice]:
    """The black-side and white-side level tails of a window's rows."""
    return slice(0, w.Rg - w.R), slice(w.Rg + w.R + 1, 2 * w.Rg + 1)


@dataclass
class _Level:
    """One level surface (black or white) of a marker: ``coef`` (6,), ``cov`` (6, 6),
    ``var`` residual variance of one pixel (grey levels^2, outliers excluded) at the
    surface's ``mean`` level (grey levels, over the pixels used), and per window (edge)
    ``r2_var`` (k,): the sum over all its tail pixels (outliers included) of the squared
    residual over the pixel's predicted variance (:class:`PixelNoise`), and their ``count``
    (k,); ``quantum`` the grey-level step of its pixels (0: continuous data)."""

    coef: np.ndarray
    cov: np.ndarray
    var: float
    mean: float
    r2_var: np.ndarray
    count: np.ndarray
    quantum: float = 0.0


@dataclass(frozen=True)
class PixelNoise:
    """Pixel noise variance linear in the signal, ``var(I) = var0 + gain * I`` (grey
    levels^2; shot noise grows linearly with the signal, read noise and quantisation add a
    constant), through the measured variances of the black and white tails at their mean
    levels (:func:`_fit_levels`). Floored at a tenth of the smaller measured variance."""

    var0: float
    gain: float
    floor: float

    def __call__(self, level: np.ndarray) -> np.ndarray:
        return np.maximum(self.var0 + self.gain * np.asarray(level, float), self.floor)


def _level_chi2(levels: list[_Level]) -> tuple[np.ndarray, np.ndarray]:
    """Per edge: the chi-square per degree of freedom of its tails' residuals about the
    level surfaces against the pixel noise, every pixel counted (the surface fit rejected
    outliers; this does not), and its degrees of freedom (the pixels less their share of
    the 12 surface coefficients)."""
    count = sum(lv.count for lv in levels).astype(float)
    dof = np.maximum(count * (1.0 - 12.0 / max(count.sum(), 13.0)), 1.0)
    return sum(lv.r2_var for lv in levels) / dof, dof


def noise_index(black: float, var_black: float, white: float, var_white: float,
                quantum_black: float = 0.0, quantum_white: float = 0.0) -> float:
    """How the pixel noise grows with the signal between the black and the white level:
    ``ln(var_white / var_black) / ln(white / black)`` (grey levels and their variances,
    less the rounding variance ``quantum^2 / 12`` of each one's grey-level step). On a linear
    sensor the variance is read noise plus shot noise (proportional to the signal) plus
    PRNU (to its square): the index is about 1 when shot noise dominates at the black
    print, between 0 and 1 when read noise does, above 1 with PRNU. A display gamma ``g``
    makes the output grow as ``signal^(1/g)`` and its variance as ``signal^(2/g - 1)``: the
    index falls to about ``2 - g`` (2.2: -0.2). NaN (no verdict) when the levels are too
    close (white below 1.5 black) or not positive, or when the black's noise is below the
    rounding's (a noise-free render)."""
    qb, qw = quantum_black**2 / 12.0, quantum_white**2 / 12.0
    vb, vw = var_black - qb, var_white - qw
    if not (black > 0 and white > 1.5 * black and vb > qb and vw > 0):
        return float("nan")
    return float(np.log(vw / vb) / np.log(white / black))


def _quantum(v: np.ndarray) -> float:
    """The grey-level step of the data (1 for integer images, whatever their dtype now):
    the smallest gap between distinct values of a sample, 0 for continuous data."""
    u = np.unique(v[:: max(1, len(v) // 4000)])
    gaps = np.diff(u)
    return float(gaps.min()) if gaps.size else 0.0


def _robust_surface(v: np.ndarray, A: np.ndarray):
    """Least-squares surface ``A @ coef`` through grey levels ``v``, refitted once without
    outliers (dust, a data bit in the window). Outliers lie beyond 6 robust sigmas, the
    robust sigma (1.4826 MAD) floored at the data's grey-level step: on 8-bit frames with
    the black level's noise below a grey level (0.6 here) most residuals are the same
    integer off the surface, the MAD collapses to the surface's distance from that integer
    and a cut at 6 MAD would keep that one value only (variance 20-100x too small).
    Returns (coef, normal matrix, residuals of the pixels kept, kept mask)."""
    N = A.T @ A
    coef = np.linalg.solve(N, A.T @ v)
    r = v - A @ coef
    mad = 1.4826 * np.median(np.abs(r[:: max(1, len(r) // 4000)]))  # a subsample is enough
    keep = np.abs(r) <= 6.0 * max(mad, _quantum(v), 1e-9)
    if not keep.all():
        N = A[keep].T @ A[keep]
        coef = np.linalg.solve(N, A[keep].T @ v[keep])
        r = v[keep] - A[keep] @ coef
    return coef, N, r, keep


def _tails(wins: list[_Window], side: int, centre, scale):
    """Grey levels (m,), surface basis (m, 6) and per-window pixel counts (k,) of the
    black (``side`` 0) or white (1) tails of the windows ``wins``."""
    Vs, Bs = [], []
    for w in wins:
        sl = _tail_slices(w)[side]
        Vs.append(w.V[:, sl].ravel())
        Bs.append(_basis(w.xy[:, sl], centre, scale).reshape(-1, 6))
    return np.concatenate(Vs), np.concatenate(Bs), np.array([len(x) for x in Vs])


def _fit_levels(wins: list[_Window], centre, scale) -> tuple[list[_Level], PixelNoise]:
    """Black and white levels of the marker as quadratic surfaces in the image (vignetting,
    uneven light), from the window tails of all four edges (:class:`_Level` each), and the
    pixel noise they measure (:class:`PixelNoise`)."""
    levels, fitted = [], []
    for side in (0, 1):
        v, A, count = _tails(wins, side, centre, scale)
        coef, N, r, keep = _robust_surface(v, A)
        var = float(r @ r) / max(len(r) - 6, 1)
        fit = A @ coef
        levels.append(_Level(coef, var * np.linalg.inv(N), var, float(fit[keep].mean()),
                             np.zeros(len(count)), count, _quantum(v)))
        fitted.append((v, fit))
    black, white = levels
    gain = (white.var - black.var) / (white.mean - black.mean) if white.mean > black.mean else 0.0
    noise = PixelNoise(black.var - gain * black.mean, gain,
                       max(0.1 * min(black.var, white.var), 1e-12))
    for lv, (v, fit) in zip(levels, fitted):
        starts = np.concatenate([[0], np.cumsum(lv.count)[:-1]])
        lv.r2_var = np.add.reduceat((v - fit) ** 2 / noise(fit), starts)
    return levels, noise


@dataclass
class _EdgeFit:
    theta: float
    rho: float
    cov: np.ndarray  # (2, 2) of (theta, rho about the origin), point scatter only
    H: np.ndarray  # (2, 12) d (theta, rho) / d level coefficients [black 6, white 6]
    sigma: float
    contrast: float
    n: int
    rms: float
    chi2_dof: float
    coverage: float


def _line_fit(P: np.ndarray, n_hint: np.ndarray, D: np.ndarray):
    """Orthogonal-regression line through points P (N, 2), normal sign of ``n_hint``.

    Returns (theta, rho, cov (2, 2) from the point scatter, H = d(theta, rho)/d x for a
    common-mode offset ``D @ x`` of the points' normal positions, residuals).
    """
    c = P.mean(axis=0)
    Q = P - c
    _, _, Vt = np.linalg.svd(Q, full_matrices=False)
    n = Vt[1]
    if n @ n_hint < 0:
        n = -n
    t = np.array([-n[1], n[0]])
    r = Q @ n
    N = len(P)
    s2 = float(r @ r) / max(N - 2, 1)
    A = np.column_stack([Q @ t, -np.ones(N)])  # d r / d(theta, rho_c)
    AtAi = np.linalg.inv(A.T @ A)
    # rho about the origin: rho = rho_c + n . c, d rho = d rho_c + (t . c) d theta
    G = np.array([[1.0, 0.0], [t @ c, 1.0]])
    # a point displaced by +dn along n changes r by +dn, so the line follows with -AtAi A^T
    H = -G @ AtAi @ A.T @ D
    return float(np.arctan2(n[1], n[0])), float(n @ c), G @ (s2 * AtAi) @ G.T, H, r


def _measure(w: _Window, levels, noise: PixelNoise, centre, scale) -> _EdgeFit:
    """Partial-area edge points of one edge's windows with the marker's level surfaces,
    then a robust line fit."""
    cb, cw = levels[0].coef, levels[1].coef
    nt = w.Rg - w.R
    inner = slice(nt, w.Rg + w.R + 1)
    Bi = _basis(w.xy[:, inner], centre, scale)
    black, white = Bi @ cb, Bi @ cw
    C = white - black
    if np.any(C <= 0):
        raise RefinementError("no dark-to-light edge (marker border not darker than surround)")
    f = (w.V[:, inner] - black) / C
    S = f.sum(axis=1)
    o = w.R + 0.5 - S  # edge offset from the window centre towards white (minor-axis px)
    e = w.ci - o if w.flip else w.ci + o
    P = w.U0 + (e - w.c)[:, None] * w.J1
    # sensitivity of each point's normal position to the level coefficients:
    # d o / d black_ij = (1 - f_ij) / C_ij, d o / d white_ij = f_ij / C_ij
    jn = np.abs(w.J1 @ w.n_out)
    D = jn[:, None] * np.concatenate([np.einsum("ij,ijk->ik", (1.0 - f) / C, Bi),
                                      np.einsum("ij,ijk->ik", f / C, Bi)], axis=1)
    # transition width -> blur: sum f (1 - f) across a blurred step = sigma / sqrt(pi)
    fc = np.clip(f, 0.0, 1.0)
    sig = float(np.sqrt(np.pi) * np.median((fc * (1 - fc)).sum(axis=1) * jn
                                           / np.einsum("ij,ij->i", w.J1, w.J1)))
    # predicted variance of each point's normal position from the pixel noise at each
    # pixel's expected level (the noise the level tails measured, linear in the signal)
    var_pt = (noise(black + fc * C) / (C * C)).sum(axis=1) * jn * jn
    keep = np.ones(len(P), bool)
    theta, rho, cov, H, r = _line_fit(P, w.n_out, D)
    for _ in range(2):  # drop outlier lines (dust, a stray object), refit
        mad = 1.4826 * np.median(np.abs(r - np.median(r)))
        bad = np.abs(r) > max(5.0 * mad, 1e-6)
        if not bad.any() or (~bad).sum() < 8:
            break
        idx = np.flatnonzero(keep)
        keep[idx[bad]] = False
        theta, rho, cov, H, r = _line_fit(P[keep], w.n_out, D[keep])
    n = int(keep.sum())
    chi2_dof = float(np.sum(r * r / var_pt[keep]) / max(n - 2, 1))
    return _EdgeFit(theta, rho, cov, H, sig, float(np.mean(C)), n,
                    float(np.sqrt(np.mean(r * r))), chi2_dof, n / max(w.n_lines, 1))



def _initial_lines(a: np.ndarray) -> list[np.ndarray]:
    """Lines [theta, rho] (ideal px, outward normals) through adjacent corners a (4, 2)."""
    centre = a.mean(axis=0)
    lines = []
    for k in range(4):
        p, q = a[k], a[(k + 1) % 4]
        n = np.array([-(q - p)[1], (q - p)[0]])
        n /= np.linalg.norm(n)
        if n @ (p - centre) < 0:
            n = -n
        lines.append(np.array([np.arctan2(n[1], n[0]), n @ p]))
    return lines


def local_widths(corners_ideal: np.ndarray, cells: int, quiet_cells: float = 1.0) -> np.ndarray:
    """Narrowest image width (ideal px, across the edge) of the black border inside each edge
    and of the white quiet zone outside it, (4, 2) [inside, outside], from the perspective
    map of the square's corners (4, 2): a steep view foreshortens the cells across some
    edges far below ``side / cells``."""
    import cv2

    n = float(cells)
    sq = np.array([[0.0, 0.0], [n, 0.0], [n, n], [0.0, n]], np.float32)
    Hm = cv2.getPerspectiveTransform(sq, np.asarray(corners_ideal, np.float32))
    inward = np.array([[0.0, 1.0], [-1.0, 0.0], [0.0, -1.0], [1.0, 0.0]])
    s = np.array([0.1, 0.5, 0.9])
    out = np.zeros((4, 2))
    for k in range(4):
        p = sq[k] + s[:, None] * (sq[(k + 1) % 4] - sq[k])
        pts = np.concatenate([p, p + inward[k], p - quiet_cells * inward[k]]).reshape(-1, 1, 2)
        img = cv2.perspectiveTransform(pts.astype(np.float64), Hm).reshape(3, len(s), 2)
        t = img[0, -1] - img[0, 0]
        nrm = np.array([-t[1], t[0]]) / np.linalg.norm(t)
        out[k] = [np.abs((img[1] - img[0]) @ nrm).min(), np.abs((img[2] - img[0]) @ nrm).min()]
    return out


def refine_corners(image: np.ndarray, camera: Camera, coarse_px: np.ndarray,
                   cell_px: float | None = None, first_half_width_px: float = 8.0,
                   column_step: int = 1, max_passes: int = 6, quiet_cells: float = 1.0,
                   converged_px: float = 0.1) -> EdgeCorners:
    """Unbiased corners of a dark square from coarse corners (4, 2) (distorted px, TL TR BR
    BL) on ``image`` (2-D array, any dtype; full resolution); see the module docstring.

    ``cell_px``: approximate size of one marker cell in pixels (default side / 6); with the
    coarse corners it gives the number of cells, and the perspective map of the corners
    the narrowest width of the black border and of the quiet zone (``quiet_cells`` cells,
    at least) across each edge (:func:`local_widths`, re-taken from each pass's corners):
    the first window stays within 0.45 of it, later ones end their level tails 3 blur
    sigma + 1 px before the next boundary. ``first_half_width_px``: half-width of the
    first window (larger than the coarse corner error plus the blur). ``column_step`` > 1
    uses every n-th pixel line (faster,
    noisier, not biased). Passes: the first uses every 4th line in a wide window, the next
    every ``column_step``-th line in narrow windows about the fitted lines, until a pass
    moves the corners by less than ``converged_px`` (at most ``max_passes`` in all; two
    on ordinary views).
    Raises :class:`RefinementError` when an edge cannot be measured.
    """
    coarse = np.asarray(coarse_px, float).reshape(4, 2)
    a = _ideal(camera, coarse)
    side = np.mean(np.linalg.norm(a - np.roll(a, -1, axis=0), axis=1))
    if side < 16:
        raise RefinementError(f"marker too small ({side:.0f} px side)")
    cells = max(int(round(side / cell_px)), 3) if cell_px else 6
    width = local_widths(a, cells, quiet_cells).min(axis=1)
    if np.any(width < 4.0):
        raise RefinementError(f"edge too foreshortened (border {width.min():.1f} px wide)")
    centre, scale = coarse.mean(axis=0), max(side, 1.0)
    lines = _initial_lines(a)
    sig = np.full(4, 2.0)
    corners = np.array([_intersect(lines[k - 1], lines[k])[0] for k in range(4)])
    pas = 0
    while True:
        step = column_step if pas > 0 else max(column_step, 4)
        wins = _windows(image, camera, corners, lines, sig, width, step,
                        first_half_width_px if pas == 0 else 0.0)
        levels, noise = _fit_levels(wins, centre, scale)
        fits = [_measure(w, levels, noise, centre, scale) for w in wins]
        for k, fit in enumerate(fits):
            if not np.isfinite(fit.rho) or not (0.05 < fit.sigma < 0.45 * width[k]):
                raise RefinementError(f"edge {k}: implausible fit (blur {fit.sigma:.2f} px)")
        lines = [np.array([f.theta, f.rho]) for f in fits]
        sig = np.array([f.sigma for f in fits])
        new = np.array([_intersect(lines[k - 1], lines[k])[0] for k in range(4)])
        width = local_widths(new, cells, quiet_cells).min(axis=1)  # from the better corners
        moved = float(np.abs(new - corners).max())
        corners, pas = new, pas + 1
        if (pas > 1 and moved < converged_px) or pas >= max_passes:
            break
    return _result(camera, lines, fits, levels, pas)


def _windows(image, camera, corners, lines, sig, width, step, first_half_width_px):
    """Windows of the four edges about the current lines (:func:`_gather`); ``width`` (4,)
    px: the narrower of the black border and the quiet zone across each edge."""
    wins = []
    for k in range(4):
        if first_half_width_px > 0:  # first pass: blur unknown, wide windows
            reach = 0.45 * width[k]
            hw = min(max(first_half_width_px, 3.0 * sig[k] + 2.0), 0.6 * reach)
        else:  # the level tails end 3 blur sigma + 1 px before the next boundary
            reach = width[k] - 3.0 * sig[k] - 1.0
            hw = min(3.0 * sig[k] + 2.0, reach - 1.0)
            if hw < 2.5 * sig[k] + 0.5:
                raise RefinementError(f"edge {k}: black border or quiet zone too narrow for "
                                      f"the blur ({width[k]:.1f} px, blur {sig[k]:.2f} px)")
        lw = min(max(2.0 * hw, hw + 6.0), reach)
        nbs = []
        for j in ((k - 1) % 4, (k + 1) % 4):
            th, rh = lines[j]
            nbs.append((np.array([np.cos(th), np.sin(th)]), rh))
        keep_off = 3.0 * max(sig[(k - 1) % 4], sig[(k + 1) % 4]) + 1.5
        wins.append(_gather(image, camera, corners[k], corners[(k + 1) % 4], lines[k], hw,
                            lw, nbs, keep_off, step, 3.0 * sig[k] + 0.5))
    return wins


def _result(camera, lines, fits, levels, passes) -> EdgeCorners:
    """Corners, their covariance (independent point scatter per edge + the shared level
    surfaces) and the fit statistics."""
    cov_lev = np.zeros((12, 12))
    cov_lev[:6, :6], cov_lev[6:, 6:] = levels[0].cov, levels[1].cov
    Hall = np.concatenate([f.H for f in fits], axis=0)  # (8, 12)
    Cl = Hall @ cov_lev @ Hall.T
    for k in range(4):
        Cl[2 * k:2 * k + 2, 2 * k:2 * k + 2] += fits[k].cov
    level_chi2, level_dof = _level_chi2(levels)
    corners = np.zeros((4, 2))
    G = np.zeros((8, 8))
    for k in range(4):
        i, j = (k - 1) % 4, k
        x, D = _intersect(lines[i], lines[j])
        corners[k] = x
        G[2 * k:2 * k + 2, 2 * i:2 * i + 2] = D[:, :2]
        G[2 * k:2 * k + 2, 2 * j:2 * j + 2] = D[:, 2:]
    return EdgeCorners(
        corners_ideal=corners,
        corners_px=_distorted(camera, corners),
        cov_ideal=G @ Cl @ G.T,
        lines=np.array([[np.cos(t), np.sin(t), r] for t, r in lines]),
        sigma_px=np.array([f.sigma for f in fits]),
        contrast=np.array([f.contrast for f in fits]),
        n_points=np.array([f.n for f in fits]),
        rms_px=np.array([f.rms for f in fits]),
        chi2_dof=np.array([f.chi2_dof for f in fits]),
        coverage=np.array([f.coverage for f in fits]),
        passes=passes,
        level_chi2_dof=level_chi2,
        chi2_n_dof=np.array([max(f.n - 2, 1) for f in fits], float),
        level_n_dof=level_dof,
        noise_index=noise_index(levels[0].mean, levels[0].var, levels[1].mean, levels[1].var,
                                levels[0].quantum, levels[1].quantum),
    )
