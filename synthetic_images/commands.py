"""``elastocal synth``: render a synthetic dataset folder (docs/DATASET.md).

Command functions only parse arguments and call the API (``synthetic_images.dataset``);
heavy modules are imported inside them.
"""

from __future__ import annotations

import argparse
import inspect
from pathlib import Path

from elastocal.commands.argtypes import nonnegative_float, nonnegative_int, positive_float, positive_int


def _parse_loads(text: str) -> list[float]:
    from calib.utils.errors import InputError

    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"--loads: '{text}' is not a comma-separated list of masses (kg)") from None
    if not vals or any(not (v >= 0) or v != v or v == float("inf") for v in vals):
        raise InputError(f"--loads: expected non-negative masses in kg, got '{text}'")
    if len(set(vals)) != len(vals):
        raise InputError(f"--loads: repeated mass in '{text}'")
    return vals


def hidden_effects_text() -> str:
    """One line per registered hidden effect: name and description."""
    from synthetic_images.truth import HIDDEN_EFFECTS

    try:
        from synthetic_images import planted  # noqa: F401
    except ImportError:
        pass
    lines = [f"  {n:<14s} {c.description}" for n, c in sorted(HIDDEN_EFFECTS.items())]
    return "hidden effects (--hidden NAME:key=value):\n" + ("\n".join(lines) or "  none registered")


def parse_hidden(spec: str):
    """``name`` or ``name:key=value:key=value`` (lists joined by ``+``) -> a HiddenEffect."""
    from calib.effects.registry import parse_value
    from calib.utils.errors import InputError
    from synthetic_images.truth import HIDDEN_EFFECTS

    try:  # the model lab's planted effects register themselves on import
        from synthetic_images import planted  # noqa: F401
    except ImportError:
        pass
    name, *opts = spec.split(":")
    name = name.strip()
    if name not in HIDDEN_EFFECTS:
        avail = ", ".join(sorted(HIDDEN_EFFECTS)) or "none registered"
        raise InputError(f"--hidden: unknown hidden effect '{name}' (available: {avail})")
    kw = {}
    for o in opts:
        key, sep, val = o.partition("=")
        if not sep or not key.strip():
            raise InputError(f"--hidden {spec}: option '{o}' is not KEY=VALUE")
        kw[key.strip()] = parse_value(val.strip())
    cls = HIDDEN_EFFECTS[name]
    accepted = [k for k in inspect.signature(cls).parameters if k not in ("self", "args", "kwargs")]
    unknown = sorted(set(kw) - set(accepted))
    if unknown:
        raise InputError(f"--hidden {spec}: unknown option(s) {', '.join(unknown)} for '{name}' "
                         f"(accepted: {', '.join(accepted) or 'none'})")
    try:
        return cls(**kw)
    except (TypeError, ValueError) as e:
        raise InputError(f"--hidden {spec}: {e}") from None


def cmd_synth(args) -> int:
    from calib.utils.errors import InputError
    from calib.utils.extras import require
    from calib.utils.outputs import prepare_output_dir
    from synthetic_images.dataset import synthesize, world_render_defaults
    from synthetic_images.render import RenderSettings
    from synthetic_images.sensor import LAB_SENSOR

    if args.hidden and "list" in args.hidden:
        print(hidden_effects_text())
        return 0
    require("cv2", extra="synth")
    if not 0 <= args.vignetting < 1:
        raise InputError(f"--vignetting must be in [0, 1), got {args.vignetting}")
    prepare_output_dir(args.out, "synth", inputs=(args.robot,), replace=args.force)
    loads = _parse_loads(args.loads)
    robot = None
    if args.robot is not None:
        from calib.robot.nominal import load_robot

        robot = load_robot(args.robot)
    hidden = [parse_hidden(h) for h in (args.hidden or [])]
    defaults = world_render_defaults(args.world)
    if args.sensor is not None:  # the world's sensor replaced by the one asked for
        defaults = {k: v for k, v in defaults.items() if k not in LAB_SENSOR}
        defaults.update(LAB_SENSOR if args.sensor == "lab" else {})
    settings = RenderSettings(**{
        **defaults,
        "blur_sigma_px": args.blur_px, "vignetting": args.vignetting,
        "bit_depth": args.bit_depth, "png_compression": args.png_compression,
        "full_well_e": args.full_well_e, "read_noise_e": args.read_noise_e, "gamma": args.gamma,
        **({} if args.jitter_um is None else {"jitter_pos_mm": args.jitter_um}),
        **({} if args.jitter_urad is None else {"jitter_rot_rad": args.jitter_urad * 1e-6}),
        **({} if args.motion_um is None else {"motion_mm": args.motion_um / 1000.0}),
        **({} if args.focus_mm is None else {"focus_mm": args.focus_mm}),
        **({} if args.f_number is None else {"f_number": args.f_number}),
    })
    summary = synthesize(
        args.out, configs=args.configs, frames=args.frames, loads_kg=loads,
        validation=args.validation, seed=args.seed, robot=robot, marker_family=args.marker,
        hidden=hidden, design=args.design, scale=args.scale, settings=settings,
        seconds_per_config=args.seconds_per_config, workers=args.workers, force=args.force,
        progress=not args.quiet, setup_frames=args.setup_frames, world_kind=args.world,
        calibration_frames=args.calibration_frames,
    )
    if not args.quiet:
        print(summary.describe())
        if summary.not_visible:
            print(f"{len(summary.not_visible)} configurations have a marker that is out of view, "
                  f"too tilted, too far or hidden by the arm (see truth/visibility.csv)")
    return 0


