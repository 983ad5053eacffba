"""``elastocal handeye``: camera-to-base and marker-on-flange transforms from tracker data.

The command only parses arguments and calls the public API; heavy modules are imported
inside the functions, so that ``elastocal --help`` starts fast.
"""

from __future__ import annotations

import sys
from pathlib import Path

from elastocal.commands.argtypes import positive_float
from elastocal.commands.options import (
    add_handeye_options,
    camera_poses_from_args,
    check_handeye_outputs,
    handeye_options,
    marker_files,
    print_unless_quiet,
    say,
)


def register(sub) -> None:
    p = sub.add_parser(
        "handeye", help="camera-to-base and marker-on-flange transforms from tracker data",
        description="Fit the tracker touches (docs/TRACKER.md), find the joint axes, F_K and "
        "T_K_m1, and T_c_0 by the dual-target transfer, directly from marker-2 and combined; "
        "compare with the classic AX=XB / AX=ZB solvers. Writes a JSON file and prints a "
        "summary. Nothing is written when a transform cannot be trusted (unless --force). "
        "With --setup eye-in-hand / eye-to-hand: the everyday hand-eye from camera-to-board "
        "poses and flange poses (or joints and a URDF), docs/handeye.md.")
    add_handeye_options(p, dataset_required=False)
    p.add_argument("--out", required=True, type=Path, help="output file (handeye.json)")
    p.add_argument("--method", default="combined", choices=("combined", "dual-target", "direct"),
                   help="T_c_0 used downstream (default combined)")
    p.add_argument("--axis-points", default="frame", choices=("frame", "origin"),
                   help="fit joint axes to the arcs of the marker frame (default) or of its "
                   "origin only (the paper's wording)")
    p.add_argument("--min-arc-deg", type=positive_float, default=30.0,
                   help="shortest accepted arc of a joint sweep (deg)")
    p.add_argument("--no-classic", action="store_true", help="skip the classic solvers")
    p.add_argument("--plot", type=Path, default=None,
                   help="also write a PNG of the fits and checks (arcs, per-angle T_K_m1, "
                   "per-configuration T_c_0, classic solvers)")
    _everyday_options(p)
    p.set_defaults(func=cmd_handeye)


def cmd_handeye(args) -> int:
    from calib.utils.errors import InputError
    from calib.utils.extras import require
    from handeye.chain import compute_handeye, dataset_files

    if args.setup != "tracker":
        return cmd_everyday(args)
    if args.dataset is None:
        raise InputError("the tracker set-up needs --dataset (or give --setup eye-in-hand / "
                         "eye-to-hand with --camera-poses and --robot-poses or --joints)")
    given = [o for o in _EVERYDAY_ONLY if getattr(args, o, None) is not None]
    if given:
        raise InputError(f"--{given[0].replace('_', '-')} belongs to --setup eye-in-hand / "
                         "eye-to-hand, not the tracker set-up")

    if not args.no_classic:
        require("cv2", what="elastocal handeye without --no-classic")
    check_handeye_outputs(args, plot=args.plot)
    opts = handeye_options(args, method=args.method, axis_points=args.axis_points,
                    min_arc_deg=args.min_arc_deg, classic=not args.no_classic)
    with camera_poses_from_args(args, args.out) as pc:
        res = compute_handeye(args.dataset, pc, opts, markers=marker_files(dataset_files(args.dataset)))
        res.save(args.out)
    if args.plot is not None:
        from handeye.plots import plot_handeye

        plot_handeye(res, args.plot)
    print_unless_quiet(args, res.summary() + f"\nwrote {args.out}"
                       + (f" and {args.plot}" if args.plot is not None else ""))
    if not res.trusted:
        print(f"warning: {args.out} was written with --force although: "
              + "; ".join(res.untrusted_reasons), file=sys.stderr)
    return 0


# ---- the everyday hand-eye: eye-in-hand / eye-to-hand (handeye.everyday) ----------------

_EVERYDAY_ONLY = ("camera_poses", "camera_images", "camera", "board", "robot_poses", "joints",
                  "robot", "base", "tip", "camera_sigma", "robot_sigma")


