"""The error budget of a run: what each source of error predicts at the held-out
configurations, next to the error measured there.

Every source is a set of *modes* -- independent unit-variance perturbations -- of the
measured pose table (body twists of every row's ``^0T_K``, mm and rad). A mode passes
through the identification linearised at the converged fit (one Gauss-Newton step,
``dp = J^+ (delta / sigma)``) to the model's predicted pose at every held-out configuration
(``J_t dp``); its contribution there is the resulting position covariance. Independent
sources add. The sources:

- **intrinsics**: the calibration's covariance (intrinsics stage); each direction moves
  every marker pose (re-solved from the corners the camera projects, with the perturbed
  camera) and, through the hand-eye's sensitivity to the camera poses, ``T_c_0``;
- **corner noise**: the vision spread of every averaged marker-1 pose (poses_cam.csv) and
  what the camera poses put into ``T_c_0`` / ``T_K_m1`` (hand-eye covariance, camera part);
- **marker print**: the declared size tolerance (markers.json ``size_sigma_mm``): a marker
  printed larger is seen farther away in every picture (hand-eye sensitivity + the rows);
- **T_m2_0**: its declared 1-sigma (setup.json) through ``T_c_0``;
- **tracker fits**: the hand-eye covariance of ``T_c_0`` and ``T_K_m1`` from the tracker's
  plate, arc and nest fits;
- **identification**: the fit's own parameter covariance, scaled by its residual -- it
  counts whatever the model cannot fit as noise, so it also holds unmodelled physics.

Nothing here reads the truth: the figures are predictions from what the run measured.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.utils import se3

__all__ = ["BudgetRow", "Sensitivity", "identification_sensitivity", "pose_table_modes",
           "predicted_rms"]

#: rows of the budget in the order the report shows them
SOURCES = ("intrinsics", "corner noise", "marker print", "T_m2_0", "tracker fits",
           "identification")


@dataclass(frozen=True)
class Sensitivity:
    """The identification of one payload, linearised at its converged fit.

    S : (6 n_t, 6 n) body twists of the predicted poses at the ``n_t`` targets per body
        twist of the ``n`` measured poses (mm, rad)
    pred_cov_fit : (6 n_t, 6 n_t) covariance of the predictions from the fit's own
        parameter covariance (residual-scaled)
    configs : the ids of the ``n`` measured rows
    """

    S: np.ndarray
    pred_cov_fit: np.ndarray
    configs: tuple


def identification_sensitivity(cal, poses, targets, rcond: float = 1e-10) -> Sensitivity:
    """:class:`Sensitivity` of a Calibration ``cal`` on its pose table ``poses`` at the
    configurations ``targets`` (a table without poses)."""
    from calib.identify.problem import Problem

    model = cal.model.bind(poses)
    prob = Problem(model, poses, cal.sigma_pos_mm, cal.sigma_rot_rad)
    r, J = prob.residual_and_jacobian(cal.params)
    scale = np.linalg.norm(J, axis=0)
    scale[scale == 0] = 1.0
    U, s, Vt = np.linalg.svd(J / scale, full_matrices=False)
    keep = s > rcond * s[0]
    pinv = (Vt[keep].T / s[keep]) @ U[:, keep].T / scale[:, None]  # (P, 6n), whitened rows
    J_t = model.twist_jacobian(cal.params, targets).reshape(6 * targets.n, -1)
    S = J_t @ (pinv / prob.sigma.ravel()[None, :])
    dof = max(r.size - int(keep.sum()), 1)
    C = pinv @ pinv.T * float(r @ r) / dof
    return Sensitivity(S, J_t @ C @ J_t.T, tuple(poses.config))


def predicted_rms(cov: np.ndarray) -> np.ndarray:
    """1-sigma position error (n_t,) mm at every target of a prediction covariance
    (6 n_t, 6 n_t): sqrt of the trace of its 3 x 3 position block (the RMS of the 3-D
    error)."""
    n_t = cov.shape[0] // 6
    d = np.diag(cov).reshape(n_t, 6)[:, :3]
    return np.sqrt(np.clip(d.sum(axis=1), 0.0, None))


def modes_of(cov: np.ndarray) -> np.ndarray:
    """Columns L (d, m) with ``L L^T = cov`` (symmetric square root, tiny modes dropped)."""
    cov = 0.5 * (np.asarray(cov, float) + np.asarray(cov, float).T)
    w, V = np.linalg.eigh(cov)
    keep = w > 1e-14 * max(w.max(), 1e-300)
    return V[:, keep] * np.sqrt(w[keep])


# --------------------------------------------------------------------------- pose modes
def handeye_rows(T_0_K: np.ndarray, T_K_m1: np.ndarray) -> np.ndarray:
    """(n, 6, 12): body twist of every measured row ``^0T_K = inv(T_c_0) T_c_m1 inv(T_K_m1)``
    per body twist [xi(T_c_0), xi(T_K_m1)] of the hand-eye transforms."""
    n = T_0_K.shape[0]
    M = np.zeros((n, 6, 12))
    M[:, :, :6] = -se3.adjoint(se3.inv(T_0_K))
    M[:, :, 6:] = -se3.adjoint(T_K_m1)[None]
    return M


def camera_rows(T_K_m1: np.ndarray) -> np.ndarray:
    """(6, 6): body twist of a measured row per body twist of its marker-1 camera pose."""
    return se3.adjoint(T_K_m1)


def pose_table_modes(row_twists: np.ndarray) -> np.ndarray:
    """Modes (6 n, m) of the pose table from per-row twists (n, 6, m)."""
    n, _, m = row_twists.shape
    return row_twists.reshape(6 * n, m)


def marker_pose_response(camera, camera_moved, T_c_m: np.ndarray, size_mm: float) -> np.ndarray:
    """Body twists (n, 6) of marker poses ``T_c_m`` (n, 4, 4) re-solved with
    ``camera_moved`` from the corners ``camera`` projects (vision's own pose refinement)."""
    from vision.pose import ideal_corners, refine_pose

    h = size_mm / 2.0
    X = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    out = np.zeros((len(T_c_m), 6))
    for i, T in enumerate(T_c_m):
        uv = camera.project(X @ T[:3, :3].T + T[:3, 3])
        sol = refine_pose(camera_moved, X, ideal_corners(camera_moved, uv), T)
        out[i] = se3.pose_error(T[None], sol.T_c_m[None])[0]
    return out


@dataclass(frozen=True)
class BudgetRow:
    """One source: predicted 1-sigma position error at every target (mm), and a note."""

    source: str
    per_target_mm: np.ndarray
    note: str = ""

    def to_dict(self) -> dict:
        e = self.per_target_mm
        return {"source": self.source, "note": self.note,
                "rms_mm": float(np.sqrt(np.mean(e**2))) if e.size else None,
                "median_mm": float(np.median(e)) if e.size else None}
