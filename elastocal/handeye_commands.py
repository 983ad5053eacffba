"""``elastocal handeye`` and ``elastocal poses``.

They live in the app package because they chain two libraries: without ``--poses-cam``
they run vision on the dataset's images first, and they load the marker definitions
(vision's ``markers.json``) that the hand-eye library checks the tracker targets and
camera rows against."""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from pathlib import Path

from elastocal.commands.argtypes import nonnegative_float, positive_float
from elastocal.commands.calibrate import print_unless_quiet

log = logging.getLogger(__name__)


def _common(p) -> None:
    p.add_argument("--dataset", required=True, type=Path, help="dataset folder (docs/DATASET.md)")
    p.add_argument("--poses-cam", type=Path, default=None,
                   help="camera marker poses (elastocal vision); default: process the images")
    p.add_argument("--force", action="store_true",
                   help="write the result even when a check says it cannot be trusted")
    p.add_argument("--vision-floor-mm", type=nonnegative_float, default=0.005,
                   help="1-sigma floor added to every camera pose's position spread (bias)")
    p.add_argument("--vision-floor-rad", type=nonnegative_float, default=1e-5,
                   help="1-sigma floor added to every camera pose's rotation spread")


def register(sub) -> None:
    p = sub.add_parser(
        "handeye", help="camera-to-base and marker-on-flange transforms from tracker data",
        description="Fit the tracker touches (docs/TRACKER.md), find the joint axes, F_K and "
        "T_K_m1, and T_c_0 by the dual-target transfer, directly from marker-2 and combined; "
        "compare with the classic AX=XB / AX=ZB solvers. Writes a JSON file and prints a "
        "summary. Nothing is written when a transform cannot be trusted (unless --force).")
    _common(p)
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
    p.set_defaults(func=cmd_handeye)

    p = sub.add_parser(
        "poses", help="camera poses to the base-frame pose table",
        description="T_0_K = inv(T_c_0) T_c_m1 inv(T_K_m1) per configuration, with "
        "sigma_pos_mm / sigma_rot_rad from the vision spread and the hand-eye uncertainty; "
        "writes the pose table that 'elastocal calibrate' reads.")
    _common(p)
    p.add_argument("--handeye", type=Path, default=None,
                   help="handeye.json (default: compute it from the dataset)")
    p.add_argument("--configs", type=Path, default=None,
                   help="configurations table (default: the dataset's configs.csv)")
    p.add_argument("--out", required=True, type=Path, help="output pose table (CSV)")
    p.add_argument("--no-sigma", action="store_true",
                   help="leave the sigma_pos_mm / sigma_rot_rad columns out")
    p.set_defaults(func=cmd_poses)


@contextlib.contextmanager
def _camera_poses(args, out: Path):
    """Yield the poses_cam path: --poses-cam, or the images processed by vision into a
    temporary file next to ``out`` (renamed to poses_cam.csv there on success)."""
    from calib.utils.errors import InputError
    from calib.utils.extras import require

    if args.poses_cam is not None:
        yield args.poses_cam
        return
    if not (args.dataset / "images").is_dir():
        raise InputError("no --poses-cam given and the dataset has no images/ folder",
                         path=args.dataset)
    require("cv2", what="processing the images (no --poses-cam given)")
    from vision.folder import process_dataset

    log.info("no --poses-cam: processing the images of %s (elastocal vision)", args.dataset)
    res = process_dataset(args.dataset, progress=not getattr(args, "quiet", False))
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.poses_cam.csv.tmp"
    res.write(tmp)
    try:
        yield tmp
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    final = out.parent / "poses_cam.csv"
    os.replace(tmp, final)
    log.info("camera poses written to %s", final)


def _check_outputs(args, *extra_inputs, plot=None) -> None:
    """Refuse outputs that are inputs (the dataset's parts, --poses-cam, ...) or the same
    file twice, before any work (calib.utils.outputs)."""
    from calib.utils.outputs import check_distinct, check_output_file, dataset_parts

    inputs = (*dataset_parts(args.dataset), args.poses_cam, *extra_inputs)
    outputs = {"--out": args.out, "--plot": plot}
    if args.poses_cam is None:  # the processed images go to poses_cam.csv beside --out
        outputs["poses_cam.csv beside --out"] = args.out.parent / "poses_cam.csv"
    for option, path in outputs.items():
        if path is not None:
            check_output_file(path, inputs, option=option)
    check_distinct(outputs)


def _options(args, **kw):
    from handeye.chain import HandEyeOptions

    return HandEyeOptions(force=args.force, vision_floor_mm=args.vision_floor_mm,
                          vision_floor_rad=args.vision_floor_rad, **kw)


def _markers(files):
    """The dataset's marker definitions (``vision.MarkerSet``), or None without
    markers.json (then the tracker file must give every plate size)."""
    from vision.markers import MarkerSet

    return MarkerSet.load(files.markers) if files.markers.is_file() else None


def cmd_handeye(args) -> int:
    from calib.utils.extras import require
    from handeye.chain import compute_handeye, dataset_files

    if not args.no_classic:
        require("cv2", what="elastocal handeye without --no-classic")
    _check_outputs(args, plot=args.plot)
    opts = _options(args, method=args.method, axis_points=args.axis_points,
                    min_arc_deg=args.min_arc_deg, classic=not args.no_classic)
    with _camera_poses(args, args.out) as pc:
        res = compute_handeye(args.dataset, pc, opts, markers=_markers(dataset_files(args.dataset)))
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


def cmd_poses(args) -> int:
    from calib.robot.nominal import load_robot
    from calib.tables.posetable import read_pose_table, write_pose_table
    from calib.utils.errors import InputError
    from handeye.chain import compute_handeye, dataset_files
    from handeye.posechain import pose_table
    from handeye.poses_cam import read_poses_cam
    from handeye.result import load_handeye

    _check_outputs(args, args.handeye, args.configs)
    f = dataset_files(args.dataset)
    robot = load_robot(f.robot)
    markers = _markers(f)
    configs = read_pose_table(args.configs or f.configs, k=robot.k, require_poses=False)
    with _camera_poses(args, args.out) as pc:
        poses_cam = read_poses_cam(pc, markers)
        if args.handeye is not None:
            he = load_handeye(args.handeye)
            if not he.trusted and not args.force:
                raise InputError("was written with --force and is marked not trusted; pass "
                                 "--force to use it anyway", path=args.handeye)
        else:
            res = compute_handeye(args.dataset, poses_cam, _options(args, classic=False),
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
