"""UR10 eye-in-hand (real data, ../shared/data/ur10_handeye, copied to
tests/data/ur10_handeye): the camera's pose in the board frame as pose rows in a measuring
frame (registration = board in base, 6D; tool frame = camera on the flange, 6D), 5 row folds
within the session (seed 0), pooled held-out position RMS (mm) and rotation RMS (deg),
against FIGAROH's published figures.

"At the pivot": each fold's training residuals give the point c of the camera frame about
which the pose errors turn (``e_pos ~= c x e_rot``); the training poses are moved to c and
refitted, so that the position errors weighed are those of c, and the held-out errors are
taken back at the camera, as the other rows.

"Pivot noise": the library's weighting of the same (``calibrate(pose_pivot_mm="estimate")``,
docs/pose_noise.md): a first fit, the pivot and the sigmas of its residuals, the fit with the
rows' errors weighed at the pivot; the held-out errors are then split at each fold's pivot.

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

from elastocal.worlds.ur10 import (  # noqa: E402
    DATA,
    FIGAROH,
    FIGAROH_MAP,
    cross_validate,
    fit,
    fold_plan,
    load,
    pivot_mm,
)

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
    ("registration, pivot noise", "registration", None, None, "noise"),
    ("full geometry, pivot noise", "full", None, None, "noise"),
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
    noise_rows = []
    for label, geometry, effects, sigma_rot, at_pivot in ROWS:
        cv = cross_validate(robot, table, geometry, effects, args.folds, args.seed, sigma_rot,
                            at_pivot)
        ref = FIGAROH.get(geometry) if effects is None and sigma_rot is None and not at_pivot \
            else None
        ref_s = f"{ref[0]:.3f} / {ref[1]:.3f}" if ref else ""
        print(f"{label:<36s} {min(cv['n_params']):>3d}-{max(cv['n_params']):<3d} "
              f"{cv['train_mm']:>9.3f} {cv['pos_mm']:>12.3f} {cv['rot_deg']:>7.3f}   {ref_s}")
        if at_pivot is True and geometry == "full" and sigma_rot is None:
            piv = np.array(cv["pivots"])
        if label == "full geometry":
            full_err = cv["errors"]
        if at_pivot == "noise":
            noise_rows.append((label, geometry, cv))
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
    for label, geometry, cv in noise_rows:
        print(_split_line(label, cv, rms))
        print(f"    rotation RMS {_train_rot_mrad(robot, table, geometry, args.folds, args.seed):.1f} "
              f"mrad in the training rows, {1e3 * np.radians(cv['rot_deg']):.1f} mrad held out")
    return 0


def _train_rot_mrad(robot, table, geometry, folds, seed) -> float:
    """Mean over the folds of the training rows' rotation RMS (mrad) of the pivot-noise fit."""
    out = []
    for test in fold_plan(table.n, folds, seed):
        train = table.subset(np.setdiff1d(np.arange(table.n), test))
        e = fit(robot, train, geometry, pose_pivot_mm="estimate").residuals(train)
        out.append(1e3 * np.sqrt(np.mean(np.sum(e[:, 3:] ** 2, axis=1))))
    return float(np.mean(out))


def _split_line(label, cv, rms) -> str:
    """A pivot-noise row's held-out errors split at its folds' pivots: the part at the
    pivot and the camera's turn about it (the measuring side's share)."""
    plan = fold_plan(cv["errors"].shape[0], len(cv["pivots"]))
    at, turn = np.empty((cv["errors"].shape[0], 3)), np.empty((cv["errors"].shape[0], 3))
    for test, c in zip(plan, cv["pivots"]):
        e = cv["errors"][test]
        turn[test] = -np.cross(e[:, 3:], c)
        at[test] = e[:, :3] - turn[test]
    d = [np.linalg.norm(c) for c in cv["pivots"]]
    return (f"  {label} (estimated pivot): held-out {cv['pos_mm']:.2f} mm at the camera: "
            f"{rms(at):.2f} mm at the pivot, {rms(turn):.2f} mm from the turn about it "
            f"({1e3 * np.radians(cv['rot_deg']):.1f} mrad x {min(d):.0f}-{max(d):.0f} mm)")


if __name__ == "__main__":
    raise SystemExit(main())
