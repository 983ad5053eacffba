"""``elastocal lab``: identify, diagnose, add the best effect, repeat.

The command only parses arguments and calls the public API; heavy modules are imported
inside the functions, so that ``elastocal --help`` starts fast.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from calib.geometry_levels import GEOMETRY_LEVELS
from elastocal.commands.argtypes import nonnegative_int, positive_int
from elastocal.commands.inputs import add_measurement_options, add_robot_options
from elastocal.commands.options import (
    MAX_LINE,
    add_lab_options,
    add_unconverged_option,
    check_converged,
    lab_camera,
    lab_options,
    say,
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
                   "default: chosen, on the other session with --validate, else by repeated "
                   "cross-validation with --selection cv; full with --selection diagnose for "
                   "URDF robots and point tables)")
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
    p.add_argument("--selection", choices=("auto", "cv", "diagnose"), default="auto",
                   help="without --validate, how the model is chosen: cv (repeated grouped "
                   "cross-validation with the one-standard-error rule over the geometry levels "
                   "and the few-parameter physical effects; for small sets), diagnose (add the "
                   "diagnosis' best suggestion while it helps); default auto: cv for URDF robots "
                   "and point tables, else diagnose")
    p.add_argument("--repeats", type=positive_int, default=3,
                   help="repeats of the cross-validation of --selection cv (default 3)")
    p.add_argument("--seed", type=nonnegative_int, default=0,
                   help="seed of the cross-validation splits of --selection cv (default 0)")
    p.add_argument("--order", type=nonnegative_int, default=2, help="Chebyshev order (paper: 2)")
    p.add_argument("--method", default="default", help="identification method of every step")
    p.add_argument("--max-steps", type=nonnegative_int, default=6,
                   help="at most this many effects are added")
    add_lab_options(p)
    add_unconverged_option(p)
    p.set_defaults(func=cmd_lab)


def cmd_lab(args) -> int:
    from calib.geometry_levels import default_chebyshev, default_geometry, default_selection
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
    selection = args.selection if args.selection != "auto" else default_selection(real)
    # with --validate or --selection cv the level is chosen unless --geometry fixes it
    geometry = args.geometry or default_geometry(real, validation=validation is not None,
                                                 chosen=selection == "cv")
    chebyshev = args.chebyshev if args.chebyshev is not None else default_chebyshev(real)
    lab = run_lab(robot, poses, effects=args.effects, order=args.order, max_steps=args.max_steps,
                  method=args.method, sigma_pos_mm=args.sigma_pos_mm, sigma_rot_rad=args.sigma_rot_rad,
                  camera_T_c_0=lab_camera(args.camera), progress=not args.quiet, diagnose_options=opts,
                  geometry=geometry, chebyshev=chebyshev, validation=validation,
                  choose_on_validation=validation is not None, selection=selection,
                  cv_repeats=args.repeats, seed=args.seed)
    warn_few_configurations(poses.n_configurations, lab.steps[0].n_params,
                            poses.observed.sum() / poses.n_configurations)
    lab.save(args.out)
    _print_lab(args, lab)
    check_converged(args, lab.final, f"{args.out}/model.json holds it with \"converged\": false")
    return 0


def _print_lab(args, lab) -> None:
    """The console summary of a lab run: the choice, the steps, the stop, the verdict."""
    if lab.selection is not None:
        for line in lab.selection.lines():
            say(args, line)
        say(args, f"chosen on {args.validate}: {lab.selection.spec} (its error there "
                  "is optimistic: that session chose)")
    if lab.cv_selection is not None:
        for line in lab.cv_selection.lines():
            say(args, line)
        head = (f"best change per fold (share of {lab.cv_selection.repeats} x "
                f"{lab.cv_selection.n_folds} folds, all in lab.json): ")
        shown = []
        for k, v in list(lab.cv_selection.effect_frequencies().items())[:6]:
            if len(head) + len(", ".join(shown + [f"{k} {100 * v:.0f} %"])) > MAX_LINE:
                break  # whole entries only: the rest is in lab.json
            shown.append(f"{k} {100 * v:.0f} %")
        say(args, head + ", ".join(shown))
    for s in lab.steps:
        floor = "noise floor" if s.noise_source not in (None, "residual") else "residual-based floor"
        val = "" if s.validation_rms_mm is None else f", validation {s.validation_rms_mm:.4f} mm"
        tail = (f" held-out {s.heldout_rms_mm:.4f} mm ({floor} {s.noise_floor_mm:.4f} mm, "
                f"{s.n_params} parameters{val})")
        head = f"step {s.index}: "
        room = MAX_LINE - len(head) - len(tail)
        label = s.label if len(s.label) <= room else s.label[: room - 3] + "..."
        say(args, head + label + tail)
    say(args, f"stopped: {lab.stop_reason}")
    for line in lab.final.effect_sentences():  # what the model found, in physical units
        say(args, f"  {line}")
    say(args, lab.steps[-1].verdict)
    from calib.lab.pose_noise_check import finding_lines

    for line in finding_lines(lab.pose_noise):  # a measuring-side error no robot model removes
        say(args, line)
    say(args, f"wrote {args.out}/model.json, lab.json, lab.md, error_fall.png")
    say(args, f"replay the model: calibrate --effects-from {args.out}/lab.json")
