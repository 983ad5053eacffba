"""The real TIAGo arm (FIGAROH's mocap protocol): fit on 2021-11-30, report 2021-11-26.

    python benchmarks/bench_tiago.py

Data: tests/data/tiago (37 training and 62 validation postures, four points of a marker
body, the URDF; README there). Every model is fitted on the training session only (the
registration of the mocap frame and the tool points included) and scored, without
re-registration, by the norm RMSE of point BL (point 1), ``sqrt(mean |e|^2)`` in mm, as
FIGAROH reports it. FIGAROH fits point BL only; "4 points" rows fit all four points of the
marker body (BL still scored). The lab rows: "lab loop, training only" is ``elastocal lab
--selection diagnose --geometry full`` (the diagnosis' suggestions added while the
single-split held-out error falls), with the default Huber loss and with ``--loss linear``;
"training only, repeated CV" is ``elastocal lab`` (``--selection cv``, its default for URDF
robots: repeated grouped cross-validation with the one-standard-error rule chooses the
geometry level and the effects, calib/lab/cv.py); "chosen on 11-26" is ``elastocal
lab --validate`` with the 11-26 session choosing the geometry level and the effects, so its
11-26 figure is optimistic (the two kept-back sessions give the honest one). Printed
figures, not a timed test (tests/calib/lab/test_tiago.py checks them).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib.lab.loop import run_lab  # noqa: E402
from calib.measurement import fit_points, only_points  # noqa: E402
from elastocal.worlds.tiago import FIGAROH, PLAIN, TRAIN, VALIDATION, load, score  # noqa: E402,F401

#: repeats of the lab's within-session cross-validation (``elastocal lab --repeats``, default 3)
CV_REPEATS = 3


def rows(robot, train, validation):
    """(label, parameters, training mm, 11-26 mm, FIGAROH entry or None, seconds)."""
    out = []
    bl = only_points(train, ["1"])
    for level in ("registration", "offsets", "full"):
        t0 = time.perf_counter()
        cal = fit_points(robot, bl, level, loss=PLAIN)
        out.append((f"{level} (point BL)", cal.model.n_params, *score(cal, train, validation),
                    FIGAROH[level], time.perf_counter() - t0))
    for level, effects, label in (("full", None, "full (4 points)"),
                                  ("full", "tool-body", "full (4 points, rigid tool body)")):
        t0 = time.perf_counter()
        cal = fit_points(robot, train, level, effects=effects, loss=PLAIN)
        out.append((label, cal.model.n_params, *score(cal, train, validation), None,
                    time.perf_counter() - t0))
    for loss in ("huber", PLAIN):
        t0 = time.perf_counter()
        lab = run_lab(robot, train, geometry="full", chebyshev=False, max_steps=4,
                      diagnose_options={"loss": loss})
        out.append((f"lab loop, training only, {loss} ({len(lab.steps) - 1} added)",
                    lab.final.model.n_params, *score(lab.final, train, validation), None,
                    time.perf_counter() - t0))
    t0 = time.perf_counter()
    cv = run_lab(robot, train, chebyshev=False, max_steps=4, selection="cv", cv_repeats=CV_REPEATS)
    out.append((f"lab, training only, repeated CV ({len(cv.cv_selection.chosen.effects)} added)",
                cv.final.model.n_params, *score(cv.final, train, validation), None,
                time.perf_counter() - t0))
    t0 = time.perf_counter()
    lab = run_lab(robot, train, chebyshev=False, validation=validation, choose_on_validation=True,
                  max_steps=4)
    out.append(("lab, chosen on 11-26 (optimistic)", lab.final.model.n_params,
                *score(lab.final, train, validation), None, time.perf_counter() - t0))
    return out, lab, cv


def main() -> int:
    robot, train, validation = load()
    print(f"TIAGo: {robot.k} joints ({', '.join(robot.joint_types[:1])} torso), training "
          f"{train.n_configurations} postures, validation {validation.n_configurations} postures")
    print(f"{'model':<40s} {'params':>6s} {'train':>7s} {'11-26':>7s}   "
          f"{'FIGAROH':>7s} {'train':>6s} {'11-26':>6s} {'time':>7s}")
    table, lab, cv = rows(robot, train, validation)
    for label, n, tr, va, fig, dt in table:
        ref = f"{fig[0]:>7d} {fig[1]:6.2f} {fig[2]:6.2f}" if fig else f"{'':>7s} {'':>6s} {'':>6s}"
        print(f"{label:<40s} {n:6d} {tr:7.3f} {va:7.3f}   {ref} {dt:6.2f}s")
    print("norm RMSE of point BL (mm), fitted on 2021-11-30 only, scored on 2021-11-26 "
          "without re-registration")
    print("the lab's choice on the training session alone (elastocal lab, the default for URDF robots):")
    for line in cv.cv_selection.lines():
        print("  " + line)
    print("the lab's choice on 11-26 (elastocal lab --validate), all four points:")
    for line in lab.selection.lines():
        print("  " + line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
