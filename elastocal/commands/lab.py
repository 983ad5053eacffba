"""``elastocal lab``: identify, diagnose, add the best effect, repeat.

The command only parses arguments and calls the public API; heavy modules are imported
inside the functions, so that ``elastocal --help`` starts fast.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from calib.geometry_levels import GEOMETRY_LEVELS
from elastocal.commands.argtypes import nonnegative_int
from elastocal.commands.inputs import add_measurement_options, add_robot_options
from elastocal.commands.options import (
    add_lab_options,
    add_unconverged_option,
    check_converged,
    lab_camera,
    lab_options,
    print_unless_quiet,
    warn_few_configurations,
)


def register(sub) -> None:
    p = sub.add_parser(
        "lab", help="identify, diagnose, add the best effect, repeat",
        description="Run the model lab loop while a candidate helps and the held-out error is "
        "above an independent noise floor (sigma columns, --sigma-*, repeated configurations); "
        "writes OUT/model.json, OUT/lab.json, OUT/lab.md and the "
        "error-fall chart OUT/error_fall.png.")
    add_robot_options(p)
    add_measurement_options(p)
    p.add_argument("--out", required=True, type=Path, metavar="DIR", help="output folder")
    p.add_argument("--geometry", choices=GEOMETRY_LEVELS, default=None,
                   help="rigid geometry of the starting model (see calibrate --geometry; "
                   "default: full for URDF robots and point tables, chosen on the other "
                   "session with --validate)")
    p.add_argument("--chebyshev", action=argparse.BooleanOptionalAction, default=None,
                   help="start with (--chebyshev) or without (--no-chebyshev) the Chebyshev "
                   "joint-angle term (default: with it, except for URDF robots and point "
                   "tables, whose few configurations the geometry needs)")
    p.add_argument("--validate", type=Path, default=None, metavar="OTHER.csv",
                   help="a table of another session (same kind as --poses/--points, no "
                   "re-registration): the geometry level and the added effects are chosen by "
                   "its error (every model is fitted on the training table only), then the "
                   "chosen model is diagnosed once")
    p.add_argument("--effects", default=None, metavar="SPEC[,SPEC...]",
                   help="starting extra effects (specs, comma-separated)")
    p.add_argument("--order", type=nonnegative_int, default=2, help="Chebyshev order (paper: 2)")
    p.add_argument("--method", default="default", help="identification method of every step")
    p.add_argument("--max-steps", type=nonnegative_int, default=6,
                   help="at most this many effects are added")
    add_lab_options(p)
    add_unconverged_option(p)
    p.set_defaults(func=cmd_lab)


def cmd_lab(args) -> int:
    from calib.geometry_levels import default_chebyshev, default_geometry
    from calib.lab.loop import run_lab
    from calib.tables.robot_tables import is_real_robot_set, read_measurements
    from calib.utils.outputs import prepare_output_dir
    from elastocal.commands.inputs import robot_from_args

    opts = lab_options(args)
    prepare_output_dir(args.out, "lab", inputs=(args.robot, args.poses, args.points, args.validate,
                                                args.camera))
    robot = robot_from_args(args)
    poses = read_measurements(robot, poses=args.poses, points=args.points,
                              point_ids=args.point_ids)
    validation = None
    if args.validate is not None:
        kind = {"points": args.validate} if args.points else {"poses": args.validate}
        validation = read_measurements(robot, point_ids=args.point_ids, **kind)
    real = is_real_robot_set(robot, poses)
    # with --validate the level is chosen on the other session unless --geometry fixes it
    geometry = args.geometry or default_geometry(real, validation=validation is not None)
    chebyshev = args.chebyshev if args.chebyshev is not None else default_chebyshev(real)
    lab = run_lab(robot, poses, effects=args.effects, order=args.order, max_steps=args.max_steps,
                  method=args.method, sigma_pos_mm=args.sigma_pos_mm, sigma_rot_rad=args.sigma_rot_rad,
                  camera_T_c_0=lab_camera(args.camera), progress=not args.quiet, diagnose_options=opts,
                  geometry=geometry, chebyshev=chebyshev, validation=validation,
                  choose_on_validation=validation is not None)
    warn_few_configurations(poses.n_configurations, lab.steps[0].n_params,
                            poses.observed.sum() / poses.n_configurations)
    lab.save(args.out)
    if lab.selection is not None:
        for line in lab.selection.lines():
            print_unless_quiet(args, line)
        print_unless_quiet(args, f"chosen on {args.validate}: {lab.selection.spec} (its error there "
                           "is optimistic: that session chose)")
    for s in lab.steps:
        floor = "noise floor" if s.noise_source not in (None, "residual") else "residual-based floor"
        val = "" if s.validation_rms_mm is None else f", validation {s.validation_rms_mm:.4f} mm"
        print_unless_quiet(args, f"step {s.index}: {s.label:<46.46s} held-out {s.heldout_rms_mm:.4f} mm "
                           f"({floor} {s.noise_floor_mm:.4f} mm, {s.n_params} parameters{val})")
    print_unless_quiet(args, f"stopped: {lab.stop_reason}")
    print_unless_quiet(args, lab.steps[-1].verdict)
    print_unless_quiet(args, f"wrote {args.out}/model.json, lab.json, lab.md, error_fall.png")
    check_converged(args, lab.final, f"{args.out}/model.json holds it with \"converged\": false")
    return 0
