"""Unbiased chessboard (X-) corners: least-squares fit of a blurred two-line corner model.

Why not ``cv2.cornerSubPix`` alone: it solves for the point where image gradients are
orthogonal to the lines to it, in a window re-sampled by bilinear interpolation about the
current estimate; interpolation smooths the image differently at different sub-pixel
phases, so the answer is pulled towards the pixel grid (a phase-dependent bias that no
averaging removes), and it weights pixels by gradient only.

Model (per corner, in a window of pixels ``p`` that holds only the two edges through the
corner -- no marker, no other corner, see ``half_extent_mm``)::

    I(p) = L(p) + A(p) * erf(d1 / (sqrt(2) s)) * erf(d2 / (sqrt(2) s)),
    d_k = n_k . (p - c),  n_k = (cos theta_k, sin theta_k),
    L, A linear in p (vignetting, uneven light)

with 11 parameters: the corner ``c`` (2), the two edge normals ``theta_1, theta_2``, the
blur ``s`` and six linear coefficients, fitted by damped Gauss-Newton, all corners of a
frame at once (NumPy-vectorised: ~100 corners cost one small batched solve per iteration,
much less than a ``scipy.optimize.least_squares`` call per corner).

Why it is unbiased although the true image is not this model (non-orthogonal edges, box
pixels, whatever point-symmetric PSF): the imaged pattern of two straight lines through
``c`` is point-symmetric about ``c`` (the checker value is ``sign(d1) sign(d2)``), area
sampling and a symmetric PSF keep it so, and so is the model. Their difference is then
even about ``c`` while the model's derivative with respect to ``c`` is odd, so the normal
equations vanish at the true corner: the misfit changes the residual, not the corner. The
misfit is confined to a few blur widths about ``c`` (along each edge far from the corner
the model is the exact blurred edge), so the window's edges do not matter, and the lattice
sum equals the integral up to terms of order ``exp(-2 pi^2 s^2)`` (Poisson summation; 1e-4
for s = 0.7 px). Linear light gradients are odd terms that would bias the corner: they
are fitted. Residual bias measured on exact renders: see tests/vision/test_intrinsics_corners.py.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import erf, owens_t


@dataclass(frozen=True)
class XCornerFit:
    """Refined corners of one frame: ``uv`` (n, 2) px (OpenCV convention), ``cov`` (n, 2, 2)
    px^2 from the fit residuals, ``sigma_px`` (n,) fitted blur, ``rms`` (n,) residual RMS
    (grey levels), ``n_pixels`` (n,) window pixels used, ``ok`` (n,) bool (converged,
    enough pixels, moved less than ``max_shift_px`` from the start)."""

    uv: np.ndarray
    cov: np.ndarray
    sigma_px: np.ndarray
    rms: np.ndarray
    n_pixels: np.ndarray
    ok: np.ndarray


def _windows(image, uv0, radius_px):
    """Pixel coordinates (n, m, 2) of a (2R+1)^2 window about each rounded start corner and
    their grey levels (n, m); pixels outside the image get weight 0 via ``inb`` (n, m)."""
    H, W = image.shape
    R = int(radius_px)
    oy, ox = np.mgrid[-R:R + 1, -R:R + 1]
    off = np.column_stack([ox.ravel(), oy.ravel()]).astype(float)
    P = np.rint(uv0)[:, None, :] + off[None]
    inb = (P[..., 0] >= 0) & (P[..., 0] < W) & (P[..., 1] >= 0) & (P[..., 1] < H)
    Pi = np.clip(P.astype(int), 0, [W - 1, H - 1])
    return P, image[Pi[..., 1], Pi[..., 0]].astype(float), inb


def _pack(P, vals, inb, c, Ainv, reach_mm):
    """Keep only the pixels (padded to a common count) within ``reach_mm`` of the start in
    board-local coordinates: the weights of every later centre stay inside."""
    b = np.einsum("nij,nmj->nmi", Ainv, P - c[:, None, :])
    keep = inb & np.all(np.abs(b) < reach_mm[:, None, None], axis=2)
    k = max(int(keep.sum(axis=1).max()), 1)
    idx = np.argsort(~keep, axis=1, kind="stable")[:, :k]
    take = lambda a: np.take_along_axis(a, idx if a.ndim == 2 else idx[..., None], axis=1)
    return take(P), take(vals), take(keep)


def _weights(P, c, Ainv, lim_mm, inb):
    """Weights (n, m) even about the corner ``c`` (n, 2): a smooth taper
    ``(1 - (b_x/lim)^2)^2 (1 - (b_y/lim)^2)^2`` of the board-local coordinates
    ``b = A^-1 (p - c)`` (mm), zero outside the square of half-width ``lim_mm`` (a Tukey
    window, flat to half the width, gave 1.4x noisier corners on renders)."""
    b = np.abs(np.einsum("nij,nmj->nmi", Ainv, P - c[:, None, :]) / lim_mm[:, None, None])
    t = np.clip(1.0 - b ** 2, 0.0, None) ** 2
    return t[..., 0] * t[..., 1] * inb


def _checker(a, b, rho):
    """Gaussian-blurred checker ``E[sign(D1) sign(D2)]``, (D1, D2) normal with means (a, b)
    (n, m), unit variances and correlation rho (n,) (two edges at any angle), and its
    derivatives d/da, d/db, d/drho. Owen's T function gives the bivariate normal CDF where
    both edges are within 6 blur sigmas; elsewhere the exact limits (one blurred edge, or the
    sign product) are used, equal to 1e-9."""
    near_a, near_b = np.abs(a) < 6.0, np.abs(b) < 6.0
    sa, sb = np.where(a >= 0, 1.0, -1.0), np.where(b >= 0, 1.0, -1.0)
    ea, eb = erf(a / np.sqrt(2)), erf(b / np.sqrt(2))
    phi_a = np.exp(-0.5 * a * a) / np.sqrt(2 * np.pi)
    phi_b = np.exp(-0.5 * b * b) / np.sqrt(2 * np.pi)
    C = np.where(near_a, ea, sa) * np.where(near_b, eb, sb)
    dCa = np.where(near_a & ~near_b, 2 * phi_a * sb, 0.0)
    dCb = np.where(near_b & ~near_a, 2 * phi_b * sa, 0.0)
    dCr = np.zeros_like(a)
    i, j = np.nonzero(near_a & near_b)
    if i.size:
        x, y, r = a[i, j], b[i, j], rho[i]
        sq = np.sqrt(1.0 - r ** 2)
        x = np.where(np.abs(x) < 1e-12, 1e-12, x)
        y = np.where(np.abs(y) < 1e-12, 1e-12, y)
        beta = np.where(x * y > 0, 0.0, 0.5)
        C[i, j] = 1.0 - 4.0 * (owens_t(x, (y - r * x) / (x * sq)) + owens_t(y, (x - r * y) / (y * sq))
                               + beta)
        dCa[i, j] = 2 * phi_a[i, j] * erf((y - r * x) / (np.sqrt(2) * sq))
        dCb[i, j] = 2 * phi_b[i, j] * erf((x - r * y) / (np.sqrt(2) * sq))
        dCr[i, j] = 2 / (np.pi * sq) * np.exp(-(x * x - 2 * r * x * y + y * y) / (2 * sq * sq))
    return C, dCa, dCb, dCr


def _model(q, P, ref):
    """Model values (n, m) and Jacobian (n, m, 11) for parameters q (n, 11):
    cx, cy, theta1, theta2, s, l0, lx, ly, a0, ax, ay (linear terms about ``ref``)."""
    c, th1, th2, s = q[:, :2], q[:, 2], q[:, 3], q[:, 4]
    D = P - c[:, None, :]
    n1 = np.stack([np.cos(th1), np.sin(th1)], -1)
    n2 = np.stack([np.cos(th2), np.sin(th2)], -1)
    sc = s[:, None]
    a = np.einsum("nmi,ni->nm", D, n1) / sc
    b = np.einsum("nmi,ni->nm", D, n2) / sc
    t1 = np.einsum("nmi,ni->nm", D, np.stack([-n1[:, 1], n1[:, 0]], -1)) / sc
    t2 = np.einsum("nmi,ni->nm", D, np.stack([-n2[:, 1], n2[:, 0]], -1)) / sc
    rho = np.clip(np.cos(th1 - th2), -0.98, 0.98)
    Pat, dCa, dCb, dCr = _checker(a, b, rho)
    sin12 = np.sin(th1 - th2)[:, None]
    dx, dy = (P[..., 0] - ref[:, None, 0]), (P[..., 1] - ref[:, None, 1])
    amp = q[:, 8, None] + q[:, 9, None] * dx + q[:, 10, None] * dy
    M = q[:, 5, None] + q[:, 6, None] * dx + q[:, 7, None] * dy + amp * Pat
    J = np.empty(M.shape + (11,))
    J[..., 0] = -amp * (dCa * n1[:, None, 0] + dCb * n2[:, None, 0]) / sc
    J[..., 1] = -amp * (dCa * n1[:, None, 1] + dCb * n2[:, None, 1]) / sc
    J[..., 2] = amp * (dCa * t1 - dCr * sin12)
    J[..., 3] = amp * (dCb * t2 + dCr * sin12)
    J[..., 4] = -amp * (dCa * a + dCb * b) / sc
    J[..., 5], J[..., 6], J[..., 7] = 1.0, dx, dy
    J[..., 8], J[..., 9], J[..., 10] = Pat, dx * Pat, dy * Pat
    return M, J


def _solve(JtJ, Jtr, lam):
    d = np.diagonal(JtJ, axis1=1, axis2=2)
    eye = np.eye(JtJ.shape[1])[None]
    floor = (1e-12 * d.max(axis=1) + 1e-300)[:, None, None]
    Ad = JtJ + lam[:, None, None] * eye * d[:, :, None] + eye * floor
    return np.linalg.solve(Ad, Jtr[..., None])[..., 0]


def _initial(P, vals, w, uv0, A, sigma0_px):
    """Starting parameters: edge normals from the board directions, linear terms by linear
    least squares."""
    n = len(uv0)
    q = np.zeros((n, 11))
    q[:, :2] = uv0
    for k in (0, 1):  # the edge along board axis k has the normal perpendicular to A[:, :, k]
        t = A[:, :, k]
        q[:, 2 + k] = np.arctan2(t[:, 0], -t[:, 1])
    q[:, 4] = sigma0_px
    ref = np.rint(uv0)
    _, J = _model(q, P, ref)
    L = J[..., 5:] * np.sqrt(w)[..., None]
    LtL = np.einsum("nmi,nmj->nij", L, L) + 1e-9 * np.eye(6)
    q[:, 5:] = np.linalg.solve(LtL, np.einsum("nmi,nm->ni", L, vals * np.sqrt(w))[..., None])[..., 0]
    return q, ref


def _normal_equations(J, w, r):
    Jw = J * w[..., None]
    Jt = Jw.transpose(0, 2, 1)
    return Jt @ J, (Jt @ r[..., None])[..., 0]


def fit_xcorners(image: np.ndarray, uv0: np.ndarray, A: np.ndarray, half_extent_mm,
                 radius_px: int = 28, sigma0_px: float = 1.0, rounds: int = 3,
                 iterations: int = 4, max_shift_px: float = 2.0,
                 min_weight: float = 15.0) -> XCornerFit:
    """Refine chessboard corners of one grey image.

    image : (H, W) grey levels (any dtype). uv0 : (n, 2) starting corners (px, within ~1 px).
    A : (n, 2, 2) local board-to-image map at each corner, column k = image displacement
        (px) per mm along board axis k (from a homography or a camera model).
    half_extent_mm : scalar or (n,): half-width of the square about each corner (board mm)
        that holds only the two edges (:attr:`vision.board.Board.quiet_mm`).
    radius_px : window half-width (px); the weights (a smooth taper, even about the current
        corner in board-local coordinates) vanish ``3 sigma0 + 1`` px inside the quiet
        square and inside the window. ``rounds`` re-centre the weights on the estimate,
        each followed by ``iterations`` damped Gauss-Newton steps.
    """
    uv0 = np.asarray(uv0, float).reshape(-1, 2)
    A = np.asarray(A, float).reshape(-1, 2, 2)
    n = len(uv0)
    half = np.broadcast_to(np.asarray(half_extent_mm, float), (n,))
    H, W = np.shape(image)
    inside = np.all((uv0 > 2) & (uv0 < [W - 3, H - 3]), axis=1) & (np.abs(np.linalg.det(A)) > 1e-9)
    out = XCornerFit(uv0.copy(), np.full((n, 2, 2), np.nan), np.full(n, np.nan), np.full(n, np.nan),
                     np.zeros(n, int), np.zeros(n, bool))
    if not inside.any():
        return out
    fit = _fit(np.asarray(image), uv0[inside], A[inside], half[inside], radius_px, sigma0_px,
               rounds, iterations, max_shift_px, min_weight)
    for name in ("uv", "cov", "sigma_px", "rms", "n_pixels", "ok"):
        getattr(out, name)[inside] = getattr(fit, name)
    return out


def _fit(img, uv0, A, half, radius_px, sigma0_px, rounds, iterations, max_shift_px, min_weight):
    n = len(uv0)
    Ainv = np.linalg.inv(A)
    mm_per_px = np.linalg.norm(Ainv, ord=2, axis=(1, 2))
    px_per_mm = np.linalg.norm(A, ord=2, axis=(1, 2))
    lim = np.minimum(half - (3 * sigma0_px + 1.0) * mm_per_px,
                     (radius_px - 1.5) / (np.sqrt(2) * px_per_mm))
    lim = np.maximum(lim, 1e-6)
    P, vals, inb = _windows(img, uv0, radius_px)
    P, vals, inb = _pack(P, vals, inb, uv0, Ainv, lim * 1.2 + mm_per_px)
    w = _weights(P, uv0, Ainv, lim, inb)
    usable = w.sum(axis=1) >= min_weight
    inb = inb & usable[:, None]
    w = w * usable[:, None]
    q, ref = _initial(P, vals, w, uv0, A, sigma0_px)
    lam = np.full(n, 1e-3)
    for _ in range(rounds):
        w = _weights(P, q[:, :2], Ainv, lim, inb)
        M, J = _model(q, P, ref)
        cost = (w * (vals - M) ** 2).sum(axis=1)
        start = q[:, :2].copy()
        for _ in range(iterations):
            JtJ, Jtr = _normal_equations(J, w, vals - M)
            step = _solve(JtJ, Jtr, lam)
            qn = q + step
            qn[:, 4] = np.clip(qn[:, 4], 0.3, 5.0)
            Mn, Jn = _model(qn, P, ref)
            cn = (w * (vals - Mn) ** 2).sum(axis=1)
            better = cn <= cost
            q[better], M[better], J[better], cost[better] = qn[better], Mn[better], Jn[better], cn[better]
            lam = np.where(better, lam * 0.3, lam * 10.0)
            if np.all(better) and np.abs(step[:, :2]).max() < 1e-6:
                break
        if np.abs(q[:, :2] - start).max() < 1e-6:
            break
    w = _weights(P, q[:, :2], Ainv, lim, inb)
    M, J = _model(q, P, ref)
    r = vals - M
    wsum, w2sum = w.sum(axis=1), (w ** 2).sum(axis=1)
    n_eff = wsum ** 2 / np.maximum(w2sum, 1e-12)  # Kish effective number of pixels
    s2 = (w * r ** 2).sum(axis=1) / np.maximum(wsum * (1 - 11 / np.maximum(n_eff, 12)), 1e-12)
    JtJ, _ = _normal_equations(J, w, r)
    JtW2J, _ = _normal_equations(J, w ** 2, r)
    with np.errstate(invalid="ignore"):
        Hinv = np.linalg.pinv(JtJ)
        cov = (Hinv @ JtW2J @ Hinv)[:, :2, :2] * s2[:, None, None]  # sandwich: weights != 1/var
    shift = np.linalg.norm(q[:, :2] - uv0, axis=1)
    ok = usable & (wsum >= min_weight) & (shift < max_shift_px) & np.all(np.isfinite(q), axis=1)
    ok &= np.abs(q[:, 8]) > 0
    return XCornerFit(q[:, :2].copy(), cov, q[:, 4].copy(), np.sqrt(s2), n_eff.round().astype(int), ok)
