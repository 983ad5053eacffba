"""``elastocal import-poses``: convert FIGAROH's eye-in-hand poses into pose rows in a measuring frame.

The command only parses arguments and calls the public API; heavy modules are imported
inside the functions, so that ``elastocal --help`` starts fast.
"""

from __future__ import annotations

from pathlib import Path

from elastocal.commands.options import check_urdf_import, print_unless_quiet


def register(sub) -> None:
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
    from calib.robot.urdf_convert import load_robot_description
    from calib.tables.figaroh_poses import read_figaroh_poses
    from calib.tables.pointtable import point_table_text
    from calib.utils.fileio import atomic_write_text

    check_urdf_import(args)
    robot = load_robot_description(args.robot, args.base, args.tip)
    table = read_figaroh_poses(args.file, robot)
    atomic_write_text(args.out, point_table_text(table, robot))
    print_unless_quiet(args, f"{table.n} pose rows in the measuring frame, {robot.k} joints; "
                             f"wrote {args.out}")
    return 0
