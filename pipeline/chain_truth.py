"""How close every measuring stage came to the truth (synthetic datasets only; the validate
stage's ``chain`` block).

Each comparison reads the stage's *output* and the dataset's ``truth/`` folder; no stage
that produces a figure here ever reads ``truth/`` itself:

- **intrinsics**: the calibrated camera against ``truth/camera.json``: parameter errors
  (and over their reported 1-sigma) and the largest difference over the image between
  where the two cameras project the same ray;
- **vision**: every averaged marker pose of ``poses_cam.csv`` against the true camera-frame
  pose (``truth/marker_poses_true.csv``): depth (camera z) and lateral errors, their bias,
  and the error over the reported 1-sigma;
- **hand-eye**: ``T_c_0`` and ``T_K_m1`` against the world's (``T_K_m1`` in the tracker's
  F_K convention, truth/tracker_truth.json), over the reported 1-sigma;
- **pose table**: every measured base-frame pose against the true one.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from calib.utils import se3
from calib.utils.fileio import read_json
from pipeline.validation import summary_stats

__all__ = ["handeye_vs_truth", "intrinsics_vs_truth", "pose_table_vs_truth", "vision_vs_truth"]


def _stats_um(values_mm) -> dict:
    """Median / RMS / mean (bias) / 95 % of a set of errors, in um."""
    v = np.asarray(values_mm, float) * 1e3
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"n": 0}
    s = summary_stats(np.abs(v))
    return {"n": s["n"], "median_abs_um": s["median"], "rms_um": s["rms"], "p95_abs_um": s["p95"],
            "mean_um": float(v.mean())}


# --------------------------------------------------------------------------- intrinsics
def _true_rays_and_pixels(true, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Rays (n*n, 3) of the true camera through an ``n`` x ``n`` pixel grid, and the pixels
    (n*n, 2) (synthetic_images.lens's own lens inversion, the beyond-model field included
    when ``true`` carries it: synthetic_images.dataset.load_true_camera)."""
    from synthetic_images.lens import undistort_pixels

    u, v = np.meshgrid(np.linspace(0, true.width - 1, n), np.linspace(0, true.height - 1, n))
    x, y = undistort_pixels(true, u, v)
    return np.stack([x, y, np.ones_like(x)], -1).reshape(-1, 3), np.stack([u, v], -1).reshape(-1, 2)


def projection_difference_px(est, true, n: int = 41) -> float:
    """Largest distance (px) over an ``n`` x ``n`` pixel grid between a true pixel and where
    the estimated camera projects the true camera's ray through it."""
    rays, px = _true_rays_and_pixels(true, n)
    return float(np.linalg.norm(est.project(rays) - px, axis=-1).max())


def projection_difference_rotation_free(est, true, n: int = 41) -> tuple[float, float]:
    """As :func:`projection_difference_px`, after the rotation of the camera frame that
    best aligns the two cameras (as mrcal's projection diff fits an implied transform): a
    uniform turn of every ray (a principal point traded against the camera's attitude, a
    nearly flat direction of any calibration) that the hand-eye's ``^cT_0`` absorbs and no
    downstream stage sees. Returns (largest difference px, that rotation rad)."""
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    rays, px = _true_rays_and_pixels(true, n)

    def residual(w):
        return (est.project(rays @ Rotation.from_rotvec(w).as_matrix().T) - px).ravel()

    fit = least_squares(residual, np.zeros(3), x_scale=1e-5)
    d = np.linalg.norm(residual(fit.x).reshape(-1, 2), axis=-1)
    return float(d.max()), float(np.linalg.norm(fit.x))


def intrinsics_vs_truth(est, true, std: dict | None = None) -> dict:
    """The calibrated (or given) camera ``est`` against the true one (both
    :class:`vision.camera.Camera`); ``std`` {name: 1-sigma} as the calibration reports it."""
    err = {"fx": est.fx - true.fx, "fy": est.fy - true.fy, "cx": est.cx - true.cx,
           "cy": est.cy - true.cy}
    names = ("k1", "k2", "p1", "p2", "k3")
    d_est = list(est.dist) + [0.0] * 5
    d_true = list(true.dist) + [0.0] * 5
    err.update({k: d_est[i] - d_true[i] for i, k in enumerate(names)})
    out = {"errors": {k: float(v) for k, v in err.items()},
           "max_projection_difference_px": projection_difference_px(est, true),
           **dict(zip(("max_projection_difference_rotation_free_px", "implied_rotation_rad"),
                      projection_difference_rotation_free(est, true))),
           "focal_error_rel": float(0.5 * (est.fx + est.fy) / (0.5 * (true.fx + true.fy)) - 1.0)}
    if std:
        ratios = {k: abs(v) / std[k] for k, v in err.items() if std.get(k, 0) > 0}
        out["worst_error_over_sigma"] = float(max(ratios.values())) if ratios else None
    return out


