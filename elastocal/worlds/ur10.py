"""The real UR10 eye-in-hand session as tests and benchmarks load it, and its
cross-validation (5 row folds within the session, pooled held-out position and rotation
RMS), as benchmarks/bench_ur10.py reports it next to FIGAROH's figures.

The camera's pose in the board frame becomes pose rows in a measuring frame (registration =
board in base, 6D; tool frame = camera on the flange, 6D). Every model is fitted by plain
weighted least squares (``loss="linear"``, as FIGAROH fits) on the training folds only; the
held-out rows are predicted with the frames of their training fit (no re-registration).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from calib.calibration import build_model, calibrate
from calib.robot.urdf_convert import load_robot_description
from calib.tables.figaroh_poses import read_figaroh_poses
from calib.utils import se3

DATA = Path(__file__).resolve().parents[2] / "tests" / "data" / "ur10_handeye"
FIGAROH = {"registration": (4.125, 0.570), "offsets": (4.090, 0.598), "full": (4.152, 0.402)}
FIGAROH_MAP = (3.975, 0.414)


def load(data_dir=DATA):
    """(robot, table) of the UR10 set: chain base_link -> wrist_3_link."""
    d = Path(data_dir)
    robot = load_robot_description(d / "ur10_robot.urdf", None, "wrist_3_link")
    return robot, read_figaroh_poses(d / "calibration.csv", robot)


def fold_plan(n: int, folds: int = 5, seed: int = 0) -> list[np.ndarray]:
    """Held-out row indices of each fold: a permutation with ``seed``, split in ``folds``."""
    return np.array_split(np.random.default_rng(seed).permutation(n), folds)


def fit(robot, table, geometry: str, effects=None, sigma_rot_rad=None, pose_pivot_mm=None):
    """Plain least-squares fit at a geometry level (reduced to its identifiable part);
    ``pose_pivot_mm``: the pivot noise model of :func:`calib.calibration.calibrate`."""
    model = build_model(robot, effects, chebyshev=False, geometry=geometry, data=table)
    return calibrate(robot, table, model=model, reduce=True, loss="linear",
                     sigma_rot_rad=sigma_rot_rad, pose_pivot_mm=pose_pivot_mm)


def pivot_mm(errors) -> np.ndarray:
    """The point c (3,) mm of the tool frame about which the pose errors (n, 6) turn:
    least squares of ``e_pos ~= c x e_rot``."""
    A = -np.concatenate([se3.hat(w) for w in errors[:, 3:]])
    return np.linalg.lstsq(A, errors[:, :3].ravel(), rcond=None)[0]


def shifted(table, c_mm):
    """The table with every measured pose moved to the point ``c_mm`` of its tool frame."""
    return replace(table, T_0_K=table.T_0_K @ se3.make_T(None, c_mm))


def _fold_errors(robot, train, test, geometry, effects, sigma_rot_rad, at_pivot):
    """Held-out pose errors (m, 6) at the camera and the training RMS (mm) of one fold;
    ``at_pivot``: refit with the poses moved to the training residuals' pivot point;
    ``"noise"``: weigh the rows with the pivot noise model (the pivot estimated from the
    training rows, ``calibrate(pose_pivot_mm="estimate")``)."""
    noise = at_pivot == "noise"
    cal = fit(robot, train, geometry, effects, sigma_rot_rad, "estimate" if noise else None)
    if not at_pivot or noise:
        e_tr = cal.residuals(train)
        c = np.array(cal.settings["pose_noise"]["model"]["pivot_mm"]) if noise else None
        return cal.residuals(test), float(np.sqrt(np.mean(np.sum(e_tr[:, :3] ** 2, axis=1)))), \
            cal.model.n_params, c
    c = pivot_mm(cal.residuals(train))
    cal = fit(robot, shifted(train, c), geometry, effects, sigma_rot_rad)
    back = se3.inv(se3.make_T(None, c))
    e_te = se3.pose_error(cal.predict(test) @ back, test.T_0_K)
    e_tr = se3.pose_error(cal.predict(train) @ back, train.T_0_K)
    return e_te, float(np.sqrt(np.mean(np.sum(e_tr[:, :3] ** 2, axis=1)))), cal.model.n_params, c


def cross_validate(robot, table, geometry: str, effects=None, folds=5, seed=0,
                   sigma_rot_rad=None, at_pivot=False) -> dict:
    """Pooled held-out errors of 5 row folds: position RMS (mm), rotation RMS (deg), the
    per-row held-out errors (n, 6), the mean training RMS, the parameter counts and (with
    ``at_pivot``: True or "noise", :func:`_fold_errors`) the pivot point of each fold."""
    err = np.full((table.n, 6), np.nan)
    train_rms, n_params, pivots = [], [], []
    for test in fold_plan(table.n, folds, seed):
        train = np.setdiff1d(np.arange(table.n), test)
        e, rms, k, c = _fold_errors(robot, table.subset(train), table.subset(test), geometry,
                                    effects, sigma_rot_rad, at_pivot)
        err[test] = e
        train_rms.append(rms)
        n_params.append(k)
        pivots.append(c)
    return {"pos_mm": float(np.sqrt(np.mean(np.sum(err[:, :3] ** 2, axis=1)))),
            "rot_deg": float(np.degrees(np.sqrt(np.mean(np.sum(err[:, 3:] ** 2, axis=1))))),
            "errors": err, "train_mm": float(np.mean(train_rms)), "n_params": n_params,
            "pivots": pivots}