def _everyday_options(p) -> None:
    from elastocal.commands.inputs import add_robot_options

    g = p.add_argument_group("eye-in-hand / eye-to-hand (--setup; docs/handeye.md)")
    g.add_argument("--setup", default="tracker", choices=("tracker", "eye-in-hand", "eye-to-hand"),
                   help="tracker: the paper's laser-tracker route (default); eye-in-hand: camera "
                   "on the flange, board fixed; eye-to-hand: camera fixed, board on the flange")
    c = g.add_mutually_exclusive_group()
    c.add_argument("--camera-poses", type=Path, default=None, metavar="camera.csv",
                   help="board poses from the calibrated camera, one row per robot pose")
    c.add_argument("--camera-images", type=Path, default=None, metavar="DIR",
                   help="one board image per robot pose, named <pose id>.png; the board poses "
                   "from --camera and --board (vision)")
    g.add_argument("--camera", type=Path, default=None, metavar="camera.json",
                   help="the calibrated camera (elastocal intrinsics) for --camera-images")
    g.add_argument("--board", type=Path, default=None, metavar="board.json",
                   help="the board (vision format) for --camera-images")
    g.add_argument("--corner-floor-px", type=positive_float, default=0.05,
                   help="--camera-images: smallest 1-sigma of a corner (px) for the pose "
                   "covariance (default 0.05)")
    g.add_argument("--camera-pose-direction", default="board-in-camera",
                   choices=("board-in-camera", "camera-in-board"),
                   help="what the camera rows are: T_cam_board (default) or T_board_cam")
    r = g.add_mutually_exclusive_group()
    r.add_argument("--robot-poses", type=Path, default=None, metavar="flange.csv",
                   help="flange poses in the base frame from the controller")
    r.add_argument("--joints", type=Path, default=None, metavar="joints.csv",
                   help="joint values per pose; the flange poses from --robot (--base, --tip)")
    add_robot_options(g, required=False)
    g.add_argument("--camera-sigma", nargs=2, type=positive_float, default=None,
                   metavar=("MM", "MRAD"), help="1-sigma of every camera pose when the file "
                   "gives none (default 0.1 mm, 0.5 mrad)")
    g.add_argument("--robot-sigma", nargs=2, type=positive_float, default=None,
                   metavar=("MM", "MRAD"), help="1-sigma of every flange pose when the file "
                   "gives none (default 0.1 mm, 0.2 mrad; a nominal URDF is often mm off)")
    g.add_argument("--pose-table", type=Path, default=None, metavar="points.csv",
                   help="with --joints: also write the camera poses as pose rows in a measuring "
                   "frame (docs/points.md), for 'calibrate --points points.csv --robot ... "
                   "--geometry full': the robot's kinematic errors with the board and the camera")


def _pair(cam, rob):
    """Indices of the poses on both sides (camera order) and the unpaired ids."""
    ri = {pid: i for i, pid in enumerate(rob.ids)}
    both = [(i, ri[pid]) for i, pid in enumerate(cam.ids) if pid in ri]
    unpaired = {"camera_only": [p for p in cam.ids if p not in ri],
                "robot_only": [p for p in rob.ids if p not in set(cam.ids)]}
    return both, unpaired


def _everyday_inputs(args):
    """(camera rows, robot rows) of the arguments."""
    from calib.utils.errors import InputError
    from elastocal.commands.inputs import robot_from_args
    from handeye.everyday_io import (
        DEFAULT_CAMERA_SIGMA,
        DEFAULT_ROBOT_SIGMA,
        read_camera_poses,
        read_joint_poses,
        read_robot_poses,
    )

    if args.dataset is not None or args.poses_cam is not None:
        raise InputError(f"--dataset / --poses-cam belong to the tracker set-up, not --setup "
                         f"{args.setup} (give --camera-poses)")
    if args.camera_poses is None and args.camera_images is None:
        raise InputError(f"--setup {args.setup} needs --camera-poses or --camera-images")
    if (args.camera_images is None) != (args.camera is None and args.board is None):
        raise InputError("--camera-images goes with --camera and --board (and they with it)")
    if args.robot_poses is None and args.joints is None:
        raise InputError(f"--setup {args.setup} needs --robot-poses or --joints with --robot")
    if args.joints is not None and args.robot is None:
        raise InputError("--joints needs --robot (robot.toml or arm.urdf with --base/--tip)")
    if args.robot is not None and args.joints is None:
        raise InputError("--robot is used with --joints only (--robot-poses are flange poses)")
    if args.pose_table is not None and args.joints is None:
        raise InputError("--pose-table needs --joints with --robot (the rows hold joint values)")
    if args.camera_images is not None:
        if args.camera is None or args.board is None:
            raise InputError("--camera-images needs both --camera and --board")
        cam = _board_poses_from_images(args.camera_images, args.camera, args.board,
                                       args.corner_floor_px)
    else:
        cam = read_camera_poses(args.camera_poses, args.camera_pose_direction,
                                tuple(args.camera_sigma or DEFAULT_CAMERA_SIGMA))
    rsig = tuple(args.robot_sigma or DEFAULT_ROBOT_SIGMA)
    if args.joints is not None:
        robot = robot_from_args(args)
        rob, q = read_joint_poses(args.joints, robot, rsig)
        return cam, rob, (robot, q)
    return cam, read_robot_poses(args.robot_poses, rsig), None


