"""``elastocal predict``: predict poses of configurations with a model.

The command only parses arguments and calls the public API; heavy modules are imported
inside the functions, so that ``elastocal --help`` starts fast.
"""

from __future__ import annotations

from pathlib import Path

from elastocal.commands.options import print_unless_quiet, warn_outside_limits


def register(sub) -> None:
    p = sub.add_parser("predict", help="predict poses of configurations with a model",
                       description="Write the predicted pose of the measured frame for every "
                       "row of a configurations table (configuration columns kept).")
    p.add_argument("--model", required=True, type=Path, help="model.json from calibrate")
    p.add_argument("--configs", required=True, type=Path,
                   help="configurations table, or a point table (CSV)")
    p.add_argument("--out", required=True, type=Path,
                   help="predictions (CSV): a pose table, or for a model with tool points one "
                   "row per configuration and point (config, point, x_mm, y_mm, z_mm)")
    p.set_defaults(func=cmd_predict)


def cmd_predict(args) -> int:
    from calib.calibration import Calibration
    from calib.measurement import expand_to_points, predicted_points_text
    from calib.tables.posetable import write_pose_table
    from calib.tables.robot_tables import read_measurements
    from calib.utils.errors import InputError
    from calib.utils.fileio import atomic_write_text
    from calib.utils.outputs import check_output_file

    check_output_file(args.out, (args.model, args.configs))
    cal = Calibration.load(args.model)
    configs = read_measurements(cal.robot, configs=args.configs, require=False)
    warn_outside_limits(cal.robot, configs, str(args.configs),
                        "the model extrapolates there (its Chebyshev terms were fitted inside)")
    tool = [e for e in cal.model.effects if e.name in ("tool-points", "tool-body")]
    if not tool:
        T = cal.predict(configs)
        write_pose_table(args.out, configs.with_poses(T))
        print_unless_quiet(args, f"predicted {configs.n} poses with {args.model}; wrote {args.out}")
        return 0
    rows, other = expand_to_points(configs, tool[0])
    if rows.n == 0:
        raise InputError(f"none of the table's points ({', '.join(other)}) is a tool point of "
                         "the model", path=args.configs)
    T = cal.predict(rows.with_poses(None))
    atomic_write_text(args.out, predicted_points_text(rows, T[:, :3, 3]))
    print_unless_quiet(args, f"predicted {rows.n} points ({rows.n_configurations} configurations) with "
                 f"{args.model}; wrote {args.out}"
                 + (f" (points {', '.join(other)} are not in the model: left out)" if other else ""))
    return 0
