"""The model lab on the real UR10 eye-in-hand session (tests/data/ur10_handeye): its default
run (repeated CV over the geometry levels and the few-parameter effects, one-SE rule) with
its test for a measuring-side turn, and the same choice with the rows weighted by the pivot
noise model (issue 19: does knowing the pivot let the lab reach 3.4 mm?).

Rows: (a) the default lab (plain weighting); (b) its CV with the pivot and sigmas estimated
on every training fold (``select_by_cv(..., pose_pivot_mm="estimate")``, no held-out row
helps); (c) with the pivot taken once from all rows (the lab's finding; the held-out rows
help weigh themselves, optimistic). Each chosen model is then scored as bench_ur10.py
scores (5 row folds, seed 0, the pivot estimated per training fold, pooled RMS).

    python benchmarks/bench_ur10_lab.py        # ~3 min on 2 shared cores
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib.identify.pose_noise import PivotNoise  # noqa: E402
from calib.lab.cv import keep_session_order, select_by_cv  # noqa: E402
from calib.lab.loop import run_lab  # noqa: E402
from calib.lab.pose_noise_check import finding_lines  # noqa: E402
from calib.lab.select import default_candidates  # noqa: E402
from elastocal.worlds.ur10 import cross_validate, load  # noqa: E402


def _scored(robot, table, sel) -> str:
    """The chosen model on bench_ur10.py's folds: plain and pivot-noise weighting (mm)."""
    ch = sel.chosen
    eff = ",".join(ch.effects) or None
    t = keep_session_order(table)
    plain = cross_validate(robot, t, ch.geometry, eff)["pos_mm"]
    noise = cross_validate(robot, t, ch.geometry, eff, at_pivot="noise")["pos_mm"]
    return (f"chosen {ch.label} ({ch.n_params} par), lab CV {ch.cv_rms_mm:.3f} mm; 5 row folds: "
            f"{plain:.3f} mm plain, {noise:.3f} mm pivot-noise weighting")


def main() -> int:
    robot, table = load()
    lab = run_lab(robot, table, selection="cv", chebyshev=False)
    print("(a) the lab's default run:")
    print("  " + _scored(robot, table, lab.cv_selection))
    for line in finding_lines(lab.pose_noise):
        print("  " + line.strip())
    chk = lab.pose_noise
    cases = {"(b) CV with the pivot per training fold": {"pose_pivot_mm": "estimate"},
             "(c) CV with the pivot from all rows (optimistic)": {
                 "pose_noise": PivotNoise(chk["pivot_mm"], chk["sigma_pos_mm"], chk["sigma_turn_rad"])}}
    for name, opts in cases.items():
        sel = select_by_cv(robot, table, candidates=default_candidates(robot), chebyshev=False, **opts)
        geo = sel.choices[0]
        levels = ", ".join(f"{s.geometry} {s.cv_rms_mm:.3f}" for s in geo.scores)
        print(f"{name}: geometry levels (CV mm) {levels}")
        print("  " + _scored(robot, table, sel))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
