"""``elastocal calibrate``: identify the model from a pose or point table.

The command only parses arguments and calls the public API; heavy modules are imported
inside the functions, so that ``elastocal --help`` starts fast.
"""

from __future__ import annotations

from pathlib import Path

from calib.geometry_levels import GEOMETRY_LEVELS
from elastocal.commands.argtypes import nonnegative_int, positive_int
from elastocal.commands.inputs import add_measurement_options, add_robot_options
from elastocal.commands.options import (
    add_robust_options,
    add_sigma_options,
    add_unconverged_option,
    check_converged,
    pose_noise_lines,
    say,
    warn_few_configurations,
    warn_outside_limits,
)


def register(sub) -> None:
    p = sub.add_parser("calibrate", help="identify the model from a pose or point table",
                       description="Identify the elasto-geometric model from robot.toml (or a "
                       "URDF chain) and a pose table or a point table (docs/points.md); writes "
                       "DIR/model.json and prints a summary. With points, the registration of "
                       "the measuring frame and the tool points are identified with the robot.")
    add_robot_options(p)
    add_measurement_options(p)
    p.add_argument("--out", required=True, type=Path, help="output folder (model.json)")
    p.add_argument("--geometry", choices=GEOMETRY_LEVELS, default=None,
                   help="rigid geometry identified: registration (measuring frame and tool "
                   "points only), offsets (plus joint zero offsets), full (every identifiable "
                   "placement error); default: full for URDF robots and point tables, else the "
                   "paper's d_alpha, d_a, d_d per joint")
    p.add_argument("--method", default="default",
                   help="identification method: default, adaptive (M1), iterative (M2), lm (M3), "
                   "gn (plain Gauss-Newton)")
    p.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                   help="method option, repeatable (e.g. preset=experiment, eps_I=100, "
                   "w=1,0.5,0.5, max_iter=50)")
    p.add_argument("--order", type=nonnegative_int, default=2, help="Chebyshev order (paper: 2)")
    p.add_argument("--effects", default=None,
                   help="extra effects, comma-separated specs (e.g. backlash:joints=6)")
    p.add_argument("--effects-from", type=Path, default=None, metavar="lab.json",
                   help="replay the model of a lab (lab.json: its effects, geometry level and "
                   "Chebyshev term) or the first suggestion of a diagnosis (diagnosis.json); "
                   "--effects/--geometry/--no-chebyshev given too take precedence")
    p.add_argument("--no-chebyshev", action="store_true",
                   help="leave the Chebyshev joint-angle term out (a purely geometric fit; "
                   "with --geometry offsets/full the zero offsets stay)")
    p.add_argument("--max-iter", type=positive_int, default=None,
                   help="iteration limit of the method")
    p.add_argument("--noise-known", action="store_true",
                   help="take the sigmas as the true noise in the parameter 1-sigma (default: "
                   "scale them by the fit's residual)")
    add_sigma_options(p)
    p.add_argument("--pose-pivot-mm", type=pivot_arg, default=None, metavar="X,Y,Z|estimate",
                   help="correlated pose noise (docs/pose_noise.md): the pose rows' errors turn "
                   "about this point (mm, in the measured frame: the camera's for pose rows in a "
                   "measuring frame) and are weighed there with --sigma-pos-mm, the rotation "
                   "with --sigma-rot-rad; 'estimate': the point and both sigmas from the "
                   "residuals of a first fit; a model.json: the pivot it used or found")
    add_robust_options(p)
    add_unconverged_option(p)
    p.set_defaults(func=cmd_calibrate)


def pivot_arg(text: str):
    """``--pose-pivot-mm``: ``"estimate"``, a model.json path, or three numbers (mm)."""
    import argparse
    import math

    t = text.strip()
    if t.lower() == "estimate" or t.lower().endswith(".json"):
        return t if t.lower() != "estimate" else "estimate"
    try:
        xyz = tuple(float(v) for v in t.split(","))
    except ValueError:
        xyz = ()
    if len(xyz) != 3 or not all(math.isfinite(v) for v in xyz):
        raise argparse.ArgumentTypeError(f"expected X,Y,Z in mm, 'estimate' or a model.json, "
                                         f"got {text!r}")
    return xyz


def _pivot_of(value):
    """The pivot (3,) mm of ``--pose-pivot-mm``: as given, or read from a model.json
    (the pose noise model's pivot, else the pivot its residuals turned about)."""
    if value is None or not isinstance(value, str) or value == "estimate":
        return value
    from calib.utils.errors import InputError
    from calib.utils.fileio import read_json

    entry = (read_json(value, "model file").get("settings") or {}).get("pose_noise") or {}
    for key in ("model", "finding"):
        pivot = (entry.get(key) or {}).get("pivot_mm")
        if pivot is not None:
            return tuple(float(v) for v in pivot)
    raise InputError("the model file has no pose pivot (settings.pose_noise)", path=value)


def _parse_value(text: str):
    """Method option value: int, float, comma-separated floats, true/false, or text."""
    t = text.strip()
    if t.lower() in ("true", "false"):
        return t.lower() == "true"
    for conv in (int, float):
        try:
            return conv(t)
        except ValueError:
            pass
    if "," in t:
        try:
            return tuple(float(x) for x in t.split(","))
        except ValueError:
            pass
    return t


def parse_options(items) -> dict:
    """``["key=value", ...]`` -> dict of method options."""
    from calib.utils.errors import InputError

    out = {}
    for item in items or ():
        key, sep, val = item.partition("=")
        if not sep or not key.strip():
            raise InputError(f"--option '{item}': expected KEY=VALUE (for example preset=experiment)")
        out[key.strip()] = _parse_value(val)
    return out


