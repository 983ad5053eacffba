"""``elastocal vision``: detect the markers in every image folder and write their camera-frame poses.

The command only parses arguments and calls the public API; heavy modules are imported
inside the functions, so that ``elastocal --help`` starts fast.
"""

from __future__ import annotations

import argparse
import sys

from elastocal.commands.argtypes import positive_float, positive_int


def register(sub) -> None:
    p = sub.add_parser(
        "vision",
        help="detect the markers in every image folder and write their camera-frame poses",
        description="Detect marker-1/marker-2 in every frame of every configuration folder "
        "(coarse ArUco detection on a reduced image, unbiased edge-based corners at full "
        "resolution), average the frames of each configuration and write one row per "
        "configuration and marker (docs/DATASET.md, poses_cam.csv). Bad frames and folders "
        "are reported by name and skipped; the run goes on with what is valid.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    src = p.add_argument_group("input (a dataset folder, or the three parts)")
    src.add_argument("--dataset", help="dataset folder (camera.json, markers.json, configs.csv, "
                     "images/)")
    src.add_argument("--images", help="folder with one sub-folder of frames per configuration")
    src.add_argument("--camera", help="camera.json (with --images)")
    src.add_argument("--markers", help="markers.json (with --images; default: the default "
                     "50 mm 4x4 ArUco markers 1 and 2)")
    src.add_argument("--configs", help="configurations table to check the folders against "
                     "(with --images; default: every sub-folder)")
    p.add_argument("--out", required=True, help="poses_cam.csv to write")
    p.add_argument("--workers", type=positive_int, default=2,
                   help="parallel processes (configurations)")
    p.add_argument("--refine", default="edges", choices=["edges", "subpix", "apriltag", "none"],
                   help="corner refinement (edges: unbiased; subpix: plain cv2.aruco, biased)")
    p.add_argument("--downscale", type=positive_int, default=None,
                   help="reduction of the coarse detection pass (default: automatic)")
    p.add_argument("--column-step", type=positive_int, default=1,
                   help="use every n-th pixel line along the edges (1: all, vision.detect's "
                   "DetectorSettings default; 2 is faster and noisier)")
    p.add_argument("--fallback", default="apriltag", choices=["apriltag", "none"],
                   help="markers whose edge corners fail the self-consistency gate: corrected "
                   "CORNER_REFINE_APRILTAG corners, or dropped")
    p.add_argument("--expected-blur-px", type=positive_float, default=None,
                   help="the lens's blur sigma for the gate (default: the frame's median "
                   "edge blur)")
    p.add_argument("--allow-colour", action="store_true",
                   help="convert colour frames to grey (default: a colour frame is flagged "
                   "'colour-image' and skipped; grey frames stored as RGB are always fine)")
    p.add_argument("--strict", action="store_true",
                   help="exit with status 1 when anything was skipped or flagged")
    p.set_defaults(func=run)


def run(args) -> int:
    from calib.utils.errors import InputError
    from calib.utils.extras import require
    from calib.utils.outputs import check_output_file, dataset_parts
    from vision.camera import Camera
    from vision.detect import DetectorSettings
    from vision.folder import process_dataset, process_images
    from vision.markers import MarkerSet, default_markers

    require("cv2")

    settings = DetectorSettings(downscale=args.downscale, refine=args.refine,
                                column_step=args.column_step, fallback=args.fallback,
                                expected_blur_px=args.expected_blur_px,
                                allow_colour=args.allow_colour)
    inputs = (dataset_parts(args.dataset) if args.dataset
              else (args.images, args.camera, args.markers, args.configs))
    check_output_file(args.out, inputs)
    progress = not args.quiet and sys.stderr.isatty()
    if args.dataset:
        if args.images or args.camera:
            raise InputError("give either --dataset or --images with --camera, not both")
        res = process_dataset(args.dataset, settings, args.workers, progress)
    else:
        if not (args.images and args.camera):
            raise InputError("give --dataset DIR, or --images DIR with --camera FILE")
        cam = Camera.load(args.camera)
        mk = MarkerSet.load(args.markers) if args.markers else default_markers()
        configs = None
        if args.configs:
            from calib.tables.posetable import read_pose_table

            configs = read_pose_table(args.configs, require_poses=False).config
        res = process_images(args.images, cam, mk, configs, settings, args.workers, progress)
    res.write(args.out)
    summary = res.summary()
    n_rows = len(res.rows())
    print(f"wrote {args.out}: {n_rows} rows", file=sys.stderr)
    if not args.quiet or res.all_issues():
        print(summary, file=sys.stderr)
    if args.strict and (res.all_issues() or res.unusable()):
        return 1
    return 0
