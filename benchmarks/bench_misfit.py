"""Misfit is not an outlier: the default robust fit on data with a planted missing effect.

Per planted single library effect (synthetic_images.planted, the paper's 8-joint arm, 200
configurations, noise 0.02 mm / 5e-5 rad, signature 0.3 or 1.0 mm): rows the default
``calibrate`` leaves out (acceptance: at most 1 of 200) and whether it converged (exit 0).
Then the same data with 4 gross rows (2 flipped markers, 2 rows 20 mm off,
elastocal/worlds/outlier_world.py's corruptions): every gross row flagged, and the held-out position
error (RMS, mm, against the true arm) over the oracle's (the fit without the gross rows).
The misfit's tail (rows used) and the smallest gross row, both over the misfit's scale
(RMS per component), show the gap the decision is in.

    python benchmarks/bench_misfit.py                 # the matrix (several minutes)
    python benchmarks/bench_misfit.py --quick         # the issue's five cases
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from calib import calibrate  # noqa: E402
from elastocal.worlds.outlier_world import corrupt  # noqa: E402
from synthetic_images.planted import LIBRARY_PLANTS, MEASUREMENT_SIDE, planted_dataset  # noqa: E402

ISSUE = [("harmonic", 1), ("harmonic", 3), ("harmonic", 4), ("coupling", 2), ("backlash", 1)]


def matrix(quick: bool) -> list:
    if quick:
        return [(e, j, 1.0) for e, j in ISSUE]
    cases = [(e, j, s) for e, j in ISSUE for s in (0.3, 1.0)]
    for eff in LIBRARY_PLANTS:
        joints = (None,) if eff in MEASUREMENT_SIDE else ((2, 3, 5, 7) if eff != "friction" else (2, 4, 6, 8))
        for j in joints:
            for s in (0.3, 1.0):
                cases.append((eff, j, s))
    return cases


def heldout_rms_mm(cal, ds, n=300) -> float:
    rng = np.random.default_rng(99)
    q = ds.robot.random_configurations(n, rng)
    from calib import PoseTable
    t = PoseTable(config=[f"t{i}" for i in range(n)], seq=np.arange(n), q_rad=q)
    truth = ds.truth.measured_poses(t)
    d = cal.predict(t)[:, :3, 3] - truth[:, :3, 3]
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


def with_gross(ds, seed):
    rng = np.random.default_rng([seed, 18])
    bad = np.sort(rng.choice(ds.poses.n, 4, replace=False))
    T = ds.poses.T_0_K.copy()
    for j, i in enumerate(bad):
        T[i] = corrupt(T[i], ("flip", "20mm")[j % 2], rng)
    return ds.poses.with_poses(T), bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--gross", type=int, default=5, help="cases also run with gross rows")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    print("| effect | joint | signature (mm) | rows left out (of 200) | converged "
          "| largest used row / misfit scale | its misfit score (sigma) |")
    print("| --- | ---: | ---: | ---: | --- | ---: | ---: |")
    worst, fails, cases, tails = 0, 0, matrix(args.quick), []
    for eff, j, s in cases:
        try:
            ds = planted_dataset(eff, k=8, joints=j, seed=0, signature_mm=s)
        except ValueError as e:  # the effect does not reach the measured poses there
            print(f"| {eff} | {j} | {s} | skipped: {e} | - |")
            continue
        cal = calibrate(ds.robot, ds.poses)
        k = len(cal.outliers.excluded)
        tail = cal.settings["robust"]["misfit"]
        worst, fails = max(worst, k), fails + (not cal.converged)
        tails.append(tail.get("ratio_used", np.nan))
        print(f"| {eff} | {j} | {s} | {k} | {cal.converged} | {tail.get('ratio_used', np.nan):.1f} "
              f"| {tail.get('z_used', np.nan):.1f} |", flush=True)
    print(f"\n{len(tails)} cases run: at most {worst} rows left out, {fails} not converged; the misfit's "
          f"largest used row {np.nanmax(tails):.1f} x its scale\n")
    print("| effect + 2 flips + 2 x 20 mm | every gross row flagged | clean rows flagged "
          "| held-out / oracle | smallest row left out / misfit scale | its score (sigma) "
          "| largest used row / misfit scale |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    for eff, j in ISSUE[:args.gross]:
        ds = planted_dataset(eff, k=8, joints=j, seed=0, signature_mm=1.0)
        table, bad = with_gross(ds, 0)
        cal = calibrate(ds.robot, table)
        keep = np.ones(table.n, bool)
        keep[bad] = False
        oracle = calibrate(ds.robot, ds.poses.subset(keep))
        flagged = set(cal.outliers.excluded)
        tail = cal.settings["robust"]["misfit"]
        ratio = heldout_rms_mm(cal, ds) / heldout_rms_mm(oracle, ds)
        print(f"| {eff} j{j} | {set(bad.tolist()) <= flagged} | {len(flagged - set(bad.tolist()))} | "
              f"{ratio:.3f} | {tail.get('ratio_out', np.nan):.1f} "
              f"| {tail.get('z_out', np.nan):.1f} | {tail.get('ratio_used', np.nan):.1f} |", flush=True)
    print(f"\n({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
