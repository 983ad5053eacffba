"""The lens's misfit to the calibrated model, in the intrinsics' uncertainty.

``s^2 (J^T J)^-1`` of the bundle (vision/bundle.py) treats every residual as independent
noise. A lens whose distortion the model cannot represent leaves a smooth field that every
frame shares: the fit absorbs part of it into fx, cx, cy and the distortion terms, and the
covariance does not see it (errors of 7 sigma on the lab world's trefoil lens). As mrcal
does with the difference to a richer model, the bundle is run again with the model plus a
low-order field that no OpenCV model holds (:data:`FIELD_TERMS`, on the distorted
normalised coordinates ``z = x + i y``):

=====================  ======================================================
``conj(z)^2``          trefoil (3-fold): a decentred or stressed element
``conj(z)^3``          4-fold cubic
``conj(z) |z|^2``      2-fold cubic
``z^3``                2-fold cubic (the other handedness)
``i z |z|^2``          radial twist (a rotation growing with r^2)
=====================  ======================================================

each with a complex coefficient (the twist a real one): 9 extra parameters. When the richer
fit lowers the residuals by more than noise can (chi-square of the drop against its 11
degrees of freedom, p < ``ALPHA``), the model has a misfit, and the reported covariance of
the model's parameters becomes ``C_rich + delta delta^T``: ``delta`` the model's estimate
minus the richer one (the bias the misfit leaves), ``C_rich`` the richer fit's own noise
covariance of the same parameters. The projection uncertainty map becomes
``sqrt(|projection difference of the two fits|^2 + sigma_rich^2)``: the richer model's
noise map grows where no board reached (its extra terms are free there), so the map covers
the image regions the data do not reach. Without a significant drop nothing changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vision.bundle import MODELS, NO_CONSTRAINTS, BundleResult, Constraints, Observations

ALPHA = 1e-3  # significance of the richer model's residual drop that declares a misfit
# (complex function g, dg/dz, dg/dconj(z), real parts used: 2 = full complex coefficient)
FIELD_TERMS = (
    ("conj(z)^2", lambda z, zc: zc ** 2, lambda z, zc: 0 * z, lambda z, zc: 2 * zc, 2),
    ("conj(z)^3", lambda z, zc: zc ** 3, lambda z, zc: 0 * z, lambda z, zc: 3 * zc ** 2, 2),
    ("conj(z)|z|^2", lambda z, zc: z * zc ** 2, lambda z, zc: zc ** 2, lambda z, zc: 2 * z * zc, 2),
    ("z^3", lambda z, zc: z ** 3, lambda z, zc: 3 * z ** 2, lambda z, zc: 0 * z, 2),
    ("i z|z|^2", lambda z, zc: 1j * z * z * zc, lambda z, zc: 2j * z * zc, lambda z, zc: 1j * z * z, 1),
)
N_FIELD = sum(t[4] for t in FIELD_TERMS)


def field_basis(xy: np.ndarray):
    """Basis of the extra field at distorted normalised points ``xy`` (n, 2): ``B`` (n, 2, m)
    (displacement per coefficient) and its derivatives ``dBx``, ``dBy`` (n, 2, m) along x, y."""
    z = xy[:, 0] + 1j * xy[:, 1]
    zc = np.conj(z)
    cols, dx, dy = [], [], []
    for _, g, gz, gzc, parts in FIELD_TERMS:
        G, Gz, Gzc = g(z, zc), gz(z, zc), gzc(z, zc)
        Gx, Gy = Gz + Gzc, 1j * (Gz - Gzc)  # Wirtinger: d/dx, d/dy
        for k in range(parts):  # coefficient a (k = 0) and b (k = 1) of (a + i b) g
            f = 1.0 if k == 0 else 1j
            cols.append(f * G)
            dx.append(f * Gx)
            dy.append(f * Gy)
    stack = lambda c: np.stack([np.stack([v.real, v.imag], axis=1) for v in c], axis=2)
    return stack(cols), stack(dx), stack(dy)


def _project_rich(theta, c, model, obj, rvec, tvec, jac=False):
    """Pixels (k, 2) of the model plus the field; with ``jac`` also d/d(theta) (k, 2, p),
    d/dc (k, 2, m), d/dpose (k, 2, 6)."""
    import cv2

    nd = MODELS[model]
    d = np.zeros(12)
    d[:nd] = theta[4:]
    xd, J = cv2.projectPoints(np.asarray(obj, float), rvec, tvec, np.eye(3), d)
    xd = xd.reshape(-1, 2)
    B, dBx, dBy = field_basis(xd)
    xe = xd + B @ c
    fx, fy, cx, cy = theta[:4]
    uv = xe * [fx, fy] + [cx, cy]
    if not jac:
        return uv, None, None, None
    J = J.reshape(-1, 2, J.shape[1])
    M = np.eye(2)[None] + np.stack([dBx @ c, dBy @ c], axis=2)  # d xe / d xd
    F = np.array([fx, fy])[None, :, None]
    Jpose = F * np.einsum("kij,kjp->kip", M, J[:, :, :6])
    Jth = np.zeros((len(xd), 2, 4 + nd))
    Jth[:, 0, 0], Jth[:, 1, 1], Jth[:, 0, 2], Jth[:, 1, 3] = xe[:, 0], xe[:, 1], 1.0, 1.0
    Jth[:, :, 4:] = F * np.einsum("kij,kjp->kip", M, J[:, :, 10:10 + nd])
    return uv, Jth, F * B, Jpose


@dataclass(frozen=True)
class Misfit:
    """The comparison with the richer model. ``significant`` (bool), ``p_value``,
    ``chi2_drop`` (the residual drop over the noise variance, ``n_extra`` dof),
    ``rms_px`` / ``rich_rms_px`` (per point, as OpenCV), ``delta`` (p,) model minus richer
    estimate, ``cov`` (p, p) the model's covariance with the misfit (the bundle's own when
    not significant), ``rich_theta`` (p,), ``rich_field`` (m,), ``rich_cov`` (p+m, p+m)."""

    significant: bool
    p_value: float
    chi2_drop: float
    n_extra: int
    rms_px: float
    rich_rms_px: float
    delta: np.ndarray
    cov: np.ndarray
    rich_theta: np.ndarray
    rich_field: np.ndarray
    rich_cov: np.ndarray
    model: str

    def to_dict(self, names) -> dict:
        return {"method": "difference to a richer model (the model plus the low-order field "
                "of vision/misfit.py), chi-square test of its residual drop",
                "significant": bool(self.significant), "p_value": float(self.p_value),
                "chi2_drop": float(self.chi2_drop), "extra_parameters": int(self.n_extra),
                "reprojection_rms_px": float(self.rms_px),
                "rich_reprojection_rms_px": float(self.rich_rms_px),
                "delta": {k: float(v) for k, v in zip(names, self.delta)},
                "rich_field": {t: float(v) for t, v in zip(_field_names(), self.rich_field)}}


def _field_names():
    out = []
    for name, *_, parts in FIELD_TERMS:
        out += [f"re {name}"] + ([f"im {name}"] if parts == 2 else [])
    return out


def _masks(bundle: BundleResult, point_outlier_sigma: float = 5.0):
    """The bundle's point outlier rule on its final residuals (the points it kept)."""
    r = np.concatenate(bundle.residuals)
    sigma = 1.4826 * np.median(np.abs(r)) + 1e-12
    lim = point_outlier_sigma * sigma * np.sqrt(2)
    return [np.linalg.norm(rf, axis=1) <= lim for rf in bundle.residuals]


