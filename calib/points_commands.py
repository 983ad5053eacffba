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
    p.add_argument("--sigma-from-spread", action="store_true",
                   help="figaroh: each row's sigma_mm from its marker_std_mm (the spread over "
                   "the static plateau; no sample count: the spread itself)")
    p.add_argument("--spread-column", default=None, metavar="COLUMN",
                   help="wide: column with each row's spread over its static plateau (mm): "
                   "its sigma_mm, std/sqrt(n) with --count-column")
    p.add_argument("--count-column", default=None, metavar="COLUMN",
                   help="wide: column with the number of samples behind the spread")
    p.set_defaults(func=cmd_import_points)

    _register_import_mocap(sub)
    _register_import_poses(sub)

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


def _register_import_mocap(sub) -> None:
    p = sub.add_parser(
        "import-mocap", help="convert motion-capture body poses into pose rows of one body in "
        "another's frame",
        description="Convert an export with the poses of several tracked bodies (per body b: "
        "b_x, b_y, b_z in m, b_qx, b_qy, b_qz, b_qw, optional n_b and b_std_mm) into a point "
        "table of pose rows in the measuring frame (docs/points.md): the pose of body --measure "
        "(on the tip link, unknown tool frame) in body --in's frame (on the base link, unknown "
        "registration). Rows whose body orientation the motion capture relabelled are named "
        "and left out.")
    p.add_argument("file", type=Path, metavar="FILE", help="the export (CSV)")
    p.add_argument("--out", required=True, type=Path, metavar="points.csv",
                   help="point table to write")
    p.add_argument("--robot", required=True, type=Path, metavar="arm.urdf", help="the URDF")
    p.add_argument("--base", default=None, metavar="LINK", help="base link of the chain")
    p.add_argument("--tip", default=None, metavar="LINK", help="tip link of the chain")
    p.add_argument("--measure", required=True, metavar="BODY", help="the body on the tip link")
    p.add_argument("--in", dest="in_body", required=True, metavar="BODY",
                   help="the body on the base link whose frame is the measuring frame")
    p.add_argument("--body", action="append", default=[], metavar="BODY=LINK",
                   help="a body to check for relabelling and its link (repeatable; default: "
                   "--in on the base link, --measure on the tip link)")
    p.add_argument("--body-radius-mm", type=float, default=None, metavar="MM",
                   help="radius of the bodies' marker sets: a body's orientation sigma is its "
                   "position sigma over it (default 100)")
    p.add_argument("--keep-flagged", action="store_true",
                   help="keep the rows flagged as relabelled (default: left out)")
    p.add_argument("--skip-nan", action="store_true",
                   help="leave rows where a body is missing out (default: an error)")
    p.set_defaults(func=cmd_import_mocap)


def _register_import_poses(sub) -> None:
    p = sub.add_parser(
        "import-poses", help="convert FIGAROH's eye-in-hand poses into pose rows in a measuring "
        "frame",
        description="Convert FIGAROH's eye-in-hand calibration file (x1, y1, z1 in m and phix1, "
        "phiy1, phiz1 in rad, R = Rz Ry Rx: the camera's pose in the board frame; one column per "
        "joint of the chain) into a point table of pose rows with frame=measuring "
        "(docs/points.md): calibrate then estimates the board in the base and the camera on "
        "the tip link (6D each) with the robot.")
    p.add_argument("file", type=Path, metavar="FILE", help="the FIGAROH file (CSV)")
    p.add_argument("--out", required=True, type=Path, metavar="points.csv",
                   help="point table to write")
    p.add_argument("--robot", required=True, type=Path, metavar="arm.urdf", help="the URDF")
    p.add_argument("--base", default=None, metavar="LINK", help="base link of the chain")
    p.add_argument("--tip", default=None, metavar="LINK",
                   help="tip link of the chain (the link the camera is on)")
    p.set_defaults(func=cmd_import_poses)


def cmd_import_poses(args) -> int:
    from calib.pose_import import read_figaroh_poses
    from calib.robot.urdf_convert import load_robot_description
    from calib.tables.pointtable import point_table_text
    from calib.utils.errors import InputError
    from calib.utils.fileio import atomic_write_text

    if args.out.exists() and args.out.resolve() == args.file.resolve():
        raise InputError("--out is the input file; give another name", path=args.out)
    if args.robot.suffix.lower() not in (".urdf", ".xml"):
        raise InputError("--robot must be a URDF (.urdf)", path=args.robot)
    robot = load_robot_description(args.robot, args.base, args.tip)
    table = read_figaroh_poses(args.file, robot)
    atomic_write_text(args.out, point_table_text(table, robot))
    print_unless_quiet(args, f"{table.n} pose rows in the measuring frame, {robot.k} joints; "
                             f"wrote {args.out}")
    return 0


def cmd_import_mocap(args) -> int:
    import numpy as np

    from calib.mocap_import import BODY_RADIUS_MM, floor_text, read_mocap_bodies
    from calib.robot.urdf import read_urdf
    from calib.robot.urdf_convert import robot_from_urdf
    from calib.tables.pointtable import point_table_text
    from calib.utils.errors import InputError
    from calib.utils.fileio import atomic_write_text

    if args.out.exists() and args.out.resolve() == args.file.resolve():
        raise InputError("--out is the input file; give another name", path=args.out)
    if args.robot.suffix.lower() not in (".urdf", ".xml"):
        raise InputError("--robot must be a URDF (.urdf)", path=args.robot)
    radius = BODY_RADIUS_MM if args.body_radius_mm is None else args.body_radius_mm
    if not radius > 0:
        raise InputError(f"--body-radius-mm must be positive, got {radius}")
    links = None
    if args.body:
        links = {}
        for item in args.body:
            b, sep, link = item.partition("=")
            if not sep or not b.strip() or not link.strip():
                raise InputError(f"--body '{item}': expected BODY=LINK")
            links[b.strip()] = link.strip()
    urdf = read_urdf(args.robot)
    chain = urdf.chain(args.base, args.tip)
    bad = [link for link in (links or {}).values() if link not in urdf.links]
    if bad:
        raise InputError(f"--body: no link '{bad[0]}' in the URDF", path=args.robot)
    res = read_mocap_bodies(args.file, urdf, chain.base, chain.tip, args.measure, args.in_body,
                            links=links, body_radius_mm=radius, skip_nan=args.skip_nan)
    for f in res.flags:
        print_unless_quiet(args, f"flagged: {f.text()}")
    table = res.table
    if res.flags and not args.keep_flagged:
        drop = {f.row for f in res.flags}
        table = table.subset(np.flatnonzero([r not in drop for r in res.rows]))
    robot = robot_from_urdf(chain)
    atomic_write_text(args.out, point_table_text(table, robot))
    left = "" if args.keep_flagged or not res.flags else f", {len({f.row for f in res.flags})} left out"
    print_unless_quiet(args, f"{table.n} pose rows ('{args.measure}' in '{args.in_body}'){left}; "
                             f"wrote {args.out}")
    if table.sigma_pos_mm is not None:
        counted = "std / sqrt(n)" if table.sigma_dof is not None else "std (no sample count)"
        print_unless_quiet(args, f"row sigmas from the plateau spreads ({counted}; orientation: "
                                 f"position sigma / {radius:g} mm), "
                                 + floor_text(table.sigma_pos_mm))
    return 0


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
    from calib.mocap_import import floor_text

    rule = "spread / sqrt(n)" if counted else "the spread itself (no sample count)"
    return f"row sigmas from the plateau spreads ({rule}), " + floor_text(sigma_mm)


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
