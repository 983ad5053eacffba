"""``elastocal import-mocap``: convert motion-capture body poses into pose rows of one body in
another's frame.

The command only parses arguments and calls the public API; heavy modules are imported
inside the functions, so that ``elastocal --help`` starts fast.
"""

from __future__ import annotations

from pathlib import Path

from elastocal.commands.options import check_urdf_import, print_unless_quiet


def register(sub) -> None:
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


def cmd_import_mocap(args) -> int:
    import numpy as np

    from calib.robot.urdf import read_urdf
    from calib.robot.urdf_convert import robot_from_urdf
    from calib.tables.mocap import BODY_RADIUS_MM, floor_text, read_mocap_bodies
    from calib.tables.pointtable import point_table_text
    from calib.utils.errors import InputError
    from calib.utils.fileio import atomic_write_text

    check_urdf_import(args)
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
