"""Subcommands for measurement design and compensation: design, multiload, compensate."""

from __future__ import annotations

import sys
from pathlib import Path

from elastocal.commands.argtypes import nonnegative_float, nonnegative_int, positive_int
from elastocal.commands.calibrate import print_unless_quiet
from elastocal.commands.inputs import add_robot_options, read_measurements, robot_from_args, uses_urdf_tables


def _identifiable_on(model, robot, q_rad):
    """``model`` reduced to the parameters that pose measurements at the candidate
    configurations ``q_rad`` (n, k) can determine (a URDF chain's MDH parameters include
    directions no pose table separates, e.g. a prismatic joint's offset against the next
    joint's ``d``): judged on poses of the nominal robot there."""
    import numpy as np

    from calib.identify.reduce import reduce_model
    from calib.robot.kinematics import forward_kinematics
    from calib.tables.posetable import PoseTable

    n = len(q_rad)
    table = PoseTable(config=tuple(f"c{i}" for i in range(n)), seq=np.arange(1, n + 1),
                      q_rad=q_rad, load_kg=np.zeros(n), source="<candidates>",
                      T_0_K=forward_kinematics(robot, q_rad))
    return reduce_model(model, table)[0]


def register(sub) -> None:
    from elastocal.commands.calibrate import add_sigma_options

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

    p = sub.add_parser(
        "multiload", help="combine models identified at several payloads",
        description="Combine model.json files identified at one payload each into a "
        "multi-load model: load-independent parameters (z0, d_alpha, d_a, d_d) averaged, "
        "elastic ones interpolated linearly in the tool mass (paper Step 5, eq. 26).")
    p.add_argument("--models", required=True, nargs="+", type=Path,
                   help="model.json files, one per payload")
    p.add_argument("--out", required=True, type=Path, help="multi-load model to write (JSON)")
    p.set_defaults(func=cmd_multiload)

    p = sub.add_parser(
        "compensate", help="compensated joint commands for target poses",
        description="Turn target poses (a pose table; its q columns are the nominal commands, "
        "used as seeds) into compensated joint commands with the identified model. Writes a "
        "configurations table and a per-row status table beside it. Targets that cannot be "
        "reached inside the joint limits are an error naming the rows (unless "
        "--allow-unreachable, which writes them flagged in the status table).")
    p.add_argument("--model", type=Path, default=None, help="model.json from calibrate")
    p.add_argument("--multiload", type=Path, default=None,
                   help="multi-load model (from 'elastocal multiload') instead of --model")
    p.add_argument("--targets", required=True, type=Path, help="target pose table (CSV)")
    p.add_argument("--out", required=True, type=Path, help="commands table to write (CSV)")
    p.add_argument("--status", type=Path, default=None,
                   help="per-row status table (default: OUT with _status before .csv)")
    p.add_argument("--load-kg", type=nonnegative_float, default=None,
                   help="tool mass for every row (default: the targets' load_kg column)")
    p.add_argument("--method", default="classified", choices=("classified", "full"),
                   help="classified (paper Step 6) or full (IK of the complete model)")
    p.add_argument("--outside", default="error", choices=("error", "clamp", "extrapolate"),
                   help="multi-load: loads outside the measured range (default error)")
    p.add_argument("--nominal-ik", action="store_true",
                   help="the q columns are rough guesses: solve the nominal robot's IK from "
                   "them first and start from that")
    p.add_argument("--allow-unreachable", action="store_true",
                   help="write the output even if some targets fail (flagged in the status)")
    p.set_defaults(func=cmd_compensate)


