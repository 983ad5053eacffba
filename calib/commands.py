"""Subcommands of the calibration package: calibrate, predict.

Command functions only parse arguments and call the public API; heavy modules are imported
inside them so that ``elastocal --help`` and each command start fast.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from calib.geometry_levels import GEOMETRY_LEVELS
from elastocal.commands.argtypes import nonnegative_int, positive_float, positive_int
from elastocal.commands.inputs import add_measurement_options, add_robot_options


def print_unless_quiet(args, text: str) -> None:
    """Print ``text`` unless the command runs with ``-q``."""
    if not getattr(args, "quiet", False):
        print(text)


def add_sigma_options(p: argparse.ArgumentParser, known: bool = False) -> None:
    """``--sigma-pos-mm``/``--sigma-rot-rad``; ``known``: the model lab's reading (given
    sigmas are independent noise, estimated when absent) instead of the fit's weights."""
    what = "known measurement" if known else "measurement"
    pos, rot = ("estimated", "estimated") if known else ("0.05", "1e-4")
    p.add_argument("--sigma-pos-mm", type=positive_float, default=None, metavar="MM",
                   help=f"{what} 1-sigma of each position component (default: {pos})")
    p.add_argument("--sigma-rot-rad", type=positive_float, default=None, metavar="RAD",
                   help=f"{what} 1-sigma of each rotation component (default: {rot})")


def add_robust_options(p: argparse.ArgumentParser) -> None:
    """``--loss`` and ``--outlier-threshold`` (calib.identify.robust)."""
    p.add_argument("--loss", choices=("huber", "cauchy", "linear"), default="huber",
                   help="how rows the model fitted to the others cannot explain are weighted: "
                   "huber (default), cauchy, or linear (plain least squares, outliers only "
                   "reported)")
    p.add_argument("--outlier-threshold", type=positive_float, default=5.0, metavar="SIGMA",
                   help="a row beyond this score (a normal deviate as unlikely as its "
                   "chi-square against the fit to the other rows) is left out and reported "
                   "(default 5)")


def add_unconverged_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--allow-unconverged", action="store_true",
                   help="exit 0 with a fit that did not converge (default: exit status 4)")


def check_converged(args, cal, where: str) -> None:
    """NotConvergedError (exit 4) for a fit that did not converge, unless
    ``--allow-unconverged`` (then a warning on stderr)."""
    from calib.utils.errors import NotConvergedError

    if cal.converged:
        return
    text = f"method '{cal.method}' did not converge ({cal.message}); {where}"
    if not args.allow_unconverged:
        raise NotConvergedError(f"{text}; --allow-unconverged accepts it")
    print(f"warning: {text}", file=sys.stderr)


def warn_outside_limits(robot, table, what: str, consequence: str) -> None:
    """One warning line (stderr) when rows of ``table`` (a PoseTable read from ``what``)
    command joints outside the limits of ``robot``: how many, and the worst joint."""
    import numpy as np

    q = table.q_rad
    beyond = np.maximum(robot.min_rad - q, q - robot.max_rad)  # (n, k) rad, > 0 outside
    outside = ~robot.within_limits(q)
    if not outside.any():
        return
    r, j = np.unravel_index(int(np.argmax(beyond)), beyond.shape)
    if robot.joint_types[j] == "prismatic":  # its value and limits are in mm
        unit, show = "mm", (lambda v: v)
    else:
        unit, show = "deg", np.degrees
    print(f"warning: {what}: {int(outside.sum())} of {table.n} row(s) outside the joint "
          f"limits (worst: row {r + 1}, joint {j + 1} at {show(q[r, j]):.6g} {unit}, "
          f"{show(beyond[r, j]):.3g} {unit} beyond [{show(robot.min_rad[j]):.6g}, "
          f"{show(robot.max_rad[j]):.6g}]); {consequence}", file=sys.stderr)


def recommended_configurations(n_params: int, dof_per_pose: int = 6) -> int:
    """Fewest configurations for a model of ``n_params`` parameters that we recommend:
    twice as many pose components as parameters (6n >= 2P). With fewer, the fit follows
    the noise (at 6n = P it interpolates it) and the residual says nothing about it."""
    return math.ceil(2 * n_params / dof_per_pose)