def _rich_problem(obs, model, masks, E, c0):
    p, nt = E.shape[1], E.shape[0]
    nf = len(masks)

    def split(x):
        return E @ x[:p] + c0, x[p:p + N_FIELD], x[p + N_FIELD:].reshape(nf, 6)

    def fun(x):
        th, c, poses = split(x)
        return np.concatenate([(_project_rich(th, c, model, obs.obj_mm[f][m], poses[f, :3],
                                              poses[f, 3:])[0] - obs.uv_px[f][m]).ravel()
                               for f, m in enumerate(masks)])

    def jac(x):
        th, c, poses = split(x)
        rows = []
        for f, m in enumerate(masks):
            _, Jth, Jc, Jp = _project_rich(th, c, model, obs.obj_mm[f][m], poses[f, :3],
                                           poses[f, 3:], jac=True)
            k = len(Jth)
            J = np.zeros((k, 2, p + N_FIELD + 6 * nf))
            J[:, :, :p] = Jth @ E
            J[:, :, p:p + N_FIELD] = Jc
            J[:, :, p + N_FIELD + 6 * f:p + N_FIELD + 6 * f + 6] = Jp
            rows.append(J.reshape(2 * k, -1))
        return np.vstack(rows)

    return fun, jac, split, nt


def assess_misfit(obs: Observations, bundle: BundleResult,
                  constraints: Constraints = NO_CONSTRAINTS) -> Misfit:
    """Fit the richer model to the bundle's kept points (start: the bundle's solution, field
    0) and compare; see the module docstring."""
    from scipy.optimize import least_squares
    from scipy.stats import chi2

    model = bundle.model
    masks = _masks(bundle)
    E, c0 = constraints.linear_map(model)
    p = E.shape[1]
    fun, jac, split, _ = _rich_problem(obs, model, masks, E, c0)
    phi0 = np.linalg.lstsq(E, bundle.params - c0, rcond=None)[0]
    x0 = np.concatenate([phi0, np.zeros(N_FIELD), np.column_stack([bundle.rvecs, bundle.tvecs]).ravel()])
    r0 = fun(x0)
    res = least_squares(fun, x0, jac=jac, method="trf", x_scale="jac", xtol=1e-12, ftol=1e-12,
                        gtol=1e-12, max_nfev=100)
    dof = max(res.fun.size - res.x.size, 1)
    s2 = float(res.fun @ res.fun) / dof
    Jr = res.jac
    cov_x = np.linalg.pinv(Jr.T @ Jr) * s2
    th, c, _ = split(res.x)
    ssr0, ssr1 = float(r0 @ r0), float(res.fun @ res.fun)
    drop = max(ssr0 - ssr1, 0.0) / s2
    pval = float(chi2.sf(drop, N_FIELD))
    Ex = np.zeros((E.shape[0] + N_FIELD, p + N_FIELD))
    Ex[:E.shape[0], :p], Ex[E.shape[0]:, p:] = E, np.eye(N_FIELD)
    rich_cov = Ex @ cov_x[:p + N_FIELD, :p + N_FIELD] @ Ex.T
    delta = bundle.params - th
    significant = pval < ALPHA
    nt = len(th)
    cov = rich_cov[:nt, :nt] + np.outer(delta, delta) if significant else bundle.cov
    n = r0.size
    return Misfit(bool(significant), pval, drop, N_FIELD, float(np.sqrt(2 * ssr0 / n)),
                  float(np.sqrt(2 * ssr1 / n)), delta, cov, th, c, rich_cov, model)