def cmd_design(args) -> int:
    import numpy as np

    from calib.calibration import build_model
    from calib.design.detmax import detmax, random_design
    from calib.tables.pointtable import write_point_table
    from calib.tables.posetable import write_pose_table
    from calib.utils.errors import InputError
    from calib.utils.outputs import check_output_file
    from elastocal.commands.calibrate import warn_few_configurations

    if not 0.0 <= args.margin < 0.5:
        raise InputError(f"--margin must be in [0, 0.5), got {args.margin}")
    check_output_file(args.out, (args.robot, args.candidates))
    robot = robot_from_args(args)
    model = build_model(robot, args.effects, order=args.order)
    rng = np.random.default_rng(args.seed)
    if args.candidates is not None:
        cand = read_measurements(robot, configs=args.candidates, require=False).q_rad
        src = f"{cand.shape[0]} candidates from {args.candidates}"
    else:
        cand = robot.random_configurations(args.pool, rng, margin=args.margin)
        src = f"{args.pool} random candidates"
    if uses_urdf_tables(robot):
        model = _identifiable_on(model, robot, cand)
    test_q = robot.random_configurations(args.n_test, np.random.default_rng(args.seed + 1))
    opts = dict(sigma_pos_mm=args.sigma_pos_mm, sigma_rot_rad=args.sigma_rot_rad,
                load_kg=args.load_kg, test_q=test_q)
    res = detmax(model, cand, args.n, rng=rng, progress=not args.quiet, **opts)
    rnd = [random_design(model, cand, args.n, rng=rng, column_scale=res.column_scale, **opts)
           for _ in range(args.random_trials)]
    chosen = res.configs_table(load_kg=args.load_kg)
    if uses_urdf_tables(robot):
        write_point_table(args.out, chosen, robot)
    else:
        write_pose_table(args.out, chosen)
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


def cmd_multiload(args) -> int:
    from calib.calibration import Calibration
    from calib.design.multiload import MultiLoadCalibration
    from calib.utils.errors import InputError
    from calib.utils.outputs import check_output_file

    if len(args.models) < 2:
        raise InputError("--models: give at least two model.json files, one per payload (a "
                         "single model is already the model of its payload)")
    check_output_file(args.out, args.models)
    cals = [Calibration.load(p) for p in args.models]
    ml = MultiLoadCalibration.from_calibrations(cals)
    ml.save(args.out)
    print_unless_quiet(args, f"{ml.describe()}\nwrote {args.out}")
    return 0


def _status_path(out: Path) -> Path:
    return out.with_name(out.stem + "_status" + (out.suffix or ".csv"))


def cmd_compensate(args) -> int:

    from calib.calibration import Calibration
    from calib.design.compensation import compensate
    from calib.design.multiload import MultiLoadCalibration
    from calib.tables.posetable import read_pose_table
    from calib.utils.errors import InputError
    from calib.utils.fileio import atomic_write_text
    from calib.utils.outputs import check_distinct, check_output_file

    if (args.model is None) == (args.multiload is None):
        raise InputError("give exactly one of --model and --multiload")
    status_path = args.status or _status_path(args.out)
    inputs = (args.model, args.multiload, args.targets)
    check_output_file(args.out, inputs)
    check_output_file(status_path, inputs, option="--status")
    check_distinct({"--out": args.out, "--status": status_path})
    source = (Calibration.load(args.model) if args.model is not None
              else MultiLoadCalibration.load(args.multiload))
    robot = source.model.robot
    targets = read_pose_table(args.targets, k=robot.k, require_poses=True)
    res = compensate(source, targets, method=args.method, load_kg=args.load_kg,
                     outside=args.outside, nominal_ik=args.nominal_ik)
    bad = res.failed_rows()
    if bad.size and not args.allow_unreachable:
        r = int(bad[0])
        more = f"; also rows {', '.join(str(int(b) + 1) for b in bad[1:6])}" if bad.size > 1 else ""
        more += " ..." if bad.size > 6 else ""
        raise InputError(
            f"target '{targets.config[r]}' cannot be reached: {res.status[r]} (model error "
            f"{res.model_pos_err_mm[r]:.3g} mm){more}; {bad.size} of {targets.n} targets failed "
            "(--allow-unreachable writes them flagged)",
            path=args.targets, row=r + 1)
    from calib.tables.posetable import write_pose_table

    write_pose_table(args.out, res.commands_table(targets))
    atomic_write_text(status_path, res.status_csv_text(targets))
    print_unless_quiet(args, f"{res.summary()}\nwrote {args.out} and {status_path}")
    if bad.size:
        print(f"warning: {bad.size} targets failed (rows "
              f"{', '.join(str(int(b) + 1) for b in bad[:10])}); see {status_path}",
              file=sys.stderr)
    return 0