def warn_few_configurations(n_configs: int, n_params: int, dof_per_config: float = 6) -> None:
    """One warning line (stderr) when ``n_configs`` is below :func:`recommended_configurations`
    (``dof_per_config``: measured components per configuration, 6 for a pose, 3 per point)."""
    need = recommended_configurations(n_params, dof_per_config)
    if n_configs < need:
        print(f"warning: {n_configs} configurations for {n_params} parameters: at least {need} "
              f"are recommended ({_components(dof_per_config)} per configuration, twice the "
              "parameters); the fit will follow the noise", file=sys.stderr)


def _components(dof: float) -> str:
    return "6 pose components" if dof == 6 else f"{dof:g} measured components"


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
    add_robust_options(p)
    add_unconverged_option(p)
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("predict", help="predict poses of configurations with a model",
                       description="Write the predicted pose of the measured frame for every "
                       "row of a configurations table (configuration columns kept).")
    p.add_argument("--model", required=True, type=Path, help="model.json from calibrate")
    p.add_argument("--configs", required=True, type=Path,
                   help="configurations table, or a point table (CSV)")
    p.add_argument("--out", required=True, type=Path,
                   help="predictions (CSV): a pose table, or for a model with tool points one "
                   "row per configuration and point (config, point, x_mm, y_mm, z_mm)")
    p.set_defaults(func=cmd_predict)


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
    from calib.identify import get_method
    from calib.utils.errors import IdentifiabilityError
    from calib.utils.fileio import atomic_write_json
    from calib.utils.outputs import output_directory, prepare_output_dir
    from elastocal.commands.inputs import read_measurements, robot_from_args, uses_urdf_tables

    inputs = (args.robot, args.poses, args.points, args.effects_from)
    prepare_output_dir(args.out, "calibrate", inputs=inputs)
    if args.effects_from is not None:
        from calib.effects_from import read_effects_from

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
    geometry = args.geometry or ("full" if args.points or uses_urdf_tables(robot) else None)
    model = build_model(robot, args.effects, order=args.order, chebyshev=not args.no_chebyshev,
                        geometry=geometry, data=table)
    try:
        cal = calibrate(robot, table, model=model, method=args.method, order=args.order,
                        sigma_pos_mm=args.sigma_pos_mm, sigma_rot_rad=args.sigma_rot_rad,
                        noise_known=args.noise_known, reduce=geometry is not None,
                        loss=args.loss, outlier_threshold=args.outlier_threshold, **opts)
    except IdentifiabilityError as e:
        raise IdentifiabilityError(f"{e}{_identifiability_hint(table)}") from e
    warn_few_configurations(table.n_configurations, cal.model.n_params,
                            table.observed.sum() / table.n_configurations)
    with output_directory(args.out, "calibrate", inputs=inputs) as tmp:
        cal.save(tmp / "model.json")
        atomic_write_json(tmp / "timing.json", cal.timing())
    out = args.out / "model.json"
    print_unless_quiet(args, _calibration_summary(cal, table, geometry, out))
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
    lines += cal.outliers.lines()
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


def cmd_predict(args) -> int:
    from calib.calibration import Calibration
    from calib.measurement import expand_to_points, predicted_points_text
    from calib.tables.posetable import write_pose_table
    from calib.utils.errors import InputError
    from calib.utils.fileio import atomic_write_text
    from calib.utils.outputs import check_output_file
    from elastocal.commands.inputs import read_measurements

    check_output_file(args.out, (args.model, args.configs))
    cal = Calibration.load(args.model)
    configs = read_measurements(cal.robot, configs=args.configs, require=False)
    warn_outside_limits(cal.robot, configs, str(args.configs),
                        "the model extrapolates there (its Chebyshev terms were fitted inside)")
    tool = [e for e in cal.model.effects if e.name in ("tool-points", "tool-body")]
    if not tool:
        T = cal.predict(configs)
        write_pose_table(args.out, configs.with_poses(T))
        print_unless_quiet(args, f"predicted {configs.n} poses with {args.model}; wrote {args.out}")
        return 0
    rows, other = expand_to_points(configs, tool[0])
    if rows.n == 0:
        raise InputError(f"none of the table's points ({', '.join(other)}) is a tool point of "
                         "the model", path=args.configs)
    T = cal.predict(rows.with_poses(None))
    atomic_write_text(args.out, predicted_points_text(rows, T[:, :3, 3]))
    print_unless_quiet(args, f"predicted {rows.n} points ({rows.n_configurations} configurations) with "
                 f"{args.model}; wrote {args.out}"
                 + (f" (points {', '.join(other)} are not in the model: left out)" if other else ""))
    return 0