def _jitter_mm(text: str):
    """``--jitter-um``: one number (um) or three comma-separated ones, in mm."""
    import argparse

    parts = text.split(",")
    if len(parts) not in (1, 3):
        raise argparse.ArgumentTypeError(f"must be one number or three (X,Y,Z), got '{text}'")
    try:
        v = [nonnegative_float(p) / 1000.0 for p in parts]
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"must be non-negative numbers, got '{text}'") from None
    return v[0] if len(v) == 1 else tuple(v)


def register(sub) -> None:
    p = sub.add_parser(
        "synth", help="render a synthetic dataset (images, camera, markers, configurations, truth)",
        description="Render the paper's experiment in the synthetic world: configurations "
        "chosen with marker-1 visible, N frames per configuration of the 5120 x 5120 camera, "
        "tracker files, and the ground truth in DIR/truth/. The folder layout is the one a "
        "real user gives (docs/DATASET.md).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--out", required=True, type=Path, help="dataset folder to create")
    p.add_argument("--robot", type=Path, default=None,
                   help="nominal robot.toml (default: the paper's 8-joint arm of Table 4)")
    p.add_argument("--configs", type=positive_int, default=60, help="calibration configurations per load")
    p.add_argument("--frames", type=positive_int, default=5, help="pictures per configuration")
    p.add_argument("--setup-frames", type=positive_int, default=None,
                   help="pictures per tracker set-up configuration (default: --frames)")
    p.add_argument("--loads", default="0", help="payload masses in kg, comma-separated")
    p.add_argument("--validation", type=nonnegative_int, default=20,
                   help="held-out configurations per load (rendered too)")
    p.add_argument("--seed", type=int, default=0, help="seed of the world, design and noise")
    p.add_argument("--marker", choices=("aruco", "apriltag", "charuco"), default="aruco",
                   help="marker family")
    p.add_argument("--hidden", action="extend", nargs="+", metavar="NAME:KEY=VALUE",
                   help="plant hidden effects in the true arm (e.g. backlash:joints=3); "
                   "`elastocal synth --hidden list` shows the names")
    p.add_argument("--world", choices=("lab", "clean"), default="lab",
                   help="lab: what a laboratory does not know is kept from the user (datasheet "
                   "camera.json and board pictures, T_m2_0 to the tracker's MPE, printed "
                   "markers off in scale and flatness, non-linear payload, gravity, backlash "
                   "and friction in the arm); clean: the user is told the truth and the arm "
                   "has the model's physics only (docs/synthetic.md)")
    p.add_argument("--calibration-frames", type=nonnegative_int, default=None,
                   help="board pictures for the camera calibration (default: 20 in the lab "
                   "world, 0 in the clean one)")
    p.add_argument("--design", choices=("detmax", "random"), default="detmax",
                   help="how the calibration configurations are chosen (among visible ones)")
    p.add_argument("--scale", type=positive_float, default=1.0,
                   help="render with FACTOR times the pixels per side (e.g. 0.25 for fast runs)")
    p.add_argument("--workers", type=positive_int, default=2, help="rendering processes")
    p.add_argument("--force", action="store_true",
                   help="replace a previous dataset written by elastocal synth in --out "
                   "(never another non-empty folder)")
    g = p.add_argument_group("camera and rendering")
    g.add_argument("--blur-px", type=nonnegative_float, default=1.0, help="Gaussian PSF sigma (px)")
    g.add_argument("--vignetting", type=nonnegative_float, default=0.3,
                   help="relative irradiance loss at the image corner")
    g.add_argument("--jitter-um", type=_jitter_mm, default=None,
                   help="per-frame vibration of marker-1, 1-sigma (um): one number per axis "
                   "of a body twist, or X,Y,Z per camera axis (the paper's repeatability: "
                   "60,60,130 with --jitter-urad 100 --motion-um 20, the lab world's default; "
                   "0 in the clean world)")
    g.add_argument("--jitter-urad", type=nonnegative_float, default=None,
                   help="per-frame vibration of marker-1, 1-sigma per axis (urad; lab world "
                   "100, clean 0)")
    g.add_argument("--motion-um", type=nonnegative_float, default=None,
                   help="marker-1's travel during an exposure, 1-sigma per camera axis (um; "
                   "motion blur; lab world 20, clean 0)")
    g.add_argument("--focus-mm", type=nonnegative_float, default=None,
                   help="thin-lens defocus: the lens focused at this distance, --blur-px "
                   "the floor (0: no defocus; default: lab 450, clean 0)")
    g.add_argument("--f-number", type=positive_float, default=None,
                   help="f-number of the defocus (default 11)")
    g.add_argument("--bit-depth", type=int, choices=(8, 16), default=8, help="PNG bit depth")
    g.add_argument("--png-compression", type=int, default=1, choices=range(10), metavar="0-9",
                   help="zlib level 0-9 (0: stored, fastest, 2x larger)")
    g.add_argument("--full-well-e", type=positive_float, default=12000.0,
                   help="electrons at the top code value (shot noise)")
    g.add_argument("--read-noise-e", type=nonnegative_float, default=8.0, help="read noise (electrons)")
    g.add_argument("--sensor", choices=("lab", "linear"), default=None,
                   help="lab: a machine-vision sensor as its datasheet gives it (INL 0.6 %%, "
                   "soft saturation knee, PRNU 0.7 %%, DSNU, pedestal); linear: the ideal "
                   "sensor (default: lab in the lab world, linear in the clean one; "
                   "synthetic_images/sensor.py)")
    g.add_argument("--gamma", type=positive_float, default=1.0,
                   help="display gamma of the camera's output (1 = off, as machine-vision "
                   "cameras in linear mode; 2.2 = 'gamma on')")
    g.add_argument("--seconds-per-config", type=nonnegative_float, default=8.0,
                   help="time between configurations written to time_s")
    p.set_defaults(func=cmd_synth)
