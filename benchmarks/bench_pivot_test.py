"""The pivot test's false alarms and power (calib/identify/pivot_test.py) on the pivot world
(elastocal/worlds/pivot_world.py: the UR10 with a camera on the flange, own forward
kinematics), 23 postures per draw as the real session has, for the fits the lab tests.

Cases: independent noise, isotropic (2 mm, 3.4 mrad per axis) and anisotropic (1, 1, 3 mm;
4, 4, 1 mrad along / about the camera axes), the latter also with 3 mrad joint offsets in
the true robot (structure a registration-only model lacks); and a planted turn of the
UR10's size (3.4 mrad per axis about (20, -30, 450) mm, 1 mm at the point). Prints, per
case and fitted level, how often the test fires (p < 1e-3) and the share of p-values below
0.01 / 0.05 / 0.2 (a proper test's null: about 1, 5, 20 %).

    python benchmarks/bench_pivot_test.py [--seeds 50] [--draws 2000]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib.identify.pivot_test import pivot_test  # noqa: E402
from elastocal.worlds.pivot_world import make_independent_world, make_world  # noqa: E402
from elastocal.worlds.ur10 import fit, load  # noqa: E402

OFFSETS = 3e-3 * np.array([1, -1, 1, 0.5, -1, 1])
CASES = {
    "independent, isotropic": lambda s: make_world(23, s, sigma_turn_rad=3.4e-3, sigma_pos_mm=2.0,
                                                   pivot_mm=(0, 0, 0)),
    "independent, anisotropic": lambda s: make_independent_world(23, s),
    "anisotropic + joint offsets": lambda s: make_independent_world(23, s, joint_offsets_rad=OFFSETS),
    "planted turn (UR10 size)": lambda s: make_world(23, s, sigma_turn_rad=3.4e-3, sigma_pos_mm=1.0),
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--draws", type=int, default=2000)
    args = ap.parse_args(argv)
    robot, _ = load()
    print(f"pivot test, {args.seeds} seeds x 23 postures, {args.draws} null draws per test")
    print(f"{'case':<30s} {'fitted':<13s} {'fired':>9s} {'p<0.01':>7s} {'p<0.05':>7s} {'p<0.2':>6s}"
          f" {'turn cost / true':>17s}")
    for name, world in CASES.items():
        for level in ("full", "registration"):
            t0, p, cost = time.perf_counter(), [], []
            for seed in range(args.seeds):
                w = world(seed)
                r = pivot_test(fit(robot, w.table, level), w.table, n_draws=args.draws)
                p.append(r["p_value"])
                if np.any(w.pivot_mm):
                    cost.append(r["turn_mm"] / (np.sqrt(2) * 3.4e-3 * np.linalg.norm(w.pivot_mm)))
            p = np.array(p)
            c = f"{np.mean(cost):.2f}" if cost else ""
            print(f"{name:<30s} {level:<13s} {int(np.sum(p < 1e-3)):>4d}/{p.size:<4d} "
                  f"{np.mean(p < 0.01):>7.2f} {np.mean(p < 0.05):>7.2f} {np.mean(p < 0.2):>6.2f}"
                  f" {c:>17s}   ({time.perf_counter() - t0:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