def _board_poses_from_images(folder, camera_file, board_file, floor_px):
    """PoseRows of the board in every image of ``folder`` (vision.board_poses); images
    without the board are named in a warning and left out."""
    from handeye.everyday_io import camera_rows
    from vision.board_poses import board_poses_from_images

    ids, T, cov, missed = board_poses_from_images(folder, camera_file, board_file, floor_px)
    if missed:
        print(f"warning: no board found in {len(missed)} image(s), left out: "
              + ", ".join(missed)[:110], file=sys.stderr)
    return camera_rows(ids, T, cov,
                       f"from the images' corner residuals (floor {floor_px:g} px; the "
                       "intrinsics' own uncertainty is not included)", folder)


def cmd_everyday(args) -> int:
    """``elastocal handeye --setup eye-in-hand|eye-to-hand``: solve, write the JSON, print
    the summary; nothing is written when the result cannot be trusted (unless --force)."""
    import json

    from calib.utils.errors import InputError
    from calib.utils.extras import require
    from calib.utils.fileio import atomic_write_text
    from calib.utils.outputs import check_distinct, check_output_file
    from handeye.everyday import solve_everyday

    require("cv2", what=f"elastocal handeye --setup {args.setup} (the OpenCV starts)")
    inputs = (args.camera_poses, args.camera_images, args.camera, args.board, args.robot_poses,
              args.joints, args.robot)
    check_output_file(args.out, inputs, option="--out")
    if args.pose_table is not None:
        check_output_file(args.pose_table, inputs, option="--pose-table")
        check_distinct({"--out": args.out, "--pose-table": args.pose_table})
    cam, rob, joints = _everyday_inputs(args)
    both, unpaired = _pair(cam, rob)
    if len(both) < 4:
        raise InputError(f"only {len(both)} pose ids are in both {cam.path} and {rob.path} "
                         "(need at least 4; the rows are paired by the 'pose' column)")
    ic, ir = (list(v) for v in zip(*both))
    noise = {"camera": f"{cam.sigma_source}, along the camera axes",
             "robot": f"{rob.sigma_source}, along the flange axes",
             "camera_file": cam.path, "robot_file": rob.path,
             "robot_from": "joints + robot" if args.joints is not None else "flange poses"}
    res = solve_everyday(args.setup, [cam.ids[i] for i in ic], rob.T[ir], rob.cov[ir],
                         cam.T[ic], cam.cov[ic], noise=noise, unpaired=unpaired)
    say(args, res.summary())
    for side, ids in unpaired.items():
        if ids:
            print(f"warning: {len(ids)} pose id(s) {side.replace('_', ' ')} left out: "
                  + ", ".join(ids)[:100], file=sys.stderr)
    if not res.trusted and not args.force:
        raise InputError("the result cannot be trusted: " + "; ".join(res.untrusted_reasons)
                         + f" -- nothing written (--force writes {args.out} marked untrusted)")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(res.to_json(), indent=1) + "\n")
    print_unless_quiet(args, f"wrote {args.out}")
    if args.pose_table is not None:
        _write_pose_table(args, joints, [cam.ids[i] for i in ic], joints[1][ir], cam.T[ic], cam.cov[ic])
    if not res.trusted:
        print(f"warning: {args.out} was written with --force although: "
              + "; ".join(res.untrusted_reasons), file=sys.stderr)
    return 0


def _write_pose_table(args, joints, ids, q_rad, T_cam_board, cov_camera) -> None:
    """``--pose-table``: the paired camera poses as measuring-frame pose rows."""
    from calib.tables.pointtable import write_point_table
    from handeye.pose_rows import measuring_frame_rows

    robot = joints[0]
    source = str(args.camera_poses or args.camera_images)
    table = measuring_frame_rows(args.setup, ids, q_rad, T_cam_board, cov_camera, source=source)
    args.pose_table.parent.mkdir(parents=True, exist_ok=True)
    write_point_table(args.pose_table, table, robot)
    tool, frame = ("camera", "board") if args.setup == "eye-in-hand" else ("board", "camera")
    print_unless_quiet(args, f"wrote {args.pose_table}: {table.n} pose rows of the {tool} in the "
                             f"{frame} frame\n  calibrate --points it --robot the same robot --geometry "
                             "offsets|full estimates the robot's kinematic errors with both frames (6D each)")
