"""Option groups and helpers shared by several commands (one module per command beside this one)."""

from __future__ import annotations

import argparse
import contextlib
import logging
import math
import os
import sys
from pathlib import Path

from elastocal.commands.argtypes import nonnegative_float, nonnegative_int, positive_float, positive_int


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


def warn_few_configurations(n_configs: int, n_params: int, dof_per_config: float = 6) -> None:
    """One warning line (stderr) when ``n_configs`` is below :func:`recommended_configurations`
    (``dof_per_config``: measured components per configuration, 6 for a pose, 3 per point)."""
    need = recommended_configurations(n_params, dof_per_config)
    if n_configs < need:
        print(f"warning: {n_configs} configurations for {n_params} parameters: at least {need} "
              f"are recommended ({components_text(dof_per_config)} per configuration, twice the "
              "parameters); the fit will follow the noise", file=sys.stderr)


def add_sigma_options(p: argparse.ArgumentParser, known: bool = False) -> None:
    """``--sigma-pos-mm``/``--sigma-rot-rad``; ``known``: the model lab's reading (given
    sigmas are independent noise, estimated when absent) instead of the fit's weights."""
    what = "known measurement" if known else "measurement"
    pos, rot = ("estimated", "estimated") if known else ("0.05", "1e-4")
    p.add_argument("--sigma-pos-mm", type=positive_float, default=None, metavar="MM",
                   help=f"{what} 1-sigma of each position component (default: {pos})")
    p.add_argument("--sigma-rot-rad", type=positive_float, default=None, metavar="RAD",
                   help=f"{what} 1-sigma of each rotation component (default: {rot})")


def add_unconverged_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--allow-unconverged", action="store_true",
                   help="exit 0 with a fit that did not converge (default: exit status 4)")


def print_unless_quiet(args, text: str) -> None:
    """Print ``text`` unless the command runs with ``-q``."""
    if not getattr(args, "quiet", False):
        print(text)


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


def components_text(dof: float) -> str:
    return "6 pose components" if dof == 6 else f"{dof:g} measured components"


def recommended_configurations(n_params: int, dof_per_pose: int = 6) -> int:
    """Fewest configurations for a model of ``n_params`` parameters that we recommend:
    twice as many pose components as parameters (6n >= 2P). With fewer, the fit follows
    the noise (at 6n = P it interpolates it) and the residual says nothing about it."""
    return math.ceil(2 * n_params / dof_per_pose)


def lab_options(args) -> dict:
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


def add_lab_options(p: argparse.ArgumentParser) -> None:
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


def lab_camera(path):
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


def marker_files(files):
    """The dataset's marker definitions (``vision.MarkerSet``), or None without
    markers.json (then the tracker file must give every plate size)."""
    from vision.markers import MarkerSet

    return MarkerSet.load(files.markers) if files.markers.is_file() else None


def handeye_options(args, **kw):
    from handeye.chain import HandEyeOptions

    return HandEyeOptions(force=args.force, vision_floor_mm=args.vision_floor_mm,
                          vision_floor_rad=args.vision_floor_rad, **kw)


log = logging.getLogger(__name__)


@contextlib.contextmanager
def camera_poses_from_args(args, out: Path):
    """Yield the poses_cam path: --poses-cam, or the images processed by vision into a
    temporary file next to ``out`` (renamed to poses_cam.csv there on success)."""
    from calib.utils.errors import InputError
    from calib.utils.extras import require

    if args.poses_cam is not None:
        yield args.poses_cam
        return
    if not (args.dataset / "images").is_dir():
        raise InputError("no --poses-cam given and the dataset has no images/ folder",
                         path=args.dataset)
    require("cv2", what="processing the images (no --poses-cam given)")
    from vision.folder import process_dataset

    log.info("no --poses-cam: processing the images of %s (elastocal vision)", args.dataset)
    res = process_dataset(args.dataset, progress=not getattr(args, "quiet", False))
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.poses_cam.csv.tmp"
    res.write(tmp)
    try:
        yield tmp
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    final = out.parent / "poses_cam.csv"
    os.replace(tmp, final)
    log.info("camera poses written to %s", final)


def add_handeye_options(p, dataset_required: bool = True) -> None:
    p.add_argument("--dataset", required=dataset_required, type=Path,
                   help="dataset folder (docs/DATASET.md)"
                   + ("" if dataset_required else "; the tracker set-up only"))
    p.add_argument("--poses-cam", type=Path, default=None,
                   help="camera marker poses (elastocal vision); default: process the images")
    p.add_argument("--force", action="store_true",
                   help="write the result even when a check says it cannot be trusted")
    p.add_argument("--vision-floor-mm", type=nonnegative_float, default=0.005,
                   help="1-sigma floor added to every camera pose's position spread (bias)")
    p.add_argument("--vision-floor-rad", type=nonnegative_float, default=1e-5,
                   help="1-sigma floor added to every camera pose's rotation spread")


