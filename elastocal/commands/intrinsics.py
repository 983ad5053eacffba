"""``elastocal intrinsics``: calibrate a camera (K, distortion, uncertainty) from images of a board.

The command only parses arguments and calls the public API; heavy modules are imported
inside the functions, so that ``elastocal --help`` starts fast.
"""

from __future__ import annotations

import argparse
import sys


def register(sub) -> None:
    p = sub.add_parser(
        "intrinsics",
        help="calibrate a camera (K, distortion, uncertainty) from images of a board",
        description="Detect a ChArUco board or chessboard in every image of a folder (any "
        "names and order; 8/16-bit grey or colour), refine its corners with an unbiased "
        "X-corner fit, calibrate (OpenCV start, bundle with covariance, outlier frames "
        "dropped) and write camera.json with per-parameter standard deviations, the "
        "reprojection RMS and the projection uncertainty (docs/vision.md, Intrinsics).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--images", required=True, help="folder of board images")
    p.add_argument("--board", required=True, help="board.json (ChArUco or chessboard)")
    p.add_argument("--out", required=True, help="camera.json to write")
    p.add_argument("--model", default="brown",
                   choices=["pinhole", "brown", "rational", "rational+thin-prism"],
                   help="distortion model")
    p.add_argument("--plot", help="PNG of the uncertainty map and per-frame RMS to write")
    p.set_defaults(func=run_intrinsics)


def run_intrinsics(args) -> int:
    from calib.utils.extras import require

    require("cv2")
    from vision.intrinsics import calibrate_intrinsics

    res = calibrate_intrinsics(args.images, args.board, model=args.model)
    res.save(args.out)
    if args.plot:
        res.plot(args.plot)
    if not args.quiet:
        s = res.uncertainty_summary()
        used = sum(f.status == "used" for f in res.frames)
        print(f"wrote {args.out}: {res.model}, {used} of {len(res.frames)} frames, "
              f"reprojection RMS {res.reprojection_rms_px:.4f} px (cornerSubPix corners: "
              f"{res.refinement['subpix_reprojection_rms_px']:.4f} px), projection 1-sigma "
              f"max {s['max_px']:.4f} px", file=sys.stderr)
        for n in res.notes:
            print(f"note: {n}", file=sys.stderr)
    return 0
