"""Subcommands for URDF robots and point measurements: import-points, export-urdf.

(``calibrate``, ``predict``, ``diagnose`` and ``lab`` accept URDF robots and point tables
through their ``--robot``/``--points`` options, see :mod:`elastocal.commands.inputs`.)
"""

from __future__ import annotations

from pathlib import Path

from elastocal.commands.calibrate import print_unless_quiet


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
    p.set_defaults(func=cmd_import_points)

    p = sub.add_parser(
        "export-urdf", help="write the calibrated geometry into a copy of the URDF",
        description="Write the calibrated rigid geometry (every placement error and the joint "
        "zero offsets) of a model calibrated on a URDF robot into a copy of that URDF: the "
        "moving joints' <origin> elements change, nothing else. The measuring frame's "
        "registration and the tool points are not robot geometry and are not written.")
    p.add_argument("--model", required=True, type=Path, metavar="DIR/model.json",
                   help="model.json from calibrate (robot given as URDF)")
    p.add_argument("--out", required=True, type=Path, metavar="calibrated.urdf",
                   help="the URDF to write")
    p.set_defaults(func=cmd_export_urdf)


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

    if args.out.exists() and args.out.resolve() == args.file.resolve():
        raise InputError("--out is the input file; give another name", path=args.out)
    limits = None if args.robot is None else _joint_limits(args.robot)
    if args.format == "figaroh":
        if args.robot is None or args.robot.suffix.lower() not in (".urdf", ".xml"):
            raise InputError("--format figaroh needs --robot arm.urdf (it types the joint "
                             "columns: m for prismatic joints, rad for revolute ones)")
        if args.point or args.joint or args.config_column or args.time_column:
            raise InputError("--point/--joint/--config-column/--time-column are for --format wide")
        layout = figaroh_layout(args.file, read_urdf(args.robot))
    else:
        layout = WideLayout(points=parse_point_columns(args.point), point_unit=args.point_unit,
                            joints=parse_joint_columns(args.joint),
                            config_column=args.config_column, time_column=args.time_column)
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
    return 0


def cmd_export_urdf(args) -> int:
    from calib.calibration import Calibration
    from calib.robot.urdf_export import export_urdf
    from calib.utils.errors import InputError
    from calib.utils.fileio import atomic_write_text

    if args.out.is_dir():
        raise InputError("--out is a folder; give the URDF file to write", path=args.out)
    cal = Calibration.load(args.model)
    text, summary = export_urdf(cal.model, cal.params)
    src = cal.robot.source.get("path", "")
    if src and Path(src).exists() and args.out.resolve() == Path(src).resolve():
        raise InputError("--out is the model's own URDF; give another name", path=args.out)
    atomic_write_text(args.out, text)
    print_unless_quiet(args, f"wrote {args.out}: origins of {len(summary['changed'])} joints corrected "
                 f"({', '.join(summary['changed'])})")
    if summary["left_out"]:
        print_unless_quiet(args, "not expressible in a URDF, left out: " + ", ".join(summary["left_out"]))
    return 0