def check_handeye_outputs(args, *extra_inputs, plot=None) -> None:
    """Refuse outputs that are inputs (the dataset's parts, --poses-cam, ...) or the same
    file twice, before any work (calib.utils.outputs)."""
    from calib.utils.outputs import check_distinct, check_output_file, dataset_parts

    inputs = (*dataset_parts(args.dataset), args.poses_cam, *extra_inputs)
    outputs = {"--out": args.out, "--plot": plot}
    if args.poses_cam is None:  # the processed images go to poses_cam.csv beside --out
        outputs["poses_cam.csv beside --out"] = args.out.parent / "poses_cam.csv"
    for option, path in outputs.items():
        if path is not None:
            check_output_file(path, inputs, option=option)
    check_distinct(outputs)


def add_run_options(p) -> None:
    p.add_argument("--method", default="default",
                   help="method whose model is the result: default (ours) or adaptive (M1)")
    p.add_argument("--compare", default="adaptive,iterative,lm",
                   help="methods also run and reported, comma-separated ('' for none)")
    p.add_argument("--order", type=nonnegative_int, default=2, help="Chebyshev order of the model")
    p.add_argument("--effects", default=None, help="extra model effects (specs, comma-separated)")
    p.add_argument("--scheduler", default="local",
                   help="'local' (process pool), 'serial', or a Dask scheduler tcp://host:port")
    p.add_argument("--workers", type=positive_int, default=2, help="processes of the local pool")
    p.add_argument("--no-lab", action="store_true", help="skip the model-lab stage")
    p.add_argument("--force-handeye", action="store_true",
                   help="go on with a hand-eye result that fails the tracker consistency checks")
    p.add_argument("--allow-unconverged", action="store_true",
                   help="go on when the result method's fit does not converge (default: the "
                   "run fails, exit status 4)")


def run_options(args):
    from pipeline.options import RunOptions

    return RunOptions(
        method=args.method,
        compare_methods=tuple(m.strip() for m in args.compare.split(",") if m.strip()),
        order=args.order, effects=args.effects, scheduler=args.scheduler,
        workers=args.workers, from_stage=getattr(args, "from_stage", None),
        lab=not args.no_lab, force_handeye=args.force_handeye,
        allow_unconverged=args.allow_unconverged, quiet=args.quiet,
    )


def require_run_extras(args, synth: bool = False) -> None:
    """One clear line, before any work, when an optional dependency is missing."""
    from calib.utils.extras import require

    require("cv2", extra="synth" if synth else None)  # the renderer; vision reads the images
    if "://" in args.scheduler:
        require("distributed", what=f"--scheduler {args.scheduler}")


def progress_callback(args):
    """The stage-progress printer of ``elastocal run`` (None with -q)."""
    return None if args.quiet else print_progress


def print_progress(event) -> None:
    print(event.message(), flush=True)


#: console lines of the lab commands are at most this long (machine specs go to the JSON files)
MAX_LINE = 160


def say(args, text: str) -> None:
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


def pose_noise_lines(cal) -> list[str]:
    """The pose noise model used and the measuring-side effect its residuals show."""
    import numpy as np

    from calib.identify.pose_noise import describe_pivot, pivot_finding

    entry = cal.settings.get("pose_noise") or {}
    model, found = entry.get("model"), entry.get("finding")
    lines = []
    if model and model.get("model") == "pivot":
        how = "estimated from a first fit" if model["estimated"] else "given"
        sig = (f", {model['sigma_pos_mm']:.3g} mm at it, {1e3 * model['sigma_turn_rad']:.3g} "
               "mrad per axis" if model["sigma_pos_mm"] else "")
        xyz = ", ".join(f"{v:.0f}" for v in model["pivot_mm"])
        lines.append(f"pose noise: turning about the pivot {xyz} mm ({how}{sig})")
    if found:
        est = {**found, "pivot_mm": np.asarray(found["pivot_mm"])}
        text = describe_pivot(est) if model else pivot_finding(est)
        if text:
            hint = [] if model else ["  --pose-pivot-mm estimate weighs the rows there"]
            lines += [f"measuring side: {text[0]}", *[f"  {t}" for t in text[1:]], *hint]
    return lines


def check_urdf_import(args) -> None:
    """The inputs of the URDF importers (``import-mocap``, ``import-poses``): ``--out`` may
    be written (not an input, by device and inode, nor inside one), ``--robot`` is a URDF."""
    from calib.utils.errors import InputError
    from calib.utils.outputs import check_output_file

    check_output_file(args.out, (args.file, args.robot))
    if args.robot.suffix.lower() not in (".urdf", ".xml"):
        raise InputError("--robot must be a URDF (.urdf)", path=args.robot)
