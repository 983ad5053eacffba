"""``elastocal design``: choose D-optimal calibration configurations (DETMAX).

The command only parses arguments and calls the public API; heavy modules are imported
inside the functions, so that ``elastocal --help`` starts fast.
"""

from __future__ import annotations

import sys
from pathlib import Path

from elastocal.commands.argtypes import nonnegative_float, nonnegative_int, positive_int
from elastocal.commands.inputs import add_robot_options, robot_from_args
from elastocal.commands.options import add_sigma_options, print_unless_quiet, warn_few_configurations


def register(sub) -> None:
    p = sub.add_parser(
        "design", help="choose D-optimal calibration configurations (DETMAX)",
        description="Choose N configurations from a random candidate pool inside the joint "
        "limits (or from a given candidates table) by DETMAX D-optimal exchange; write them "
        "as a configurations table in a short-travel measuring order, and print the "
        "predicted accuracy of the set next to that of a random selection.")
    add_robot_options(p)
    p.add_argument("--out", required=True, type=Path,
                   help="configurations table to write (CSV; for a URDF robot with its joint "
                        "names, as docs/points.md)")
    p.add_argument("--n", type=positive_int, default=60,
                   help="number of configurations (default 60)")
    p.add_argument("--pool", type=positive_int, default=3000,
                   help="random candidates drawn inside the limits (default 3000)")
    p.add_argument("--candidates", type=Path, default=None,
                   help="configurations table to choose from instead of a random pool "
                   "(for example only configurations where the marker is visible)")
    p.add_argument("--margin", type=float, default=0.0,
                   help="keep random candidates this fraction of each joint range away from "
                   "the limits (default 0)")
    p.add_argument("--order", type=nonnegative_int, default=2,
                   help="Chebyshev order of the model (paper: 2)")
    p.add_argument("--effects", default=None, help="extra effects of the model (specs)")
    p.add_argument("--load-kg", type=nonnegative_float, default=0.0,
                   help="payload written to the load_kg column (default 0)")
    p.add_argument("--seed", type=int, default=0, help="random seed (pool and test points)")
    p.add_argument("--n-test", type=positive_int, default=1000,
                   help="random test configurations for the predicted accuracy (default 1000)")
    p.add_argument("--random-trials", type=nonnegative_int, default=5,
                   help="random selections to compare with (default 5)")
    add_sigma_options(p)
    p.set_defaults(func=cmd_design)


def cmd_design(args) -> int:
    import numpy as np

    from calib.design.detmax import design_model, detmax, random_design
    from calib.tables.robot_tables import read_measurements, write_configurations
    from calib.utils.errors import InputError
    from calib.utils.outputs import check_output_file

    if not 0.0 <= args.margin < 0.5:
        raise InputError(f"--margin must be in [0, 0.5), got {args.margin}")
    check_output_file(args.out, (args.robot, args.candidates))
    robot = robot_from_args(args)
    rng = np.random.default_rng(args.seed)
    if args.candidates is not None:
        cand = read_measurements(robot, configs=args.candidates, require=False).q_rad
        src = f"{cand.shape[0]} candidates from {args.candidates}"
    else:
        cand = robot.random_configurations(args.pool, rng, margin=args.margin)
        src = f"{args.pool} random candidates"
    model = design_model(robot, args.effects, order=args.order, candidates_q_rad=cand)
    test_q = robot.random_configurations(args.n_test, np.random.default_rng(args.seed + 1))
    opts = dict(sigma_pos_mm=args.sigma_pos_mm, sigma_rot_rad=args.sigma_rot_rad,
                load_kg=args.load_kg, test_q=test_q)
    res = detmax(model, cand, args.n, rng=rng, progress=not args.quiet, **opts)
    rnd = [random_design(model, cand, args.n, rng=rng, column_scale=res.column_scale, **opts)
           for _ in range(args.random_trials)]
    chosen = res.configs_table(load_kg=args.load_kg)
    write_configurations(args.out, chosen, robot)
    a = res.accuracy
    lines = [
        f"{robot.name}: {robot.k} joints, {model.n_params} parameters; {src}",
        f"DETMAX chose {res.n} configurations in {res.elapsed_s:.2f} s "
        f"({len(res.history) - 2} improving excursions, {res.message})",
        f"predicted accuracy with noise {res.sigma_pos_mm[0]:.3g} mm / "
        f"{res.sigma_rot_rad[0]:.3g} rad, at {a.n_test} random test configurations:",
        f"  {'selection':<18s} {'log det':>9s} {'median mm':>10s} {'RMS mm':>9s} "
        f"{'95% mm':>9s} {'rot RMS rad':>12s} {'cond':>9s}",
        f"  {'DETMAX':<18s} {res.logdet:9.1f} {a.pos_median_mm:10.4g} {a.pos_rms_mm:9.4g} "
        f"{a.pos_p95_mm:9.4g} {a.rot_rms_rad:12.3g} {a.condition_number:9.3g}",
    ]
    if rnd:
        def mean(f):
            return float(np.mean([f(r) for r in rnd]))

        lines.append(
            f"  {f'random (mean of {len(rnd)})':<18s} {mean(lambda r: r.logdet):9.1f} "
            f"{mean(lambda r: r.accuracy.pos_median_mm):10.4g} "
            f"{mean(lambda r: r.accuracy.pos_rms_mm):9.4g} "
            f"{mean(lambda r: r.accuracy.pos_p95_mm):9.4g} "
            f"{mean(lambda r: r.accuracy.rot_rms_rad):12.3g} "
            f"{mean(lambda r: r.accuracy.condition_number):9.3g}")
        gain = 1.0 - a.pos_median_mm / mean(lambda r: r.accuracy.pos_median_mm)
        lines.append(f"  DETMAX lowers the predicted median error by {100 * gain:.0f} %")
    lines.append(f"wrote {args.out}")
    print_unless_quiet(args, "\n".join(lines))
    warn_few_configurations(res.n, model.n_params)
    if a.rank < a.n_params:
        print(f"warning: the chosen set determines only {a.rank} of {a.n_params} parameter "
              "directions", file=sys.stderr)
    return 0