def misfit_projection_map(bundle: BundleResult, misfit: Misfit, u: np.ndarray, v: np.ndarray):
    """1-sigma (n_v, n_u) px along the worst direction of the projection of the ray through
    each grid pixel: ``|p_model - p_rich| (+) sigma_rich`` (rays of the model's camera, held
    fixed in the camera frame, as :func:`vision.bundle.projection_uncertainty`)."""
    import cv2

    U, V = np.meshgrid(u, v)
    pts = np.column_stack([U.ravel(), V.ravel()]).reshape(-1, 1, 2)
    xy = cv2.undistortPoints(pts, bundle.K, bundle.dist, None, None,
                             criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14))
    P = np.concatenate([xy.reshape(-1, 2), np.ones((len(pts), 1))], axis=1)
    uv_r, Jth, Jc, _ = _project_rich(misfit.rich_theta, misfit.rich_field, misfit.model, P,
                                     np.zeros(3), np.zeros(3), jac=True)
    Jall = np.concatenate([Jth, Jc], axis=2)
    C = np.einsum("nip,pq,njq->nij", Jall, misfit.rich_cov, Jall)
    sig2 = np.linalg.eigvalsh(C)[:, -1]
    diff = uv_r - pts.reshape(-1, 2)
    return np.sqrt((diff ** 2).sum(axis=1) + np.maximum(sig2, 0)).reshape(U.shape)
