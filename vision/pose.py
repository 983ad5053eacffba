"""Marker pose from its four corners: IPPE_SQUARE (both planar solutions) + Gauss-Newton
refinement in ideal pixels, flip detection, covariance from the corner covariance, and
pycolmap's absolute pose as an independent second backend.

Conventions
-----------
- Corners are *ideal* (undistorted) pixels in OpenCV convention (pixel centres at integers),
  order TL, TR, BR, BL (vision/markers.py); distorted corners go through
  ``Camera.undistort_pixels`` first (:func:`ideal_corners`).
- A pose ``T_c_m`` (4x4, mm) is perturbed in the camera frame:
  ``T(d) = [exp([dw]x) R, t + dt]`` with ``d = [dt (mm), dw (rad)]``; covariances (6, 6) are
  in that order and frame (the ``std_*`` columns of poses_cam.csv are their square roots).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.utils import se3
from vision.camera import Camera

#: two planar solutions whose chi-square (with the corner covariance) differs by less than
#: this are reported as ambiguous (a flip cannot be ruled out from this view alone)
AMBIGUITY_CHI2 = 16.0


@dataclass(frozen=True)
class PoseSolution:
    """One refined pose: ``T_c_m`` (4, 4) mm, reprojection RMS (ideal px), the Jacobian
    ``J`` (2n, 6) of the stacked projected points w.r.t. the camera-frame perturbation and
    the pose covariance ``cov`` (6, 6) propagated from the corner covariance (or None)."""

    T_c_m: np.ndarray
    rms_px: float
    J: np.ndarray
    residuals_px: np.ndarray
    cov: np.ndarray | None = None

    @property
    def std(self) -> np.ndarray | None:
        """1-sigma [x, y, z (mm), rx, ry, rz (rad)] in the camera frame, or None."""
        return None if self.cov is None else np.sqrt(np.diag(self.cov))


@dataclass(frozen=True)
class SquarePose:
    """Both planar solutions of a square marker, best first. ``ambiguous`` is True when the
    second explains the corners almost as well (``chi2_gap`` below ``AMBIGUITY_CHI2``)."""

    best: PoseSolution
    alternative: PoseSolution | None
    chi2_gap: float
    ambiguous: bool

    @property
    def T_c_m(self) -> np.ndarray:
        return self.best.T_c_m

    def solutions(self) -> list[PoseSolution]:
        return [self.best] + ([self.alternative] if self.alternative is not None else [])


def project_ideal(camera: Camera, T_c_m: np.ndarray, X_m: np.ndarray) -> np.ndarray:
    """Ideal pixels (n, 2) of marker-frame points ``X_m`` (n, 3) mm (pinhole, no distortion)."""
    Xc = np.asarray(X_m, float) @ T_c_m[:3, :3].T + T_c_m[:3, 3]
    return np.stack([camera.fx * Xc[:, 0] / Xc[:, 2] + camera.cx,
                     camera.fy * Xc[:, 1] / Xc[:, 2] + camera.cy], axis=1)


def projection_jacobian(camera: Camera, T_c_m: np.ndarray, X_m: np.ndarray) -> np.ndarray:
    """d(ideal pixels)/d[dt, dw] (2n, 6), rows u0, v0, u1, v1, ... (camera-frame perturbation)."""
    RX = np.asarray(X_m, float) @ T_c_m[:3, :3].T
    Xc = RX + T_c_m[:3, 3]
    x, y, z = Xc.T
    n = len(Xc)
    dp = np.zeros((n, 2, 3))
    dp[:, 0, 0] = camera.fx / z
    dp[:, 0, 2] = -camera.fx * x / z**2
    dp[:, 1, 1] = camera.fy / z
    dp[:, 1, 2] = -camera.fy * y / z**2
    dX = np.concatenate([np.broadcast_to(np.eye(3), (n, 3, 3)), -se3.hat(RX)], axis=2)
    return (dp @ dX).reshape(2 * n, 6)


def _perturb(T: np.ndarray, d: np.ndarray) -> np.ndarray:
    import cv2

    out = T.copy()
    out[:3, :3] = cv2.Rodrigues(np.asarray(d[3:], float))[0] @ T[:3, :3]  # = se3.exp_so3, faster
    out[:3, 3] = T[:3, 3] + d[:3]
    return out


def covariance_from_corners(J: np.ndarray, corner_cov: np.ndarray) -> np.ndarray:
    """Pose covariance (6, 6) of the unweighted least-squares pose for corner covariance
    ``corner_cov`` (2n, 2n), stacked u0, v0, u1, ...: ``A Sigma A^T`` with ``A = J^+``."""
    A = np.linalg.pinv(J)
    return A @ corner_cov @ A.T


def refine_pose(camera: Camera, X_m: np.ndarray, uv_ideal: np.ndarray, T0: np.ndarray,
                iterations: int = 12, corner_cov: np.ndarray | None = None) -> PoseSolution:
    """Gauss-Newton refinement of ``T0`` minimising the ideal-pixel reprojection error of
    points ``X_m`` (n, 3) mm observed at ``uv_ideal`` (n, 2). Converges to machine precision
    on exact data (quadratic convergence near the solution)."""
    X_m = np.asarray(X_m, float)
    uv = np.asarray(uv_ideal, float).reshape(-1, 2)
    T = np.array(T0, dtype=float)
    for _ in range(iterations):
        r = (uv - project_ideal(camera, T, X_m)).ravel()
        J = projection_jacobian(camera, T, X_m)
        d, *_ = np.linalg.lstsq(J, r, rcond=None)
        T = _perturb(T, d)
        if np.abs(d[:3]).max() < 1e-9 and np.abs(d[3:]).max() < 1e-12:
            break
    r = (uv - project_ideal(camera, T, X_m)).ravel()
    J = projection_jacobian(camera, T, X_m)
    cov = None if corner_cov is None else covariance_from_corners(J, corner_cov)
    return PoseSolution(T, float(np.sqrt(np.mean(r**2) * 2)), J, r, cov)


def solve_square(camera: Camera, corners_ideal: np.ndarray, size_mm: float,
                 corner_cov: np.ndarray | None = None) -> SquarePose:
    """Both planar poses of a square marker of side ``size_mm`` from its ideal corners
    (4, 2) (TL, TR, BR, BL): ``cv2.solvePnPGeneric(SOLVEPNP_IPPE_SQUARE)`` then
    :func:`refine_pose` of each. ``corner_cov`` (8, 8) px^2 gives the pose covariance and the
    ambiguity test; without it a nominal 0.1 px corner sigma is assumed for the test."""
    h = size_mm / 2.0
    X = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    return solve_planar(camera, X, corners_ideal, corner_cov, square=True)


def solve_planar(camera: Camera, X_m: np.ndarray, uv_ideal: np.ndarray,
                 point_cov: np.ndarray | None = None, square: bool = False) -> SquarePose:
    """Both poses of a planar target (points ``X_m`` (n, 3) with z = 0, n >= 4) from ideal
    pixels (n, 2): IPPE (``SOLVEPNP_IPPE_SQUARE`` for the four corners of a square in
    marker order) then :func:`refine_pose` of each; ``point_cov`` (2n, 2n) px^2."""
    import cv2

    X = np.asarray(X_m, float).reshape(-1, 3)
    uv = np.asarray(uv_ideal, float).reshape(-1, 2)
    if len(X) < 4:
        raise ValueError("a planar pose needs at least 4 points")
    _, rvecs, tvecs, _ = cv2.solvePnPGeneric(
        X, uv.reshape(-1, 1, 2), camera.K, None,
        flags=cv2.SOLVEPNP_IPPE_SQUARE if square else cv2.SOLVEPNP_IPPE)
    sols = []
    for rv, tv in zip(rvecs, tvecs):
        T0 = se3.make_T(cv2.Rodrigues(rv)[0], tv.ravel())
        if T0[2, 3] <= 0:
            continue
        sols.append(refine_pose(camera, X, uv, T0, corner_cov=point_cov))
    if not sols:
        raise ValueError("no planar pose in front of the camera")
    sols.sort(key=lambda s: s.rms_px)
    best = sols[0]
    alt = None
    for s in sols[1:]:
        dR = se3.log_so3(s.T_c_m[:3, :3] @ best.T_c_m[:3, :3].T)
        if np.linalg.norm(dR) > 1e-6:  # both converged to one minimum: no real alternative
            alt = s
    if alt is None:
        return SquarePose(best, None, np.inf, False)
    if point_cov is not None:
        w = np.linalg.pinv(point_cov)
        gap = float(alt.residuals_px @ w @ alt.residuals_px - best.residuals_px @ w @ best.residuals_px)
    else:
        gap = float((alt.residuals_px @ alt.residuals_px - best.residuals_px @ best.residuals_px)
                    / 0.1**2)
    return SquarePose(best, alt, gap, gap < AMBIGUITY_CHI2)


def ideal_corners(camera: Camera, corners_px: np.ndarray) -> np.ndarray:
    """Ideal (undistorted) pixels of distorted corner pixels (..., 2)."""
    return camera.undistort_pixels(corners_px) if camera.has_distortion else np.asarray(
        corners_px, float)


def solve_pycolmap(camera: Camera, corners_px: np.ndarray, X_m: np.ndarray,
                   sigma_px: float = 1.0, tight: bool = True):
    """Second backend: ``pycolmap.estimate_and_refine_absolute_pose`` on *distorted*
    OpenCV pixels (n, 2) (shifted +0.5 to COLMAP's convention here) and marker points
    (n, 3) mm. COLMAP's ``cam_from_world`` is ``T_c_m`` (world = marker frame).

    Returns ``(T_c_m (4, 4), cov (6, 6) or None)``; ``cov`` is COLMAP's covariance (computed
    for 1 px pixel noise, ordered [rotation, translation], the rotation in Ceres' quaternion
    tangent = half the rotation vector) converted to [dt, dw] and scaled by ``sigma_px**2``.
    COLMAP perturbs the rotation on the left (camera frame) and keeps the translation, the
    same parameterisation as :func:`refine_pose`.
    """
    import pycolmap

    from vision.camera import pixels_opencv_to_colmap

    est = pycolmap.AbsolutePoseEstimationOptions()
    ref = pycolmap.AbsolutePoseRefinementOptions()
    if tight:
        ref.gradient_tolerance = 1e-14
        ref.max_num_iterations = 200
    res = pycolmap.estimate_and_refine_absolute_pose(
        pixels_opencv_to_colmap(np.asarray(corners_px, float).reshape(-1, 2)),
        np.asarray(X_m, float).reshape(-1, 3), camera.to_pycolmap(), est, ref,
        return_covariance=True)
    if res is None:
        raise ValueError("pycolmap found no absolute pose")
    rig = res["cam_from_world"]
    T = np.eye(4)
    T[:3, :4] = np.asarray(rig.matrix())
    cov = res.get("covariance")
    if cov is not None:
        c = np.asarray(cov, float)
        order = [3, 4, 5, 0, 1, 2]
        # Ceres' quaternion manifold steps by half the rotation angle: x2 to a rotation vector
        S = np.diag([1.0, 1.0, 1.0, 2.0, 2.0, 2.0])
        cov = S @ c[np.ix_(order, order)] @ S * sigma_px**2
    return T, cov