def _identifiability_hint(poses) -> str:
    import numpy as np

    fixed = [j for j in range(poses.k) if np.ptp(poses.q_rad[:, j]) < 1e-9]
    if not fixed:
        return ""
    j = fixed[0]
    more = f" (also joint(s) {', '.join(str(i + 1) for i in fixed[1:])})" if fixed[1:] else ""
    return (f"; hint: joint {j + 1} has the same angle "
            f"({np.degrees(poses.q_rad[0, j]):.6g} deg) in every row{more}, so its angle terms "
            "cannot be told from the zero offsets: vary it, or use a lower --order")


def _check_method_options(name, solver, opts) -> None:
    import inspect

    from calib.utils.errors import InputError

    params = inspect.signature(solver).parameters
    allowed = [k for k, v in params.items()
               if v.kind is inspect.Parameter.KEYWORD_ONLY and k != "callback"]
    for key in opts:
        if key not in allowed:
            raise InputError(f"method '{name}' has no option '{key}' "
                             f"(options: {', '.join(allowed)})")


def cmd_calibrate(args) -> int:
    from calib.calibration import build_model, calibrate
    from calib.geometry_levels import default_geometry
    from calib.identify import get_method
    from calib.tables.robot_tables import is_real_robot_set, read_measurements
    from calib.utils.errors import IdentifiabilityError
    from calib.utils.fileio import atomic_write_json
    from calib.utils.outputs import output_directory, prepare_output_dir
    from elastocal.commands.inputs import robot_from_args

    inputs = (args.robot, args.poses, args.points, args.effects_from)
    prepare_output_dir(args.out, "calibrate", inputs=inputs)
    if args.effects_from is not None:
        from calib.lab.replay import read_effects_from

        effects, level, cheb = read_effects_from(args.effects_from)
        args.effects = args.effects or effects
        args.geometry = args.geometry or level
        args.no_chebyshev = args.no_chebyshev or cheb is False
    solver = get_method(args.method)  # unknown names fail before any work
    opts = parse_options(args.option)
    if args.max_iter is not None:
        opts["max_iter"] = args.max_iter
    _check_method_options(args.method, solver, opts)
    robot = robot_from_args(args)
    table = read_measurements(robot, poses=args.poses, points=args.points,
                              point_ids=args.point_ids)
    warn_outside_limits(robot, table, str(args.points or args.poses),
                        "the model extrapolates there" if args.no_chebyshev
                        else "the Chebyshev terms extrapolate there")
    geometry = args.geometry or default_geometry(is_real_robot_set(robot, table))
    model = build_model(robot, args.effects, order=args.order, chebyshev=not args.no_chebyshev,
                        geometry=geometry, data=table)
    try:
        cal = calibrate(robot, table, model=model, method=args.method, order=args.order,
                        sigma_pos_mm=args.sigma_pos_mm, sigma_rot_rad=args.sigma_rot_rad,
                        noise_known=args.noise_known, reduce=geometry is not None,
                        loss=args.loss, outlier_threshold=args.outlier_threshold,
                        pose_pivot_mm=_pivot_of(args.pose_pivot_mm), **opts)
    except IdentifiabilityError as e:
        raise IdentifiabilityError(f"{e}{_identifiability_hint(table)}") from e
    warn_few_configurations(table.n_configurations, cal.model.n_params,
                            table.observed.sum() / table.n_configurations)
    with output_directory(args.out, "calibrate", inputs=inputs) as tmp:
        cal.save(tmp / "model.json")
        atomic_write_json(tmp / "timing.json", cal.timing())
    out = args.out / "model.json"
    say(args, _calibration_summary(cal, table, geometry, out))
    check_converged(args, cal, f"{out} holds it with \"converged\": false")
    return 0


def _calibration_summary(cal, table, geometry, out) -> str:
    """The lines ``calibrate`` prints."""
    from calib.measurement import frames_summary

    robot, b, a, ident = cal.robot, cal.residuals_before, cal.residuals_after, cal.identifiability
    rows = f"{table.n_configurations} configurations"
    if table.n != table.n_configurations:
        rows += f", {table.n} rows ({int(table.is_point.sum())} points)"
    rot = (f", rotation RMS {b['rot_rms_rad']:.3g} -> {a['rot_rms_rad']:.3g} rad"
           if table.observed[:, 3:].any() else "")
    lines = [
        f"{robot.name}: {robot.k} joints, {rows}, {cal.model.n_params} parameters "
        f"({_terms_in_short(cal.model)})" + (f"; geometry: {geometry}" if geometry else ""),
        f"method {cal.method}: {cal.n_iter} iterations, {cal.elapsed_s:.2f} s, "
        f"{'converged' if cal.converged else 'NOT converged'} ({cal.message})",
        f"position residual RMS {b['pos_rms_mm']:.4g} mm -> {a['pos_rms_mm']:.4g} mm "
        f"(median {b['pos_median_mm']:.4g} -> {a['pos_median_mm']:.4g} mm){rot}",
    ]
    lines += frames_summary(cal.model, cal.params)
    lines += [f"  {line}" for line in cal.effect_sentences()]
    lines += cal.bound_lines()
    lines += cal.outliers.lines()
    lines += pose_noise_lines(cal)
    lines += [f"identifiability: {ident.describe(3)}", f"wrote {out}"]
    return "\n".join(lines)


def _terms_in_short(model) -> str:
    """``mdh (25), chebyshev (5), ...``: long specs (drop lists, start values) stay in
    model.json."""
    out = []
    for e in model.terms:
        s = model.slice_of(e.label)
        spec = e.spec()
        out.append(spec if len(spec) <= 40 else f"{e.label} ({s.stop - s.start})")
    return ", ".join(out)
