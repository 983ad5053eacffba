"""Subcommands of the model lab: diagnose, lab."""

from __future__ import annotations

import argparse
from pathlib import Path

from calib.geometry_levels import GEOMETRY_LEVELS
from elastocal.commands.argtypes import nonnegative_int, positive_int
from elastocal.commands.calibrate import (
    add_robust_options,
    add_sigma_options,
    add_unconverged_option,
    check_converged,
    print_unless_quiet,
)
from elastocal.commands.inputs import add_measurement_options, add_robot_options

#: console lines of the lab commands are at most this long (machine specs go to the JSON files)
MAX_LINE = 160


def _say(args, text: str) -> None:
    """Print ``text`` (unless --quiet) with every line wrapped at :data:`MAX_LINE` characters
    (continuations indented by two spaces more than the line; words are not broken)."""
    import textwrap

    out = []
    for line in str(text).splitlines() or [""]:
        if len(line) <= MAX_LINE:
            out.append(line)
            continue
        indent = " " * (len(line) - len(line.lstrip()))
        out += textwrap.wrap(line, MAX_LINE, subsequent_indent=indent + "  ", break_long_words=False,
                             break_on_hyphens=False)
    print_unless_quiet(args, "\n".join(out))


def _common(p: argparse.ArgumentParser) -> None:
    add_sigma_options(p, known=True)
    p.add_argument("--camera", type=Path, default=None, metavar="T_c_0.json",
                   help="JSON file with the camera pose T_c_0 (4x4, mm), for camera-scale "
                        "(default: the camera axis is estimated from the residuals)")
    p.add_argument("--effects-tried", default=None, metavar="NAMES",
                   help="comma-separated effect names to try (default: the whole library and "
                        "registered plugins)")
    p.add_argument("--fdr", type=float, default=0.01, metavar="Q",
                   help="false-discovery rate over all candidates (default 0.01)")
    p.add_argument("--folds", type=int, default=5, metavar="K", help="cross-validation folds (default 5)")
    add_robust_options(p)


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
    _common(p)
    p.set_defaults(func=cmd_diagnose)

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
    _common(p)
    add_unconverged_option(p)
    p.set_defaults(func=cmd_lab)


def _camera(path):
    if path is None:
        return None
    import numpy as np

    from calib.utils.errors import InputError
    from calib.utils.fileio import read_json

    d = read_json(path, "camera pose file")
    T = d.get("T_c_0") if isinstance(d, dict) else d
    try:
        T = np.asarray(T, dtype=float)
    except (TypeError, ValueError):
        T = None
    if T is None or T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError("expected a 4x4 matrix (or {\"T_c_0\": [[...], ...]})", path=path)
    return T


def _options(args) -> dict:
    from calib.utils.errors import InputError

    if not 0 < args.fdr < 1:
        raise InputError(f"--fdr must be in (0, 1), got {args.fdr}")
    if args.folds < 2:
        raise InputError(f"--folds must be at least 2, got {args.folds}")
    opts = {"fdr": args.fdr, "n_folds": args.folds, "loss": args.loss,
            "outlier_threshold": args.outlier_threshold}
    if args.effects_tried:
        opts["effects"] = [s.strip() for s in args.effects_tried.split(",") if s.strip()]
    return opts


def cmd_diagnose(args) -> int:
    from calib.calibration import Calibration
    from calib.lab.diagnose import diagnose
    from calib.lab.diagnose.views import write_report
    from calib.utils.errors import InputError
    from calib.utils.fileio import atomic_write_json
    from calib.utils.outputs import check_output_file, prepare_output_dir
    from elastocal.commands.inputs import read_measurements

    opts = _options(args)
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
                 camera_T_c_0=_camera(args.camera), **opts)
    _say(args, d.table())
    if args.json is not None:
        atomic_write_json(args.json, d.to_json_dict())
        _say(args, f"wrote {args.json}")
    if args.report is not None:
        write_report(d, args.report)
        _say(args, f"wrote the residual views to {args.report}/")
    _say(args, f"({d.timings['total_s']:.1f} s)")
    return 0


def cmd_lab(args) -> int:
    from calib.lab.loop import run_lab
    from calib.utils.outputs import prepare_output_dir
    from elastocal.commands.calibrate import warn_few_configurations
    from elastocal.commands.inputs import read_measurements, robot_from_args, uses_urdf_tables

    opts = _options(args)
    prepare_output_dir(args.out, "lab", inputs=(args.robot, args.poses, args.points, args.validate,
                                                args.camera))
    robot = robot_from_args(args)
    poses = read_measurements(robot, poses=args.poses, points=args.points,
                              point_ids=args.point_ids)
    validation = None
    if args.validate is not None:
        kind = {"points": args.validate} if args.points else {"poses": args.validate}
        validation = read_measurements(robot, point_ids=args.point_ids, **kind)
    real = bool(args.points) or uses_urdf_tables(robot)
    selection = args.selection if args.selection != "auto" else ("cv" if real else "diagnose")
    # with --validate or --selection cv the level is chosen unless --geometry fixes it
    chosen = validation is not None or selection == "cv"
    geometry = args.geometry or ("full" if real and not chosen else None)
    chebyshev = args.chebyshev if args.chebyshev is not None else not real
    lab = run_lab(robot, poses, effects=args.effects, order=args.order, max_steps=args.max_steps,
                  method=args.method, sigma_pos_mm=args.sigma_pos_mm, sigma_rot_rad=args.sigma_rot_rad,
                  camera_T_c_0=_camera(args.camera), progress=not args.quiet, diagnose_options=opts,
                  geometry=geometry, chebyshev=chebyshev, validation=validation,
                  choose_on_validation=validation is not None, selection=selection,
                  cv_repeats=args.repeats, seed=args.seed)
    warn_few_configurations(poses.n_configurations, lab.steps[0].n_params,
                            poses.observed.sum() / poses.n_configurations)
    lab.save(args.out)
    if lab.selection is not None:
        for line in lab.selection.lines():
            _say(args, line)
        _say(args, f"chosen on {args.validate}: {lab.selection.spec} (its error there "
                           "is optimistic: that session chose)")
    if lab.cv_selection is not None:
        for line in lab.cv_selection.lines():
            _say(args, line)
        top = list(lab.cv_selection.effect_frequencies().items())[:6]
        freq = ", ".join(f"{k} {100 * v:.0f} %" for k, v in top)
        _say(args, f"best change per fold (share of {lab.cv_selection.repeats} x "
                           f"{lab.cv_selection.n_folds} folds): {freq}"[:160])
    for s in lab.steps:
        floor = "noise floor" if s.noise_source not in (None, "residual") else "residual-based floor"
        val = "" if s.validation_rms_mm is None else f", validation {s.validation_rms_mm:.4f} mm"
        _say(args, f"step {s.index}: {s.label:<46.46s} held-out {s.heldout_rms_mm:.4f} mm "
                           f"({floor} {s.noise_floor_mm:.4f} mm, {s.n_params} parameters{val})")
    _say(args, f"stopped: {lab.stop_reason}")
    _say(args, lab.steps[-1].verdict)
    _say(args, f"wrote {args.out}/model.json, lab.json, lab.md, error_fall.png")
    _say(args, f"replay the model: calibrate --effects-from {args.out}/lab.json")
    check_converged(args, lab.final, f"{args.out}/model.json holds it with \"converged\": false")
    return 0
