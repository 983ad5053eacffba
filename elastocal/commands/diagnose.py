"""``elastocal diagnose``: find the physical effect the model misses.

The command only parses arguments and calls the public API; heavy modules are imported
inside the functions, so that ``elastocal --help`` starts fast.
"""

from __future__ import annotations

from pathlib import Path

from elastocal.commands.inputs import add_measurement_options
from elastocal.commands.options import (
    add_lab_options,
    lab_camera,
    lab_options,
    say,
)


def register(sub) -> None:
    p = sub.add_parser(
        "diagnose", help="find the physical effect the model misses",
        description="Compare a calibrated model with measurements: rank every effect of the "
        "library on every joint by held-out evidence, say which one explains the structure "
        "left in the residuals, or that what is left is noise.")
    p.add_argument("--model", required=True, type=Path, metavar="DIR/model.json",
                   help="model.json from calibrate")
    add_measurement_options(p)
    p.add_argument("--json", type=Path, default=None, metavar="OUT.json",
                   help="write noise_floor_mm, heldout_rms_mm and suggestions to this JSON file")
    p.add_argument("--report", type=Path, default=None, metavar="DIR",
                   help="folder for the residual plots (PNG), diagnosis.md and diagnosis.json")
    add_lab_options(p)
    p.set_defaults(func=cmd_diagnose)


def cmd_diagnose(args) -> int:
    from calib.calibration import Calibration
    from calib.lab.diagnose import diagnose
    from calib.lab.diagnose.views import write_report
    from calib.tables.robot_tables import read_measurements
    from calib.utils.errors import InputError
    from calib.utils.fileio import atomic_write_json
    from calib.utils.outputs import check_output_file, prepare_output_dir

    opts = lab_options(args)
    inputs = (args.model, args.poses, args.points, args.camera)
    if args.json is not None:
        check_output_file(args.json, inputs, option="--json")
    if args.report is not None:
        prepare_output_dir(args.report, "diagnose", inputs=inputs, option="--report")
        if args.json is not None and args.json.resolve().is_relative_to(args.report.resolve()):
            raise InputError("--json must not be inside the --report folder (the report "
                             "holds diagnosis.json already)", path=args.json)
    cal = Calibration.load(args.model)
    poses = read_measurements(cal.robot, poses=args.poses, points=args.points,
                              point_ids=args.point_ids)
    d = diagnose(cal, poses, sigma_pos_mm=args.sigma_pos_mm, sigma_rot_rad=args.sigma_rot_rad,
                 camera_T_c_0=lab_camera(args.camera), **opts)
    say(args, d.table())
    if args.json is not None:
        atomic_write_json(args.json, d.to_json_dict())
        say(args, f"wrote {args.json}")
    if args.report is not None:
        write_report(d, args.report)
        say(args, f"wrote the residual views to {args.report}/")
    say(args, f"({d.timings['total_s']:.1f} s)")
    return 0
