"""Intrinsic calibration from planar-board observations: OpenCV start, own bundle refinement
with covariance, outlier frames, projection uncertainty.

Models (OpenCV's distortion, coefficient order k1, k2, p1, p2, k3, k4, k5, k6, s1..s4):

========================  ===============================================
``pinhole``               fx, fy, cx, cy (no distortion)
``brown``                 + k1, k2, p1, p2, k3 (Brown-Conrady)
``rational``              + k4, k5, k6 (``CALIB_RATIONAL_MODEL``)
``rational+thin-prism``   + s1, s2, s3, s4 (``CALIB_THIN_PRISM_MODEL``)
========================  ===============================================

Why a bundle of our own after ``cv2.calibrateCameraExtended``: OpenCV's standard
deviations come from its own last Jacobian without robust weighting or the frame
rejection below, and it returns no covariance between parameters, which the projection
uncertainty needs. ``scipy.optimize.least_squares`` refines all intrinsics and board poses
together on OpenCV's analytic Jacobian (``cv2.projectPoints``), first with a robust loss
(``soft_l1``) to find bad points and frames, then plainly on what is kept; the covariance is
``s^2 (J^T J)^-1`` with ``s`` the residual RMS (per coordinate, degrees of freedom
counted).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from calib.utils.errors import InputError

log = logging.getLogger(__name__)

DIST_NAMES = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4")
MODELS = {"pinhole": 0, "brown": 5, "rational": 8, "rational+thin-prism": 12}


def model_parameter_names(model: str) -> tuple[str, ...]:
    return ("fx", "fy", "cx", "cy") + DIST_NAMES[:MODELS[model]]


@dataclass(frozen=True)
class Observations:
    """Board corners seen in the frames: per frame ``obj_mm`` (k, 3) board points and
    ``uv_px`` (k, 2) measured pixels, and the frame ``names``."""

    names: tuple
    obj_mm: tuple
    uv_px: tuple

    def subset(self, keep) -> Observations:
        keep = list(keep)
        return Observations(tuple(self.names[i] for i in keep), tuple(self.obj_mm[i] for i in keep),
                            tuple(self.uv_px[i] for i in keep))


@dataclass(frozen=True)
class BundleResult:
    """``params`` (p,) fx, fy, cx, cy, distortion (model order); ``cov`` (p, p); ``names``;
    ``dist`` (12,) full OpenCV vector; ``rvecs``, ``tvecs`` (F, 3) board poses;
    ``residuals`` per frame (k, 2) px; ``rms_px`` (RMS of all residual coordinates x sqrt 2,
    i.e. per point like OpenCV); ``sigma_px`` per coordinate; ``n_points``; ``point_outliers``
    (number of points dropped)."""

    model: str
    params: np.ndarray
    cov: np.ndarray
    names: tuple
    dist: np.ndarray
    rvecs: np.ndarray
    tvecs: np.ndarray
    residuals: tuple
    rms_px: float
    sigma_px: float
    n_points: int
    point_outliers: int

    @property
    def K(self) -> np.ndarray:
        fx, fy, cx, cy = self.params[:4]
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])

    @property
    def std(self) -> dict:
        return dict(zip(self.names, np.sqrt(np.diag(self.cov))))

    def frame_rms_px(self) -> np.ndarray:
        return np.array([np.sqrt((r ** 2).sum(axis=1).mean()) for r in self.residuals])


def _cv_flags(model: str) -> int:
    import cv2

    flags = {"pinhole": cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3
             | cv2.CALIB_ZERO_TANGENT_DIST,
             "brown": 0, "rational": cv2.CALIB_RATIONAL_MODEL,
             "rational+thin-prism": cv2.CALIB_RATIONAL_MODEL | cv2.CALIB_THIN_PRISM_MODEL}
    return flags[model]


def opencv_calibrate(obs: Observations, image_size: tuple, model: str):
    """``cv2.calibrateCameraExtended``: (rms, K, dist (12,), rvecs (F, 3), tvecs (F, 3),
    std (p,) in :func:`model_parameter_names` order)."""
    import cv2

    if model not in MODELS:
        raise InputError(f"unknown camera model {model!r} (one of {list(MODELS)})")
    obj = [np.asarray(o, np.float32) for o in obs.obj_mm]
    img = [np.asarray(u, np.float32).reshape(-1, 1, 2) for u in obs.uv_px]
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    rms, K, dist, rv, tv, std_in, _, _ = cv2.calibrateCameraExtended(
        obj, img, tuple(int(s) for s in image_size), None, None, flags=_cv_flags(model),
        criteria=crit)
    d = np.zeros(12)
    d[:min(12, dist.size)] = dist.ravel()[:12]
    std_in = std_in.ravel()
    std = np.concatenate([std_in[:4], std_in[4:4 + MODELS[model]]])
    return (float(rms), K, d, np.array(rv).reshape(-1, 3), np.array(tv).reshape(-1, 3), std)


def _project(theta, model, obj, rvec, tvec, jac=False):
    import cv2

    fx, fy, cx, cy = theta[:4]
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    d = np.zeros(12)
    d[:MODELS[model]] = theta[4:]
    uv, J = cv2.projectPoints(np.asarray(obj, float), rvec, tvec, K, d)
    if not jac:
        return uv.reshape(-1, 2), None
    # columns: rvec 3, tvec 3, fx fy, cx cy, dist 12
    return uv.reshape(-1, 2), J


class _Problem:
    """Stacked residuals and Jacobian of all frames: x = [theta (p), rvec_f, tvec_f ...]."""

    def __init__(self, obs: Observations, model: str, masks):
        self.obs, self.model, self.masks = obs, model, masks
        self.p = 4 + MODELS[model]
        self.sizes = [int(m.sum()) for m in masks]
        self.offsets = np.concatenate([[0], np.cumsum(self.sizes)]) * 2

    def residuals(self, x):
        th = x[:self.p]
        out = []
        for f, m in enumerate(self.masks):
            pose = x[self.p + 6 * f:self.p + 6 * f + 6]
            uv, _ = _project(th, self.model, self.obs.obj_mm[f][m], pose[:3], pose[3:])
            out.append((uv - self.obs.uv_px[f][m]).ravel())
        return np.concatenate(out)

    def jacobian(self, x):
        th = x[:self.p]
        nd = MODELS[self.model]
        J = np.zeros((self.offsets[-1], self.p + 6 * len(self.masks)))
        for f, m in enumerate(self.masks):
            pose = x[self.p + 6 * f:self.p + 6 * f + 6]
            _, Jf = _project(th, self.model, self.obs.obj_mm[f][m], pose[:3], pose[3:], jac=True)
            rows = slice(self.offsets[f], self.offsets[f + 1])
            J[rows, :4] = Jf[:, 6:10]
            J[rows, 4:self.p] = Jf[:, 10:10 + nd]
            J[rows, self.p + 6 * f:self.p + 6 * f + 6] = Jf[:, :6]
        return J


def _solve(obs, model, masks, x0, loss: str, f_scale: float):
    from scipy.optimize import least_squares

    prob = _Problem(obs, model, masks)
    res = least_squares(prob.residuals, x0, jac=prob.jacobian, method="trf", loss=loss,
                        f_scale=f_scale, x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12,
                        max_nfev=200)
    return prob, res


def bundle_adjust(obs: Observations, image_size: tuple, model: str = "brown",
                  point_outlier_sigma: float = 5.0) -> BundleResult:
    """Intrinsics and board poses from board observations: OpenCV's calibration as the
    start, a robust (``soft_l1``) bundle to find points off by more than
    ``point_outlier_sigma`` robust sigmas, then a plain least-squares bundle on the rest,
    whose Jacobian gives the covariance."""
    _, K, d, rv, tv, _ = opencv_calibrate(obs, image_size, model)
    p = 4 + MODELS[model]
    theta0 = np.concatenate([[K[0, 0], K[1, 1], K[0, 2], K[1, 2]], d[:MODELS[model]]])
    x0 = np.concatenate([theta0, np.column_stack([rv, tv]).ravel()])
    masks = [np.ones(len(u), bool) for u in obs.uv_px]
    r0 = _Problem(obs, model, masks).residuals(x0)
    sigma0 = 1.4826 * np.median(np.abs(r0)) + 1e-9
    prob, res = _solve(obs, model, masks, x0, "soft_l1", 3.0 * sigma0)
    r = res.fun.reshape(-1, 2)
    sigma_r = 1.4826 * np.median(np.abs(r)) + 1e-9
    bad = np.linalg.norm(r, axis=1) > point_outlier_sigma * sigma_r * np.sqrt(2)
    new_masks, k = [], 0
    for m in masks:
        n = int(m.sum())
        new_masks.append(~bad[k:k + n])
        k += n
    prob, res = _solve(obs, model, new_masks, res.x, "linear", 1.0)
    m_res = res.fun.size
    dof = max(m_res - res.x.size, 1)
    s2 = float(res.fun @ res.fun) / dof
    J = res.jac
    cov_all = np.linalg.pinv(J.T @ J) * s2
    resid = []
    for f in range(len(new_masks)):
        pose = res.x[p + 6 * f:p + 6 * f + 6]
        uv, _ = _project(res.x[:p], model, obs.obj_mm[f], pose[:3], pose[3:])
        resid.append(uv - obs.uv_px[f])
    dist = np.zeros(12)
    dist[:MODELS[model]] = res.x[4:p]
    poses = res.x[p:].reshape(-1, 6)
    n_pts = int(sum(m.sum() for m in new_masks))
    return BundleResult(model, res.x[:p].copy(), cov_all[:p, :p], model_parameter_names(model),
                        dist, poses[:, :3], poses[:, 3:], tuple(resid),
                        float(np.sqrt(2 * (res.fun @ res.fun) / m_res)), float(np.sqrt(s2)),
                        n_pts, int(bad.sum()))


def flag_outlier_frames(frame_rms_px: np.ndarray, n_mad: float = 5.0,
                        min_ratio: float = 3.0) -> np.ndarray:
    """Frames whose reprojection RMS is above ``median + n_mad * 1.4826 MAD`` and above
    ``min_ratio`` times the median (bool, per frame).

    ``min_ratio`` 3: a lens with distortion beyond the fitted model leaves the frames that
    reach the image corners -- the ones that pin the distortion down -- at about twice the
    median RMS (0.017 against 0.008 px on the lab world's trefoil lens, 0.030 px left at the
    corners); 1.5 dropped them. A moved board, a wrong detection or motion blur leaves
    10-100x (the rolling-shutter frame of tests/vision/test_intrinsics.py)."""
    r = np.asarray(frame_rms_px, float)
    med = np.median(r)
    mad = 1.4826 * np.median(np.abs(r - med))
    return (r > med + n_mad * mad) & (r > min_ratio * med)


def projection_jacobian(result: BundleResult, uv_px: np.ndarray) -> np.ndarray:
    """d(projected pixel)/d(intrinsics) (n, 2, p) of the rays through the pixels ``uv_px``
    (n, 2) of the estimated camera, the ray held fixed in the camera frame."""
    import cv2

    pts = np.asarray(uv_px, float).reshape(-1, 1, 2)
    xy = cv2.undistortPoints(pts, result.K, result.dist, None, None,
                             criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14))
    P = np.concatenate([xy.reshape(-1, 2), np.ones((len(pts), 1))], axis=1)
    _, J = _project(result.params, result.model, P, np.zeros(3), np.zeros(3), jac=True)
    nd = MODELS[result.model]
    Jp = np.concatenate([J[:, 6:10], J[:, 10:10 + nd]], axis=1)
    return Jp.reshape(-1, 2, Jp.shape[1])


def projection_uncertainty(result: BundleResult, width: int, height: int,
                           n_grid: int = 33) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Projection uncertainty across the image: grid pixel coordinates ``u`` (n_grid,), ``v``
    (n_grid,) from corner to corner and the 1-sigma (px) along the worst direction of the
    projection of the ray through each grid pixel, (n_grid, n_grid) indexed [v, u].

    The ray is held fixed in the camera frame and the intrinsics vary within their
    covariance (correlations included), so the map does not depend on the distance: it is
    the spread of "where would this direction project" over re-calibrations. (mrcal holds
    the point fixed in the boards' frame at a chosen range instead, which lets a small
    rotation of the camera absorb part of an intrinsics error; ours is the stricter
    figure, the one that a comparison of two camera models pixel by pixel sees.)"""
    u = np.linspace(0, width - 1, n_grid)
    v = np.linspace(0, height - 1, n_grid)
    U, V = np.meshgrid(u, v)
    J = projection_jacobian(result, np.column_stack([U.ravel(), V.ravel()]))
    C = np.einsum("nip,pq,njq->nij", J, result.cov, J)
    worst = np.sqrt(np.linalg.eigvalsh(C)[:, -1])
    return u, v, worst.reshape(n_grid, n_grid)
