"""``elastocal intrinsics``: calibrate a camera (K, distortion, uncertainty) from images of a board.

The command only parses arguments and calls the public API; heavy modules are imported
inside the functions, so that ``elastocal --help`` starts fast.
"""

from __future__ import annotations

import argparse
import sys

from elastocal.commands.argtypes import positive_float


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
    f = p.add_argument_group("OpenCV's calibration flags")
    f.add_argument("--fix-aspect-ratio", nargs="?", const=1.0, type=positive_float, default=None,
                   metavar="FX/FY", help="hold fx / fy fixed (CALIB_FIX_ASPECT_RATIO; "
                   "without a value: 1)")
    f.add_argument("--fix-principal-point", nargs="?", const="centre", default=None,
                   metavar="CX,CY", help="hold the principal point fixed "
                   "(CALIB_FIX_PRINCIPAL_POINT; without a value: the image centre)")
    f.add_argument("--zero-tangent-dist", action="store_true",
                   help="p1 = p2 = 0 (CALIB_ZERO_TANGENT_DIST)")
    p.set_defaults(func=run_intrinsics)


def _principal_point(text):
    """``--fix-principal-point`` value: True (image centre) or (cx, cy) px."""
    from calib.utils.errors import InputError

    if text is None:
        return None
    if text == "centre":
        return True
    try:
        cx, cy = (float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"--fix-principal-point expects CX,CY in px, got {text!r}") from None
    return (cx, cy)


def run_intrinsics(args) -> int:
    from calib.utils.extras import require

    require("cv2")
    from vision.intrinsics import calibrate_intrinsics

    res = calibrate_intrinsics(args.images, args.board, model=args.model,
                               fix_aspect_ratio=args.fix_aspect_ratio,
                               fix_principal_point=_principal_point(args.fix_principal_point),
                               zero_tangent_dist=args.zero_tangent_dist)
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
