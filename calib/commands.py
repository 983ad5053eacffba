"""Subcommands of the calibration package: calibrate, predict."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _print(args, text: str) -> None:
    if not getattr(args, "quiet", False):
        print(text)


def add_sigma_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sigma-pos-mm", type=float, default=None,
                   help="measurement 1-sigma of each position component (default 0.05)")
    p.add_argument("--sigma-rot-rad", type=float, default=None,
                   help="measurement 1-sigma of each rotation component (default 1e-4)")


def register(sub) -> None:
    p = sub.add_parser("calibrate", help="identify the model from a pose table",
                       description="Identify the elasto-geometric model from robot.toml and a "
                       "pose table; writes DIR/model.json and prints a summary.")
    p.add_argument("--robot", required=True, type=Path, help="robot.toml")
    p.add_argument("--poses", required=True, type=Path, help="pose table (CSV)")
    p.add_argument("--out", required=True, type=Path, help="output folder (model.json)")
    p.add_argument("--method", default="default",
                   help="identification method: default, adaptive (M1), iterative (M2), lm (M3)")
    p.add_argument("--order", type=int, default=2, help="Chebyshev order (paper: 2)")
    p.add_argument("--effects", default=None,
                   help="extra effects, comma-separated specs (e.g. backlash:joints=6)")
    p.add_argument("--no-chebyshev", action="store_true",
                   help="leave the Chebyshev joint-angle term out")
    p.add_argument("--max-iter", type=int, default=None, help="iteration limit of the method")
    add_sigma_options(p)
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("predict", help="predict poses of configurations with a model",
                       description="Write the predicted pose of the measured frame for every "
                       "row of a configurations table (configuration columns kept).")
    p.add_argument("--model", required=True, type=Path, help="model.json from calibrate")
    p.add_argument("--configs", required=True, type=Path, help="configurations table (CSV)")
    p.add_argument("--out", required=True, type=Path, help="predicted pose table (CSV)")
    p.set_defaults(func=cmd_predict)


def cmd_calibrate(args) -> int:
    from .calibration import calibrate
    from .errors import InputError
    from .posetable import read_pose_table
    from .robot import load_robot

    if args.order < 0:
        raise InputError(f"--order must be >= 0, got {args.order}")
    robot = load_robot(args.robot)
    poses = read_pose_table(args.poses, k=robot.k, require_poses=True)
    opts = {}
    if args.max_iter is not None:
        opts["max_iter"] = args.max_iter
    cal = calibrate(robot, poses, args.effects, method=args.method, order=args.order,
                    chebyshev=not args.no_chebyshev, sigma_pos_mm=args.sigma_pos_mm,
                    sigma_rot_rad=args.sigma_rot_rad, **opts)
    out = args.out / "model.json"
    cal.save(out)
    b, a = cal.residuals_before, cal.residuals_after
    ident = cal.identifiability
    _print(args, (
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
    from .posetable import read_pose_table, write_pose_table

    cal = Calibration.load(args.model)
    configs = read_pose_table(args.configs, k=cal.robot.k, require_poses=False)
    T = cal.predict(configs)
    write_pose_table(args.out, configs.with_poses(T))
    _print(args, f"predicted {configs.n} poses with {args.model}; wrote {args.out}")
    return 0
