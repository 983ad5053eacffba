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
)


def register(sub) -> None:
    p = sub.add_parser(
        "handeye", help="camera-to-base and marker-on-flange transforms from tracker data",
        description="Fit the tracker touches (docs/TRACKER.md), find the joint axes, F_K and "
        "T_K_m1, and T_c_0 by the dual-target transfer, directly from marker-2 and combined; "
        "compare with the classic AX=XB / AX=ZB solvers. Writes a JSON file and prints a "
        "summary. Nothing is written when a transform cannot be trusted (unless --force).")
    add_handeye_options(p)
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


def cmd_handeye(args) -> int:
    from calib.utils.extras import require
    from handeye.chain import compute_handeye, dataset_files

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
