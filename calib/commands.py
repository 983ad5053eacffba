"""Subcommands of the calibration package: calibrate, predict.

Command functions only parse arguments and call the public API; heavy modules are imported
inside them so that ``elastocal --help`` and each command start fast.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def print_unless_quiet(args, text: str) -> None:
    """Print ``text`` unless the command runs with ``-q``."""
    if not getattr(args, "quiet", False):
        print(text)


def add_sigma_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sigma-pos-mm", type=float, default=None,
                   help="measurement 1-sigma of each position component (default 0.05)")
    p.add_argument("--sigma-rot-rad", type=float, default=None,
                   help="measurement 1-sigma of each rotation component (default 1e-4)")


def add_robust_options(p: argparse.ArgumentParser) -> None:
    """``--loss`` and ``--outlier-threshold`` (calib.identify.robust)."""
    p.add_argument("--loss", choices=("huber", "cauchy", "linear"), default="huber",
                   help="how rows the model fitted to the others cannot explain are weighted: "
                   "huber (default), cauchy, or linear (plain least squares, outliers only "
                   "reported)")
    p.add_argument("--outlier-threshold", type=float, default=5.0, metavar="SIGMA",
                   help="a row beyond this score (a normal deviate as unlikely as its "
                   "chi-square against the fit to the other rows) is left out and reported "
                   "(default 5)")


def add_unconverged_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--allow-unconverged", action="store_true",
                   help="exit 0 with a fit that did not converge (default: exit status 4)")


def check_converged(args, cal, where: str) -> None:
    """NotConvergedError (exit 4) for a fit that did not converge, unless
    ``--allow-unconverged`` (then a warning on stderr)."""
    from .errors import NotConvergedError

    if cal.converged:
        return
    text = f"method '{cal.method}' did not converge ({cal.message}); {where}"
    if not args.allow_unconverged:
        raise NotConvergedError(f"{text}; --allow-unconverged accepts it")
    print(f"warning: {text}", file=sys.stderr)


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
    p.add_argument("--order", type=int, default=2, help="Chebyshev order (paper: 2)")
    p.add_argument("--effects", default=None,
                   help="extra effects, comma-separated specs (e.g. backlash:joints=6)")
    p.add_argument("--no-chebyshev", action="store_true",
                   help="leave the Chebyshev joint-angle term out")
    p.add_argument("--max-iter", type=int, default=None, help="iteration limit of the method")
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
    p.add_argument("--configs", required=True, type=Path, help="configurations table (CSV)")
    p.add_argument("--out", required=True, type=Path, help="predicted pose table (CSV)")
    p.set_defaults(func=cmd_predict)


def check_out_dir(path: Path) -> None:
    """InputError when the ``--out`` folder ``path`` exists as something else."""
    from .errors import InputError

    if path.exists() and not path.is_dir():
        raise InputError("--out exists and is not a folder", path=path)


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
    from .errors import IdentifiabilityError, InputError
    from .identify import get_method
    from .posetable import read_pose_table
    from .robot import load_robot

    if args.order < 0:
        raise InputError(f"--order must be >= 0, got {args.order}")
    check_out_dir(args.out)
    solver = get_method(args.method)  # unknown names fail before any work
    opts = parse_options(args.option)
    if args.max_iter is not None:
        opts["max_iter"] = args.max_iter
    _check_method_options(args.method, solver, opts)
    robot = load_robot(args.robot)
    poses = read_pose_table(args.poses, k=robot.k, require_poses=True)
    outside = ~robot.within_limits(poses.q_rad)
    if outside.any():
        r = int(outside.argmax()) + 1
        print(f"warning: {args.poses}: {int(outside.sum())} row(s) outside the joint limits of "
              f"{args.robot} (first: row {r}); the Chebyshev terms extrapolate there",
              file=sys.stderr)
    try:
        cal = calibrate(robot, poses, args.effects, method=args.method, order=args.order,
                        chebyshev=not args.no_chebyshev, sigma_pos_mm=args.sigma_pos_mm,
                        sigma_rot_rad=args.sigma_rot_rad, noise_known=args.noise_known,
                        loss=args.loss, outlier_threshold=args.outlier_threshold, **opts)
    except IdentifiabilityError as e:
        raise IdentifiabilityError(f"{e}{_identifiability_hint(poses)}") from e
    out = args.out / "model.json"
    cal.save(out)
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
        + "\n".join(cal.outliers.lines()) + "\n"
        f"identifiability: {ident.describe(3)}\n"
        f"wrote {out}"
    ))
    check_converged(args, cal, f"{out} holds it with \"converged\": false")
    return 0


def cmd_predict(args) -> int:
    from .calibration import Calibration
    from .errors import InputError
    from .posetable import read_pose_table, write_pose_table

    if args.out.is_dir():
        raise InputError("--out is a folder; give the CSV file to write", path=args.out)
    cal = Calibration.load(args.model)
    configs = read_pose_table(args.configs, k=cal.robot.k, require_poses=False)
    T = cal.predict(configs)
    write_pose_table(args.out, configs.with_poses(T))
    print_unless_quiet(args, f"predicted {configs.n} poses with {args.model}; wrote {args.out}")
    return 0
