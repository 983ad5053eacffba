"""Robust identification on tables with gross rows (elastocal/worlds/outlier_world.py: an independent
arm and corruptions in closed form; the paper's 8-joint arm, 60 configurations, 160
parameters, noise 0.02 mm / 5e-5 rad).

Per corruption and number of gross rows, over seeds: the held-out median position error
of the default (robust) fit over that of the clean fit of the same data (median and worst
seed), the same for the best a row-wise screen can do (the clean table without the
corrupted rows: "oracle"), and for plain least squares (``loss="linear"``, the paper's
estimator, on the first seeds only); how many seeds had every corrupted row flagged by its
configuration id, and how many clean rows were flagged. Then clean tables: the share of
seeds where no row is flagged, with the sigmas unknown (robust scale), given, and as
3-frame per-row columns (6 dof each).

    python benchmarks/bench_outliers.py                       # 10 seeds per case, 100 clean
    python benchmarks/bench_outliers.py --seeds 3 --clean-seeds 20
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

from calib import calibrate, paper8_robot  # noqa: E402
from elastocal.worlds.outlier_world import KINDS, heldout_median_mm, make_case  # noqa: E402

ROBOT = paper8_robot()
COUNTS = (1, 3, 6)


def _one(kind, n_bad, seed, linear: bool) -> dict:
    case = make_case(ROBOT, kind, n_bad, seed)
    e_clean = heldout_median_mm(calibrate(ROBOT, case.clean), case)
    t0 = time.perf_counter()
    cal = calibrate(ROBOT, case.corrupted)
    dt = time.perf_counter() - t0
    flagged = set(cal.outliers.configs)
    out = {"ratio": heldout_median_mm(cal, case) / e_clean,
           "oracle": heldout_median_mm(calibrate(ROBOT, case.without_bad()), case) / e_clean,
           "recall": case.bad_configs <= flagged, "false": len(flagged - case.bad_configs),
           "time_s": dt, "converged": cal.converged}
    if linear:
        lin = calibrate(ROBOT, case.corrupted, loss="linear")
        out["linear"] = heldout_median_mm(lin, case) / e_clean
    return out


def corrupted_table(seeds: int, linear_seeds: int) -> list[str]:
    lines = ["| corruption | gross rows | held-out / clean: median (worst) | oracle / clean: median (worst) "
             "| held-out / oracle: range | every bad row flagged | clean rows flagged "
             "| plain LS / clean (median) | time (s) |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    print("\n".join(lines), flush=True)
    for kind in (*KINDS, "mixed"):
        for n_bad in COUNTS:
            rs = [_one(kind, n_bad, s, s < linear_seeds) for s in range(seeds)]
            ratio = np.array([r["ratio"] for r in rs])
            oracle = np.array([r["oracle"] for r in rs])
            lin = [r["linear"] for r in rs if "linear" in r]
            lin_txt = f"{np.median(lin):.3g}" if lin else "-"
            vs = ratio / oracle
            lines.append(
                f"| {kind} | {n_bad} | {np.median(ratio):.3f} ({ratio.max():.3f}) | "
                f"{np.median(oracle):.3f} ({oracle.max():.3f}) | {vs.min():.4f}-{vs.max():.4f} | "
                f"{sum(r['recall'] for r in rs)}/{seeds} | "
                f"{sum(r['false'] for r in rs)} | {lin_txt} | {np.median([r['time_s'] for r in rs]):.2f} |")
            print(lines[-1], flush=True)
    return lines


def clean_table(seeds: int) -> list[str]:
    lines = ["| clean data, sigmas | seeds with no row flagged | rows flagged (of 60 x seeds) | "
             "held-out huber / linear: median (range) |", "| --- | ---: | ---: | ---: |"]
    print("\n".join(lines), flush=True)
    for label, frames, given in (("unknown (robust scale)", 0, False), ("given", 0, True),
                                 ("3-frame columns, 6 dof", 3, False)):
        none, rows, ratios = 0, 0, []
        for s in range(seeds):
            case = make_case(ROBOT, "none", 0, 1000 + s, frames=frames)
            kw = {"sigma_pos_mm": 0.02, "sigma_rot_rad": 5e-5} if given else {}
            cal = calibrate(ROBOT, case.clean, **kw)
            k = len(cal.outliers.rows)
            none += k == 0
            rows += k
            if s < 10:
                lin = calibrate(ROBOT, case.clean, loss="linear", **kw)
                ratios.append(heldout_median_mm(cal, case) / heldout_median_mm(lin, case))
        lines.append(f"| {label} | {none}/{seeds} ({100 * none / seeds:.0f} %) | {rows} | "
                     f"{np.median(ratios):.4f} ({min(ratios):.4f}-{max(ratios):.4f}) |")
        print(lines[-1], flush=True)
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=10, help="seeds per corrupted case")
    ap.add_argument("--linear-seeds", type=int, default=3, help="seeds with the plain LS fit too")
    ap.add_argument("--clean-seeds", type=int, default=100, help="clean seeds per noise setting")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    corrupted_table(args.seeds, args.linear_seeds)
    print()
    clean_table(args.clean_seeds)
    print(f"\n({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
