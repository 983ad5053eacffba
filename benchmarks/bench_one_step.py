"""The paper's one-step figure with and without our row weighting (printed, not a test).

    python benchmarks/bench_one_step.py              # paper-sim's setup, seed 0
    python benchmarks/bench_one_step.py --seeds 0 1 2
    python benchmarks/bench_one_step.py --seeds 0 1 2 --unweighted-design

Every identification method solves a row-whitened problem: position rows are divided by
0.05 mm and rotation rows by 1e-4 rad (``calib.identify.Problem``'s defaults), so a
radian of rotation error counts 500 times a millimetre. The paper's linear identification
``dU = J^+ E`` is unweighted: mm and rad rows count equally. With 60 configurations (360
equations) for 336 parameters the one-step estimate depends strongly on that choice, so
this script prints the median test residual after one step both ways, on the setup of
``elastocal paper-sim`` (k = 12, Tables 2-3, +/-90 deg limits, 60 DETMAX configurations
chosen from 3000 random candidates, 1000 random test configurations, noise-free; the
same draws in the same order, so the weighted row reproduces paper-sim's table).

"Unweighted" is ``Problem(model, data, sigma_pos_mm=1, sigma_rot_rad=1)``. The one step
is the first full Gauss-Newton step ``J^+ E`` from the nominal parameters (M2's first
iteration; the default and M1 take the same first step, LM a damped one). A last row per
seed takes that step with the paper's twist Jacobian (eq. 15) instead of the exact
derivative of the pose error that every method uses: the paper's step, literally.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib.calibration import build_model, position_errors_mm  # noqa: E402
from calib.design.detmax import detmax  # noqa: E402
from calib.identify import Problem, get_method  # noqa: E402
from calib.robot.nominal import paper12_robot  # noqa: E402
from calib.tables.posetable import PoseTable  # noqa: E402
from synthetic_images.truth import paper12_truth  # noqa: E402

#: (label, sigma_pos_mm, sigma_rot_rad) of the solves compared
WEIGHTINGS = (("weighted (ours: 0.05 mm, 1e-4 rad)", 0.05, 1e-4),
              ("unweighted (paper's J^+ E: 1 mm, 1 rad)", 1.0, 1.0))
PAPER_ONE_STEP_MEDIAN_MM = 28.629


def _table(prefix: str, q: np.ndarray) -> PoseTable:
    n = q.shape[0]
    return PoseTable(config=tuple(f"{prefix}{i + 1:04d}" for i in range(n)),
                     seq=np.arange(1, n + 1), q_rad=q)


def paper_sim_setup(seed: int, n_configs=60, n_test=1000, n_candidates=3000,
                    design_sigma=(None, None)):
    """The draws of ``elastocal paper-sim --seed SEED`` in its order: (bound model, data,
    test table, true test poses (n_test, 4, 4), true parameters (P,)).

    ``design_sigma`` (sigma_pos_mm, sigma_rot_rad) weights DETMAX's information matrix
    (paper-sim: the defaults, 0.05 mm / 1e-4 rad)."""
    rng = np.random.default_rng(seed)
    robot = paper12_robot(90.0)
    truth = paper12_truth(robot)
    model = build_model(robot, order=2)
    pool = robot.random_configurations(n_candidates, rng)
    test_q = robot.random_configurations(n_test, rng)
    test = _table("t", test_q)
    design = detmax(model, pool, n_configs, rng=rng, test_q=test_q,
                    sigma_pos_mm=design_sigma[0], sigma_rot_rad=design_sigma[1])
    data = truth.pose_table(_table("c", design.q_rad))
    bound = model.bind(data)
    named = truth.named_parameters()
    tv = np.array([named[n] for n in bound.param_names])
    return bound, data, test, truth.flange_poses(test), tv


def one_step_figures(seed: int, design_sigma=(None, None)) -> list[dict]:
    """Median test residual (mm) after one step and after convergence, and the worst
    parameter error after one step (%), for every weighting and method of paper-sim."""
    model, data, test, T_test, tv = paper_sim_setup(seed, design_sigma=design_sigma)
    uncal = np.median(position_errors_mm(model.predict(model.zeros(), test), T_test))
    rows = []
    for label, sp, sr in WEIGHTINGS:
        for method in ("adaptive", "iterative", "lm", "default"):
            res = get_method(method)(Problem(model, data, sp, sr), model.zeros())
            med = [float(np.median(position_errors_mm(model.predict(x, test), T_test)))
                   for x in (res.first_step, res.params)]
            rows.append({"seed": seed, "weighting": label, "method": method,
                         "uncalibrated_mm": float(uncal), "one_step_mm": med[0],
                         "converged_mm": med[1], "converged": res.converged,
                         "one_step_worst_pct": float(100 * np.max(
                             np.abs(res.first_step - tv) / np.abs(tv)))})
    # the paper's literal linear step: unweighted, with the twist Jacobian of eq. 15 (ours
    # differentiates the SE(3) log exactly; the two agree only at zero residual)
    r, J = Problem(model, data, 1.0, 1.0).residual_and_jacobian(model.zeros(), exact=False)
    x1 = np.linalg.lstsq(J, r, rcond=None)[0]
    rows.append({"seed": seed, "weighting": "unweighted, eq. 15 twist Jacobian",
                 "method": "J^+ E", "uncalibrated_mm": float(uncal),
                 "one_step_mm": float(np.median(position_errors_mm(model.predict(x1, test),
                                                                   T_test))),
                 "converged_mm": float("nan"), "converged": True,
                 "one_step_worst_pct": float(100 * np.max(np.abs(x1 - tv) / np.abs(tv)))})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--unweighted-design", action="store_true",
                    help="choose the DETMAX configurations unweighted too (1 mm, 1 rad)")
    args = ap.parse_args(argv)
    design_sigma = (1.0, 1.0) if args.unweighted_design else (None, None)
    print("DETMAX design " + ("unweighted (1 mm, 1 rad)" if args.unweighted_design
                              else "weighted as paper-sim (0.05 mm, 1e-4 rad)"))
    print(f"paper (MATLAB, M1): median test residual after one step {PAPER_ONE_STEP_MEDIAN_MM}"
          " mm")
    print(f"{'seed':>4}  {'weighting':<42} {'method':<10} {'uncal mm':>9} {'one step mm':>12}"
          f" {'worst %':>8} {'converged mm':>13}")
    for seed in args.seeds:
        for r in one_step_figures(seed, design_sigma):
            print(f"{r['seed']:>4}  {r['weighting']:<42} {r['method']:<10} "
                  f"{r['uncalibrated_mm']:>9.3f} {r['one_step_mm']:>12.4g} "
                  f"{r['one_step_worst_pct']:>8.4g} "
                  + (f"{r['converged_mm']:>13.2g}" if np.isfinite(r["converged_mm"])
                     else f"{'--':>13}")
                  + ("" if r["converged"] else "  (not converged)"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
