"""UR10 eye-in-hand (real data, ../shared/data/ur10_handeye): the camera's pose in the board
frame (copied to tests/data/ur10_handeye) as pose rows in a measuring frame (registration = board in base, 6D; tool frame =
camera on the flange, 6D), 5 row folds within the session (seed 0), pooled held-out
position RMS (mm) and rotation RMS (deg), against FIGAROH's published figures.

    python benchmarks/bench_ur10.py [--data DIR] [--folds 5] [--seed 0]

Every model is fitted by plain weighted least squares (``loss="linear"``, as FIGAROH fits)
with the default pose sigmas (0.05 mm, 1e-4 rad: the rotation weighs 0.5 mm per mrad) on
the training folds only; the held-out rows are predicted with the frames of their training
fit (no re-registration).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib.calibration import build_model, calibrate  # noqa: E402
from calib.pose_import import read_figaroh_poses  # noqa: E402
from calib.urdf_convert import load_robot_description  # noqa: E402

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


def fit(robot, table, geometry: str, effects=None):
    """Plain least-squares fit at a geometry level (reduced to its identifiable part)."""
    model = build_model(robot, effects, chebyshev=False, geometry=geometry, data=table)
    return calibrate(robot, table, model=model, reduce=True, loss="linear")


def cross_validate(robot, table, geometry: str, effects=None, folds=5, seed=0) -> dict:
    """Pooled held-out errors of 5 row folds: position RMS (mm), rotation RMS (deg), the
    per-row held-out errors (n, 6) and the training RMS of each fold."""
    err = np.full((table.n, 6), np.nan)
    train_rms, n_params = [], []
    for test in fold_plan(table.n, folds, seed):
        train = np.setdiff1d(np.arange(table.n), test)
        cal = fit(robot, table.subset(train), geometry, effects)
        err[test] = cal.residuals(table.subset(test))
        e_tr = cal.residuals(table.subset(train))
        train_rms.append(float(np.sqrt(np.mean(np.sum(e_tr[:, :3] ** 2, axis=1)))))
        n_params.append(cal.model.n_params)
    return {"pos_mm": float(np.sqrt(np.mean(np.sum(err[:, :3] ** 2, axis=1)))),
            "rot_deg": float(np.degrees(np.sqrt(np.mean(np.sum(err[:, 3:] ** 2, axis=1))))),
            "errors": err, "train_mm": float(np.mean(train_rms)), "n_params": n_params}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    robot, table = load(args.data)
    print(f"UR10 eye-in-hand: {table.n} postures, {args.folds} row folds (seed {args.seed}), "
          "pooled held-out RMS")
    print(f"{'model':<34s} {'params':>7s} {'train mm':>9s} {'held-out mm':>12s} {'deg':>7s}"
          f"   FIGAROH mm / deg")
    rows = [("registration only", "registration", None), ("joint offsets", "offsets", None),
            ("full geometry", "full", None),
            ("registration + board scale", "registration", "registration:scale=true"),
            ("full geometry + board scale", "full", "registration:scale=true")]
    for label, geometry, effects in rows:
        cv = cross_validate(robot, table, geometry, effects, args.folds, args.seed)
        ref = FIGAROH.get(geometry) if effects is None else None
        ref_s = f"{ref[0]:.3f} / {ref[1]:.3f}" if ref else ""
        print(f"{label:<34s} {min(cv['n_params']):>3d}-{max(cv['n_params']):<3d} "
              f"{cv['train_mm']:>9.3f} {cv['pos_mm']:>12.3f} {cv['rot_deg']:>7.3f}   {ref_s}")
    print(f"FIGAROH full MAP (48 parameters): {FIGAROH_MAP[0]:.3f} mm / {FIGAROH_MAP[1]:.3f} deg")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
