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
   dropped (no corner pixels are used).
2. Black and white levels are fitted in the window tails, each linear along the edge
   (vignetting, uneven light); the normalised levels ``f = (I - black) / (white - black)``
   of a window sum to the white length it contains, which places the edge in that column
   (distorted px). The transition width gives the blur (``sigma``, pixel box included).
3. Edge points are mapped to ideal pixels (first-order expansion of the undistortion about
   an anchor in each column: exact to ~1e-6 px) and a straight line is fitted to them
   (orthogonal regression, MAD-based rejection of outlier columns). Three passes: a wide
   window about the coarse edge, then windows of ``R = 3 sigma + 2`` about the fitted line.
4. Corners are the intersections of adjacent lines (ideal pixels, so PnP needs no
   distortion); their covariance (8, 8) comes from the line-parameter covariances, which
   come from the scatter of the edge points about their lines (columns are independent:
   noise is independent per pixel).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import Camera


@dataclass(frozen=True)
class EdgeCorners:
    """Refined corners of one marker.

    ``corners_ideal`` (4, 2) ideal pixels, ``corners_px`` (4, 2) the same in distorted
    pixels (OpenCV convention), ``cov_ideal`` (8, 8) px^2 stacked u0, v0, u1, ...,
    ``lines`` (4, 3) ideal-pixel lines ``[nx, ny, rho]`` with outward normals (edge k runs
    from corner k to corner k+1), ``sigma_px`` (4,) fitted blur of each edge, ``contrast``
    (4,) white minus black level, ``n_points`` (4,) edge points (columns) used, ``rms_px``
    (4,) RMS scatter of the edge points about their line (ideal px)."""

    corners_ideal: np.ndarray
    corners_px: np.ndarray
    cov_ideal: np.ndarray
    lines: np.ndarray
    sigma_px: np.ndarray
    contrast: np.ndarray
    n_points: np.ndarray
    rms_px: np.ndarray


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
class _EdgeFit:
    theta: float
    rho: float
    cov: np.ndarray  # (2, 2) of (theta, rho about the origin)
    sigma: float
    contrast: float
    n: int
    rms: float


