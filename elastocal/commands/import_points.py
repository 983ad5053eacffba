"""``elastocal import-points``: convert a motion-capture / tracker export into a point table.

The command only parses arguments and calls the public API; heavy modules are imported
inside the functions, so that ``elastocal --help`` starts fast.
"""

from __future__ import annotations

from pathlib import Path

from elastocal.commands.options import print_unless_quiet


def register(sub) -> None:
    p = sub.add_parser(
        "import-points", help="convert a motion-capture / tracker export into a point table",
        description="Convert a wide CSV (one row per configuration, every point's x, y, z in "
        "columns) into the point table of docs/points.md. --format figaroh reads FIGAROH's "
        "calibration files as they are (points x1,y1,z1..xN,yN,zN in m become ids 1..N in mm; "
        "joint columns keep their URDF names; row order is the seq); --format wide takes the "
        "columns and units from --point and --joint.")
    p.add_argument("file", type=Path, metavar="FILE", help="the export (CSV)")
    p.add_argument("--out", required=True, type=Path, metavar="points.csv",
                   help="point table to write")
    p.add_argument("--format", choices=("figaroh", "wide"), default="wide",
                   help="layout of FILE (default wide)")
    p.add_argument("--robot", type=Path, default=None, metavar="arm.urdf|robot.toml",
                   help="the robot: types the joint columns (needed by --format figaroh) and "
                   "checks their values against its limits")
    p.add_argument("--point", action="append", default=[], metavar="ID=XCOL,YCOL,ZCOL",
                   help="wide: a measured point and its three columns (repeatable)")
    p.add_argument("--point-unit", choices=("m", "mm"), default="mm",
                   help="wide: unit of the point columns (default mm)")
    p.add_argument("--joint", action="append", default=[], metavar="NAME[=COLUMN]:UNIT",
                   help="wide: a joint, its column (default: NAME) and unit m, mm, rad or deg, "
                   "in robot order (repeatable)")
    p.add_argument("--config-column", default=None, metavar="COLUMN",
                   help="wide: column with the configuration ids (default: the row number)")
    p.add_argument("--time-column", default=None, metavar="COLUMN",
                   help="wide: column with the measurement time in s (becomes time_s)")
    p.add_argument("--skip-nan", action="store_true",
                   help="leave rows with a NaN or empty value out (default: an error)")
    p.add_argument("--sigma-from-spread", action="store_true",
                   help="figaroh: each row's sigma_mm from its marker_std_mm (the spread over "
                   "the static plateau; no sample count: the spread itself)")
    p.add_argument("--spread-column", default=None, metavar="COLUMN",
                   help="wide: column with each row's spread over its static plateau (mm): "
                   "its sigma_mm, std/sqrt(n) with --count-column")
    p.add_argument("--count-column", default=None, metavar="COLUMN",
                   help="wide: column with the number of samples behind the spread")
    p.set_defaults(func=cmd_import_points)


def _joint_limits(path) -> dict:
    """Joint name -> (lower, upper) in rad / mm of every moving joint of a URDF or robot.toml."""
    from calib.robot.nominal import load_robot
    from calib.robot.urdf import read_urdf

    if path.suffix.lower() in (".urdf", ".xml"):
        return {j.name: (j.lower, j.upper) for j in read_urdf(path).joints.values() if j.moving}
    robot = load_robot(path)
    return {n: (float(lo), float(hi))
            for n, lo, hi in zip(robot.joint_names, robot.min_rad, robot.max_rad)}


def cmd_import_points(args) -> int:
    from calib.robot.urdf import read_urdf
    from calib.tables.importers import (
        WideLayout,
        figaroh_layout,
        parse_joint_columns,
        parse_point_columns,
        read_wide,
    )
    from calib.tables.pointtable import point_table_text
    from calib.utils.errors import InputError
    from calib.utils.fileio import atomic_write_text
    from calib.utils.outputs import check_output_file

    check_output_file(args.out, (args.file, args.robot))
    limits = None if args.robot is None else _joint_limits(args.robot)
    if args.format == "figaroh":
        if args.robot is None or args.robot.suffix.lower() not in (".urdf", ".xml"):
            raise InputError("--format figaroh needs --robot arm.urdf (it types the joint "
                             "columns: m for prismatic joints, rad for revolute ones)")
        if (args.point or args.joint or args.config_column or args.time_column
                or args.spread_column or args.count_column):
            raise InputError("--point/--joint/--config-column/--time-column/--spread-column/"
                             "--count-column are for --format wide")
        layout = figaroh_layout(args.file, read_urdf(args.robot), args.sigma_from_spread)
    else:
        if args.sigma_from_spread:
            raise InputError("--sigma-from-spread is for --format figaroh (wide: --spread-column)")
        layout = WideLayout(points=parse_point_columns(args.point), point_unit=args.point_unit,
                            joints=parse_joint_columns(args.joint),
                            config_column=args.config_column, time_column=args.time_column,
                            spread_column=args.spread_column, count_column=args.count_column)
    table, layout, skipped = read_wide(args.file, layout, skip_nan=args.skip_nan, limits=limits)
    atomic_write_text(args.out, point_table_text(table, layout))
    msg = (f"{table.n_configurations} configurations x {len(layout.points)} points "
           f"({', '.join(pid for pid, _ in layout.points)}), {len(layout.joints)} joints; "
           f"wrote {args.out}")
    if skipped:
        msg += f" ({skipped} row(s) with a NaN left out)"
    if layout.ignored:
        msg += f"; not read: {', '.join(layout.ignored)}"
    print_unless_quiet(args, msg)
    if table.sigma_pos_mm is not None:
        print_unless_quiet(args, noise_floor_line(table.sigma_pos_mm, layout.count_column))
    return 0


def noise_floor_line(sigma_mm, counted) -> str:
    """The console line on the row sigmas from plateau spreads and what they leave out."""
    from calib.tables.mocap import floor_text

    rule = "spread / sqrt(n)" if counted else "the spread itself (no sample count)"
    return f"row sigmas from the plateau spreads ({rule}), " + floor_text(sigma_mm)
