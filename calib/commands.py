"""Subcommands of the calibration package: calibrate, predict.

Command functions only parse arguments and call the public API; heavy modules are imported
inside them so that ``elastocal --help`` and each command start fast.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from .argtypes import nonnegative_int, positive_float, positive_int


def print_unless_quiet(args, text: str) -> None:
    """Print ``text`` unless the command runs with ``-q``."""
    if not getattr(args, "quiet", False):
        print(text)


def add_sigma_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sigma-pos-mm", type=positive_float, default=None,
                   help="measurement 1-sigma of each position component (default 0.05)")
    p.add_argument("--sigma-rot-rad", type=positive_float, default=None,
                   help="measurement 1-sigma of each rotation component (default 1e-4)")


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
    print(f"warning: {what}: {int(outside.sum())} of {table.n} row(s) outside the joint "
          f"limits (worst: row {r + 1}, joint {j + 1} at {np.degrees(q[r, j]):.6g} deg, "
          f"{np.degrees(beyond[r, j]):.3g} deg beyond [{np.degrees(robot.min_rad[j]):.6g}, "
          f"{np.degrees(robot.max_rad[j]):.6g}]); {consequence}", file=sys.stderr)


def recommended_configurations(n_params: int, dof_per_pose: int = 6) -> int:
    """Fewest configurations for a model of ``n_params`` parameters that we recommend:
    twice as many pose components as parameters (6n >= 2P). With fewer, the fit follows
    the noise (at 6n = P it interpolates it) and the residual says nothing about it."""
    return math.ceil(2 * n_params / dof_per_pose)


def warn_few_configurations(n_configs: int, n_params: int) -> None:
    """One warning line (stderr) when ``n_configs`` is below :func:`recommended_configurations`."""
    need = recommended_configurations(n_params)
    if n_configs < need:
        print(f"warning: {n_configs} configurations for {n_params} parameters: at least {need} "
              "are recommended (6 pose components per configuration, twice the parameters); "
              "the fit will follow the noise", file=sys.stderr)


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
    from .errors import InputError

    out = {}
    for item in items or ():
        key, sep, val = item.partition("=")
        if not sep or not key.strip():
            raise InputError(f"--option '{item}': expected KEY=VALUE (for example preset=experiment)")
        out[key.strip()] = _parse_value(val)
    return out


def register(sub) -> None:
    p = sub.add_parser("calibrate", help="identify the model from a pose table",
                       description="Identify the elasto-geometric model from robot.toml and a "
                       "pose table; writes DIR/model.json and prints a summary.")
    p.add_argument("--robot", required=True, type=Path, help="robot.toml")
    p.add_argument("--poses", required=True, type=Path, help="pose table (CSV)")
    p.add_argument("--out", required=True, type=Path, help="output folder (model.json)")
    p.add_argument("--method", default="default",
                   help="identification method: default, adaptive (M1), iterative (M2), lm (M3), "
                   "gn (plain Gauss-Newton)")
    p.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                   help="method option, repeatable (e.g. preset=experiment, eps_I=100, "
                   "w=1,0.5,0.5, max_iter=50)")
    p.add_argument("--order", type=nonnegative_int, default=2, help="Chebyshev order (paper: 2)")
    p.add_argument("--effects", default=None,
                   help="extra effects, comma-separated specs (e.g. backlash:joints=6)")
    p.add_argument("--no-chebyshev", action="store_true",
                   help="leave the Chebyshev joint-angle term out")
    p.add_argument("--max-iter", type=positive_int, default=None,
                   help="iteration limit of the method")
    p.add_argument("--noise-known", action="store_true",
                   help="take the sigmas as the true noise in the parameter 1-sigma (default: "
                   "scale them by the fit's residual)")
    add_sigma_options(p)
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("predict", help="predict poses of configurations with a model",
                       description="Write the predicted pose of the measured frame for every "
                       "row of a configurations table (configuration columns kept).")
    p.add_argument("--model", required=True, type=Path, help="model.json from calibrate")
    p.add_argument("--configs", required=True, type=Path, help="configurations table (CSV)")
    p.add_argument("--out", required=True, type=Path, help="predicted pose table (CSV)")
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

    from .errors import InputError

    params = inspect.signature(solver).parameters
    allowed = [k for k, v in params.items()
               if v.kind is inspect.Parameter.KEYWORD_ONLY and k != "callback"]
    for key in opts:
        if key not in allowed:
            raise InputError(f"method '{name}' has no option '{key}' "
                             f"(options: {', '.join(allowed)})")


def cmd_calibrate(args) -> int:
    from .calibration import calibrate
    from .errors import IdentifiabilityError
    from .fileio import atomic_write_json
    from .identify import get_method
    from .outputs import output_directory, prepare_output_dir
    from .posetable import read_pose_table
    from .robot import load_robot

    inputs = (args.robot, args.poses)
    prepare_output_dir(args.out, "calibrate", inputs=inputs)
    solver = get_method(args.method)  # unknown names fail before any work
    opts = parse_options(args.option)
    if args.max_iter is not None:
        opts["max_iter"] = args.max_iter
    _check_method_options(args.method, solver, opts)
    robot = load_robot(args.robot)
    poses = read_pose_table(args.poses, k=robot.k, require_poses=True)
    warn_outside_limits(robot, poses, str(args.poses), "the Chebyshev terms extrapolate there")
    try:
        cal = calibrate(robot, poses, args.effects, method=args.method, order=args.order,
                        chebyshev=not args.no_chebyshev, sigma_pos_mm=args.sigma_pos_mm,
                        sigma_rot_rad=args.sigma_rot_rad, noise_known=args.noise_known, **opts)
    except IdentifiabilityError as e:
        raise IdentifiabilityError(f"{e}{_identifiability_hint(poses)}") from e
    warn_few_configurations(poses.n, cal.model.n_params)
    with output_directory(args.out, "calibrate", inputs=inputs) as tmp:
        cal.save(tmp / "model.json")
        atomic_write_json(tmp / "timing.json", cal.timing())
    out = args.out / "model.json"
    b, a = cal.residuals_before, cal.residuals_after
    ident = cal.identifiability
    print_unless_quiet(args, (
        f"{robot.name}: {robot.k} joints, {poses.n} configurations, "
        f"{cal.model.n_params} parameters ({', '.join(e.spec() for e in cal.model.terms)})\n"
        f"method {cal.method}: {cal.n_iter} iterations, {cal.elapsed_s:.2f} s, "
        f"{'converged' if cal.converged else 'NOT converged'} ({cal.message})\n"
        f"position residual RMS {b['pos_rms_mm']:.4g} mm -> {a['pos_rms_mm']:.4g} mm "
        f"(median {b['pos_median_mm']:.4g} -> {a['pos_median_mm']:.4g} mm), "
        f"rotation RMS {b['rot_rms_rad']:.3g} -> {a['rot_rms_rad']:.3g} rad\n"
        f"identifiability: {ident.describe(3)}\n"
        f"wrote {out}"
    ))
    if not cal.converged:
        print(f"warning: method '{cal.method}' did not converge: {cal.message}",
              file=sys.stderr)
    return 0


def cmd_predict(args) -> int:
    from .calibration import Calibration
    from .outputs import check_output_file
    from .posetable import read_pose_table, write_pose_table

    check_output_file(args.out, (args.model, args.configs))
    cal = Calibration.load(args.model)
    configs = read_pose_table(args.configs, k=cal.robot.k, require_poses=False)
    warn_outside_limits(cal.robot, configs, str(args.configs),
                        "the model extrapolates there (its Chebyshev terms were fitted inside)")
    T = cal.predict(configs)
    write_pose_table(args.out, configs.with_poses(T))
    print_unless_quiet(args, f"predicted {configs.n} poses with {args.model}; wrote {args.out}")
    return 0