def _line_fit(P: np.ndarray, n_hint: np.ndarray, D: np.ndarray | None = None,
              cov_common: np.ndarray | None = None):
    """Orthogonal-regression line through points P (N, 2) with the normal's sign of
    ``n_hint``; returns (theta, rho, cov (2, 2), residuals).

    The covariance has two parts: independent point scatter (from the residuals) and, when
    given, a common-mode error of the points' normal offsets ``D @ x`` with ``cov(x) =
    cov_common`` (the grey-level estimates shared by all columns).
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
    cov_c = s2 * AtAi
    if D is not None:
        Hm = AtAi @ A.T @ D  # line parameters from a common-mode offset of the points
        cov_c = cov_c + Hm @ cov_common @ Hm.T
    # rho about the origin: rho = rho_c + n . c, d rho = d rho_c + (t . c) d theta
    G = np.array([[1.0, 0.0], [t @ c, 1.0]])
    return float(np.arctan2(n[1], n[0])), float(n @ c), G @ cov_c @ G.T, r


def _fit_edge(image, camera: Camera, a_id, b_id, line, half_width, level_width, neighbours,
              keep_off, step) -> _EdgeFit:
    """Partial-area edge points of the edge a->b (ideal px): sums over windows of normal
    half-width ``half_width`` about the current ``line`` (theta, rho), grey levels from the
    pixels between ``half_width`` and ``level_width`` on either side; then a line fit."""
    H, W = image.shape[:2]
    n_out = np.array([np.cos(line[0]), np.sin(line[0])])
    # the current line, clipped to the segment, in distorted pixels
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
    m = np.arange(lo, hi + 1, step, dtype=float)
    c = np.interp(m, pm, pn)
    stretch = np.sqrt(1.0 + (d[minor] / d[major]) ** 2)
    R = int(np.ceil(half_width * stretch))
    Rg = max(int(np.ceil(level_width * stretch)), R + 2)
    offs = np.arange(-Rg, Rg + 1)
    ci = np.rint(c).astype(np.intp)
    rows = ci[:, None] + offs[None, :]
    # anchors on the edge with the undistortion Jacobian along the window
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
    u = U0[:, None, :] + (rows - c[:, None])[..., None] * J1[:, None, :]
    ok = np.all((rows >= 0) & (rows <= n_minor - 1), axis=1)
    for n_nb, r_nb in neighbours:
        ok &= np.all((u @ n_nb - r_nb) < -keep_off, axis=1)
    if ok.sum() < 8:
        raise RefinementError("too few clean pixel lines along an edge")
    m, c, ci, rows, u, U0, J1 = m[ok], c[ok], ci[ok], rows[ok], u[ok], U0[ok], J1[ok]
    mi = np.broadcast_to(m.astype(np.intp)[:, None], rows.shape)
    V = (image[rows, mi] if major == 0 else image[mi, rows]).astype(np.float64)
    s = u @ n_out - line[1]  # signed normal distance (ideal px), white outside (> 0)
    tau = ((U0 - foot) @ tdir) / L * 2.0 - 1.0  # -1..1 along the edge
    inner = slice(Rg - R, Rg + R + 1)  # the summed window
    tails = np.zeros(s.shape, bool)
    tails[:, : Rg - R] = True
    tails[:, Rg + R + 1:] = True
    levels, lev_cov = [], []
    for mask in (tails & (s < 0), tails & (s > 0)):
        if (mask.sum(axis=1) > 0).sum() < 8:
            raise RefinementError("edge window has no flat black or white part")
        tt = np.broadcast_to(tau[:, None], s.shape)[mask]
        A = np.column_stack([np.ones_like(tt), tt])
        coef, *_ = np.linalg.lstsq(A, V[mask], rcond=None)
        res = V[mask] - A @ coef
        lev_cov.append(float(res @ res) / max(len(res) - 2, 1) * np.linalg.inv(A.T @ A))
        levels.append(coef[0] + coef[1] * tau)
    black, white = levels
    C = white - black
    if np.any(C <= 0):
        raise RefinementError("no dark-to-light edge (marker border not darker than surround)")
    f = (V[:, inner] - black[:, None]) / C[:, None]
    S = f.sum(axis=1)
    # white lies towards larger minor index where the outward normal points that way
    jn = J1 @ n_out
    sgn = np.where(jn > 0, 1.0, -1.0)
    e = np.where(jn > 0, ci + R + 0.5 - S, ci - R - 0.5 + S)
    P = U0 + (e - c)[:, None] * J1
    # sensitivity of each point's normal offset to the levels [b0, b1, w0, w1]
    nb = (1.0 - f).sum(axis=1)
    nw = S
    Dm = (sgn * np.abs(jn) / C)[:, None] * np.column_stack([nb, nb * tau, nw, nw * tau])
    Dm = Dm * sgn[:, None]
    cov_lev = np.zeros((4, 4))
    cov_lev[:2, :2], cov_lev[2:, 2:] = lev_cov
    # transition width -> blur: sum f (1 - f) across a blurred step = sigma / sqrt(pi)
    fc = np.clip(f, 0.0, 1.0)
    sig = float(np.sqrt(np.pi) * np.median((fc * (1 - fc)).sum(axis=1) * np.abs(jn)
                                           / np.linalg.norm(J1, axis=1) ** 2))
    keep = np.ones(len(P), bool)
    theta, rho, cov, r = _line_fit(P, n_out, Dm, cov_lev)
    for _ in range(2):  # drop outlier columns (dust, a stray object), refit
        mad = 1.4826 * np.median(np.abs(r - np.median(r)))
        bad = np.abs(r) > max(5.0 * mad, 1e-6)
        if not bad.any() or (~bad).sum() < 8:
            break
        idx = np.flatnonzero(keep)
        keep[idx[bad]] = False
        theta, rho, cov, r = _line_fit(P[keep], n_out, Dm[keep], cov_lev)
    return _EdgeFit(theta, rho, cov, sig, float(np.mean(C)), int(keep.sum()),
                    float(np.sqrt(np.mean(r * r))))


def refine_corners(image: np.ndarray, camera: Camera, coarse_px: np.ndarray,
                   cell_px: float | None = None, first_half_width_px: float = 8.0,
                   column_step: int = 1, passes: int = 3) -> EdgeCorners:
    """Unbiased corners of a dark square from coarse corners (4, 2) (distorted px, TL TR BR
    BL) on ``image`` (2-D array, any dtype; full resolution); see the module docstring.

    ``cell_px``: approximate size of one marker cell in pixels (windows stay within the
    black border and the white quiet zone: at most 0.45 cell; default side / 6).
    ``first_half_width_px``: half-width of the first window (larger than the coarse corner
    error plus the blur). ``column_step`` > 1 uses every n-th pixel line (faster, noisier,
    not biased). Raises :class:`RefinementError` when an edge cannot be measured.
    """
    coarse = np.asarray(coarse_px, float).reshape(4, 2)
    a = _ideal(camera, coarse)
    side = np.mean(np.linalg.norm(a - np.roll(a, -1, axis=0), axis=1))
    if side < 16:
        raise RefinementError(f"marker too small ({side:.0f} px side)")
    cell = cell_px if cell_px is not None else side / 6.0
    centre = a.mean(axis=0)
    lines = []  # [theta, rho] ideal px, outward normal
    for k in range(4):
        p, q = a[k], a[(k + 1) % 4]
        n = np.array([-(q - p)[1], (q - p)[0]])
        n /= np.linalg.norm(n)
        if n @ (p - centre) < 0:
            n = -n
        lines.append(np.array([np.arctan2(n[1], n[0]), n @ p]))
    sig = np.full(4, 2.0)
    fits = [None] * 4
    max_hw = 0.45 * cell
    for pas in range(passes):
        corners = np.array([_intersect(lines[k - 1], lines[k])[0] for k in range(4)])
        new_lines = list(lines)
        for k in range(4):
            hw = max(first_half_width_px, 3 * sig[k] + 2) if pas == 0 else 3.0 * sig[k] + 2.0
            hw = min(hw, 0.6 * max_hw)
            lw = min(max(2.0 * hw, hw + 6.0), max_hw)
            nbs = []
            for j in ((k - 1) % 4, (k + 1) % 4):
                th, rh = lines[j]
                nbs.append((np.array([np.cos(th), np.sin(th)]), rh))
            keep_off = 3.0 * max(sig[(k - 1) % 4], sig[(k + 1) % 4]) + 1.5
            fit = _fit_edge(image, camera, corners[k], corners[(k + 1) % 4], lines[k], hw, lw,
                            nbs, keep_off, column_step)
            if not np.isfinite(fit.rho) or not (0.05 < fit.sigma < max_hw):
                raise RefinementError(f"edge {k}: implausible fit (blur {fit.sigma:.2f} px)")
            new_lines[k] = np.array([fit.theta, fit.rho])
            fits[k] = fit
        lines = new_lines
        sig = np.array([f.sigma for f in fits])
    corners = np.zeros((4, 2))
    Cl = np.zeros((8, 8))
    G = np.zeros((8, 8))
    for k in range(4):
        Cl[2 * k:2 * k + 2, 2 * k:2 * k + 2] = fits[k].cov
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
        sigma_px=sig,
        contrast=np.array([f.contrast for f in fits]),
        n_points=np.array([f.n for f in fits]),
        rms_px=np.array([f.rms for f in fits]),
    )
