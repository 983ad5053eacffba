"""UR10 eye-in-hand (real data, ../shared/data/ur10_handeye, copied to
tests/data/ur10_handeye): the camera's pose in the board frame as pose rows in a measuring
frame (registration = board in base, 6D; tool frame = camera on the flange, 6D), 5 row folds
within the session (seed 0), pooled held-out position RMS (mm) and rotation RMS (deg),
against FIGAROH's published figures.

"At the pivot": each fold's training residuals give the point c of the camera frame about
which the pose errors turn (``e_pos ~= c x e_rot``); the training poses are moved to c and
refitted, so that the position errors weighed are those of c, and the held-out errors are
taken back at the camera, as the other rows.

    python benchmarks/bench_ur10.py [--data DIR] [--folds 5] [--seed 0]

Every model is fitted by plain weighted least squares (``loss="linear"``, as FIGAROH fits)
with the default pose sigmas (0.05 mm, 1e-4 rad: the rotation weighs 0.5 mm per mrad) on
the training folds only; the held-out rows are predicted with the frames of their training
fit (no re-registration).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib.calibration import build_model, calibrate  # noqa: E402
from calib.pose_import import read_figaroh_poses  # noqa: E402
from calib.robot.urdf_convert import load_robot_description  # noqa: E402
from calib.utils import se3  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "ur10_handeye"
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


def fit(robot, table, geometry: str, effects=None, sigma_rot_rad=None):
    """Plain least-squares fit at a geometry level (reduced to its identifiable part)."""
    model = build_model(robot, effects, chebyshev=False, geometry=geometry, data=table)
    return calibrate(robot, table, model=model, reduce=True, loss="linear",
                     sigma_rot_rad=sigma_rot_rad)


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
    ``at_pivot``: refit with the poses moved to the training residuals' pivot point."""
    cal = fit(robot, train, geometry, effects, sigma_rot_rad)
    if not at_pivot:
        e_tr = cal.residuals(train)
        return cal.residuals(test), float(np.sqrt(np.mean(np.sum(e_tr[:, :3] ** 2, axis=1)))), \
            cal.model.n_params, None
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
    ``at_pivot``) the pivot point of each fold."""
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


ROWS = (  # label, geometry, effects, sigma_rot_rad (None: 1e-4), at the pivot
    ("registration only", "registration", None, None, False),
    ("joint offsets", "offsets", None, None, False),
    ("full geometry", "full", None, None, False),
    ("registration + board scale", "registration", "registration:scale=true", None, False),
    ("full geometry + board scale", "full", "registration:scale=true", None, False),
    ("full geometry, rotation sigma 1e-5", "full", None, 1e-5, False),
    ("registration, at the pivot", "registration", None, None, True),
    ("full geometry, at the pivot", "full", None, None, True),
    ("full, at the pivot, rotation 1e-5", "full", None, 1e-5, True),
)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    robot, table = load(args.data)
    print(f"UR10 eye-in-hand: {table.n} postures, {args.folds} row folds (seed {args.seed}), "
          "pooled held-out RMS")
    print(f"{'model':<36s} {'params':>7s} {'train mm':>9s} {'held-out mm':>12s} {'deg':>7s}"
          f"   FIGAROH mm / deg")
    for label, geometry, effects, sigma_rot, at_pivot in ROWS:
        cv = cross_validate(robot, table, geometry, effects, args.folds, args.seed, sigma_rot,
                            at_pivot)
        ref = FIGAROH.get(geometry) if effects is None and sigma_rot is None and not at_pivot \
            else None
        ref_s = f"{ref[0]:.3f} / {ref[1]:.3f}" if ref else ""
        print(f"{label:<36s} {min(cv['n_params']):>3d}-{max(cv['n_params']):<3d} "
              f"{cv['train_mm']:>9.3f} {cv['pos_mm']:>12.3f} {cv['rot_deg']:>7.3f}   {ref_s}")
        if at_pivot and geometry == "full" and sigma_rot is None:
            piv = np.array(cv["pivots"])
        if label == "full geometry":
            full_err = cv["errors"]
    print(f"FIGAROH full MAP (48 parameters): {FIGAROH_MAP[0]:.3f} mm / {FIGAROH_MAP[1]:.3f} deg")
    c = pivot_mm(full_err)
    explained = full_err[:, :3] + np.cross(full_err[:, 3:], c)
    rms = lambda e: float(np.sqrt(np.mean(np.sum(e**2, axis=1))))  # noqa: E731
    print(f"measuring side: the full geometry's held-out errors turn about c = "
          f"{' '.join(f'{v:.0f}' for v in c)} mm of the camera frame (per fold: "
          f"{' / '.join(f'{np.linalg.norm(v):.0f}' for v in piv)} mm away);")
    print(f"  the camera's position error {rms(full_err[:, :3]):.2f} mm is "
          f"{rms(explained):.2f} mm at c: a camera orientation error of "
          f"{1e3 * rms(full_err[:, 3:]):.1f} mrad times the lever to c (about the board, as a "
          "pose from a board reads)")
    print("  board scale: no gain (the fitted scale is absorbed or insignificant)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
