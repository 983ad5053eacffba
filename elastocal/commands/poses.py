"""``elastocal poses``: camera poses to the base-frame pose table.

The command only parses arguments and calls the public API; heavy modules are imported
inside the functions, so that ``elastocal --help`` starts fast.
"""

from __future__ import annotations

import sys
from pathlib import Path

from elastocal.commands.options import (
    add_handeye_options,
    camera_poses_from_args,
    check_handeye_outputs,
    handeye_options,
    marker_files,
    print_unless_quiet,
)


def register(sub) -> None:
    p = sub.add_parser(
        "poses", help="camera poses to the base-frame pose table",
        description="T_0_K = inv(T_c_0) T_c_m1 inv(T_K_m1) per configuration, with "
        "sigma_pos_mm / sigma_rot_rad from the vision spread and the hand-eye uncertainty; "
        "writes the pose table that 'elastocal calibrate' reads.")
    add_handeye_options(p)
    p.add_argument("--handeye", type=Path, default=None,
                   help="handeye.json (default: compute it from the dataset)")
    p.add_argument("--configs", type=Path, default=None,
                   help="configurations table (default: the dataset's configs.csv)")
    p.add_argument("--out", required=True, type=Path, help="output pose table (CSV)")
    p.add_argument("--no-sigma", action="store_true",
                   help="leave the sigma_pos_mm / sigma_rot_rad columns out")
    p.set_defaults(func=cmd_poses)


def cmd_poses(args) -> int:
    from calib.robot.nominal import load_robot
    from calib.tables.posetable import read_pose_table, write_pose_table
    from calib.utils.errors import InputError
    from handeye.chain import compute_handeye, dataset_files
    from handeye.posechain import pose_table
    from handeye.poses_cam import read_poses_cam
    from handeye.result import load_handeye

    check_handeye_outputs(args, args.handeye, args.configs)
    f = dataset_files(args.dataset)
    robot = load_robot(f.robot)
    markers = marker_files(f)
    configs = read_pose_table(args.configs or f.configs, k=robot.k, require_poses=False)
    with camera_poses_from_args(args, args.out) as pc:
        poses_cam = read_poses_cam(pc, markers)
        if args.handeye is not None:
            he = load_handeye(args.handeye)
            if not he.trusted and not args.force:
                raise InputError("was written with --force and is marked not trusted; pass "
                                 "--force to use it anyway", path=args.handeye)
        else:
            res = compute_handeye(args.dataset, poses_cam, handeye_options(args, classic=False),
                                  markers=markers)
            he = res.transforms()
            print_unless_quiet(args, res.summary())
        out = pose_table(configs, poses_cam, he, robot, args.vision_floor_mm,
                         args.vision_floor_rad)
        table = out.table
        if args.no_sigma:
            table = table.__class__(table.config, table.seq, table.q_rad, table.load_kg,
                                    table.time_s, table.T_0_K, source=table.source)
        write_pose_table(args.out, table)
    print_unless_quiet(args, out.describe() + f"\nwrote {args.out}")
    if out.excluded:
        print(f"warning: {len(out.excluded)} configuration(s) without a marker-1 pose left out: "
              + ", ".join(out.excluded), file=sys.stderr)
    return 0