# --------------------------------------------------------------------------- vision
def _true_marker_poses(path: Path) -> dict:
    """{(config, role): T_c_m (4, 4)} of frame 0 of every configuration (the averaged pose
    of a still marker is its pose in every frame)."""
    out = {}
    with Path(path).open(newline="") as f:
        for r in csv.DictReader(f):
            key = (r["config"], r["role"])
            if key in out or int(r["frame"]) != 0:
                continue
            q = np.array([float(r[c]) for c in ("qw", "qx", "qy", "qz")])
            out[key] = se3.make_T(se3.matrix_from_quat_wxyz(q / np.linalg.norm(q)),
                                  [float(r[c]) for c in ("x_mm", "y_mm", "z_mm")])
    return out


def vision_vs_truth(poses_cam, truth_csv: Path) -> dict:
    """Per marker role: camera-frame position errors (estimate - truth) of every averaged
    pose: depth (z_c), lateral (x_c, y_c together), rotation (mrad), and their size over
    the reported 1-sigma (RMS of error / std per axis; 1 = the std is honest)."""
    true = _true_marker_poses(truth_csv)
    out = {}
    for role in ("marker-1", "marker-2"):
        dz, dxy, rot, ratio = [], [], [], []
        for c, cp in poses_cam.by_role(role).items():
            T = true.get((c, role))
            if T is None:
                continue
            d = cp.T_c_m[:3, 3] - T[:3, 3]
            dz.append(d[2])
            dxy.extend(d[:2])
            rot.append(np.linalg.norm(se3.log_so3(cp.T_c_m[:3, :3] @ T[:3, :3].T)))
            if np.all(np.isfinite(cp.std_pos_mm)) and np.all(cp.std_pos_mm > 0):
                ratio.extend(d / cp.std_pos_mm)
        if not dz:
            continue
        r = np.asarray(ratio)
        out[role] = {"depth": _stats_um(dz), "lateral": _stats_um(dxy),
                     "rotation_rms_mrad": float(1e3 * np.sqrt(np.mean(np.square(rot)))),
                     "error_over_std_rms": float(np.sqrt(np.mean(r**2))) if r.size else None}
    return out


# --------------------------------------------------------------------------- hand-eye
def _pose_vs(T_est, T_true, cov=None) -> dict:
    """Position (um) and rotation (mrad) error of one transform, and the error's
    Mahalanobis size per degree of freedom under the reported body-twist covariance."""
    xi = se3.pose_error(np.asarray(T_est)[None], np.asarray(T_true)[None])[0]
    d = {"position_um": float(1e3 * np.linalg.norm(np.asarray(T_est)[:3, 3]
                                                    - np.asarray(T_true)[:3, 3])),
         "rotation_mrad": float(1e3 * np.linalg.norm(xi[3:]))}
    if cov is not None and np.all(np.isfinite(cov)):
        try:
            d["error_over_sigma_rms"] = float(np.sqrt(xi @ np.linalg.solve(cov, xi) / 6.0))
        except np.linalg.LinAlgError:
            pass
    return d


def handeye_vs_truth(transforms, dataset: Path) -> dict:
    """``T_c_0`` against the world's and ``T_K_m1`` against the tracker-convention truth
    (truth/truth.json, truth/tracker_truth.json); {} without them."""
    d = Path(dataset) / "truth"
    if not (d / "truth.json").is_file():
        return {}
    world = read_json(d / "truth.json", "ground truth")["world"]
    cov = np.asarray(transforms.cov, float)
    out = {"T_c_0": _pose_vs(transforms.T_c_0, world["T_c_0"], cov[:6, :6])}
    if (d / "tracker_truth.json").is_file():
        tt = read_json(d / "tracker_truth.json", "tracker truth")
        out["T_K_m1"] = _pose_vs(transforms.T_K_m1, tt["T_K_m1_convention"], cov[6:, 6:])
    return out


# --------------------------------------------------------------------------- pose table
def pose_table_vs_truth(measured, true_table, X) -> dict:
    """Measured base-frame poses against the true ones in the measured-frame convention
    (``T_true @ X``), matched by configuration: position errors (um)."""
    idx = {c: i for i, c in enumerate(true_table.config)}
    rows = [(i, idx[c]) for i, c in enumerate(measured.config) if c in idx]
    if not rows:
        return {}
    a, b = (np.array(x) for x in zip(*rows))
    T_true = true_table.T_0_K[b] @ X
    e = np.linalg.norm(measured.T_0_K[a, :3, 3] - T_true[:, :3, 3], axis=1)
    rot = np.linalg.norm(se3.pose_error(measured.T_0_K[a], T_true)[:, 3:], axis=1)
    return {"position": _stats_um(e), "rotation_rms_mrad": float(1e3 * np.sqrt(np.mean(rot**2)))}
