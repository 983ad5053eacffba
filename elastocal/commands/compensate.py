"""``elastocal compensate``: compensated joint commands for target poses.

The command only parses arguments and calls the public API; heavy modules are imported
inside the functions, so that ``elastocal --help`` starts fast.
"""

from __future__ import annotations

import sys
from pathlib import Path

from elastocal.commands.argtypes import nonnegative_float
from elastocal.commands.options import print_unless_quiet


def register(sub) -> None:
    p = sub.add_parser(
        "compensate", help="compensated joint commands for target poses",
        description="Turn target poses (a pose table; its q columns are the nominal commands, "
        "used as seeds) into compensated joint commands with the identified model. Writes a "
        "configurations table and a per-row status table beside it. Targets that cannot be "
        "reached inside the joint limits are an error naming the rows (unless "
        "--allow-unreachable, which writes them flagged in the status table).")
    p.add_argument("--model", type=Path, default=None, help="model.json from calibrate")
    p.add_argument("--multiload", type=Path, default=None,
                   help="multi-load model (from 'elastocal multiload') instead of --model")
    p.add_argument("--targets", required=True, type=Path, help="target pose table (CSV)")
    p.add_argument("--out", required=True, type=Path, help="commands table to write (CSV)")
    p.add_argument("--status", type=Path, default=None,
                   help="per-row status table (default: OUT with _status before .csv)")
    p.add_argument("--load-kg", type=nonnegative_float, default=None,
                   help="tool mass for every row (default: the targets' load_kg column)")
    p.add_argument("--method", default="classified", choices=("classified", "full"),
                   help="classified (paper Step 6) or full (IK of the complete model)")
    p.add_argument("--outside", default="error", choices=("error", "clamp", "extrapolate"),
                   help="multi-load: loads outside the measured range (default error)")
    p.add_argument("--nominal-ik", action="store_true",
                   help="the q columns are rough guesses: solve the nominal robot's IK from "
                   "them first and start from that")
    p.add_argument("--allow-unreachable", action="store_true",
                   help="write the output even if some targets fail (flagged in the status)")
    p.set_defaults(func=cmd_compensate)


def _status_path(out: Path) -> Path:
    return out.with_name(out.stem + "_status" + (out.suffix or ".csv"))


def cmd_compensate(args) -> int:

    from calib.calibration import Calibration
    from calib.design.compensation import compensate
    from calib.design.multiload import MultiLoadCalibration
    from calib.tables.posetable import read_pose_table
    from calib.utils.errors import InputError
    from calib.utils.fileio import atomic_write_text
    from calib.utils.outputs import check_distinct, check_output_file

    if (args.model is None) == (args.multiload is None):
        raise InputError("give exactly one of --model and --multiload")
    status_path = args.status or _status_path(args.out)
    inputs = (args.model, args.multiload, args.targets)
    check_output_file(args.out, inputs)
    check_output_file(status_path, inputs, option="--status")
    check_distinct({"--out": args.out, "--status": status_path})
    source = (Calibration.load(args.model) if args.model is not None
              else MultiLoadCalibration.load(args.multiload))
    robot = source.model.robot
    targets = read_pose_table(args.targets, k=robot.k, require_poses=True)
    res = compensate(source, targets, method=args.method, load_kg=args.load_kg,
                     outside=args.outside, nominal_ik=args.nominal_ik)
    bad = res.failed_rows()
    if bad.size and not args.allow_unreachable:
        r = int(bad[0])
        more = f"; also rows {', '.join(str(int(b) + 1) for b in bad[1:6])}" if bad.size > 1 else ""
        more += " ..." if bad.size > 6 else ""
        raise InputError(
            f"target '{targets.config[r]}' cannot be reached: {res.status[r]} (model error "
            f"{res.model_pos_err_mm[r]:.3g} mm){more}; {bad.size} of {targets.n} targets failed "
            "(--allow-unreachable writes them flagged)",
            path=args.targets, row=r + 1)
    from calib.tables.posetable import write_pose_table

    write_pose_table(args.out, res.commands_table(targets))
    atomic_write_text(status_path, res.status_csv_text(targets))
    print_unless_quiet(args, f"{res.summary()}\nwrote {args.out} and {status_path}")
    if bad.size:
        print(f"warning: {bad.size} targets failed (rows "
              f"{', '.join(str(int(b) + 1) for b in bad[:10])}); see {status_path}",
              file=sys.stderr)
    return 0
