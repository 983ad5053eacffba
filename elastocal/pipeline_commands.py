"""``elastocal run`` and ``elastocal demo`` (the pipeline, and for the demo the synthetic
world that renders its dataset)."""

from __future__ import annotations

import argparse
from pathlib import Path

from elastocal.commands.argtypes import nonnegative_int, positive_float, positive_int
from pipeline.options import STAGES as STAGE_CHOICES


def _add_run_options(p) -> None:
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


def _print_progress(event) -> None:
    print(event.message(), flush=True)


def _progress(args):
    """The stage-progress printer of ``elastocal run`` (None with -q)."""
    return None if args.quiet else _print_progress


def _options(args):
    from pipeline.options import RunOptions

    return RunOptions(
        method=args.method,
        compare_methods=tuple(m.strip() for m in args.compare.split(",") if m.strip()),
        order=args.order, effects=args.effects, scheduler=args.scheduler,
        workers=args.workers, from_stage=getattr(args, "from_stage", None),
        lab=not args.no_lab, force_handeye=args.force_handeye,
        allow_unconverged=args.allow_unconverged, quiet=args.quiet,
    )


def register(sub) -> None:
    p = sub.add_parser(
        "run", help="full calibration from a dataset folder: images -> report",
        description="Chain vision, hand-eye, pose table, identification, validation, model lab "
        "and the HTML report. Each stage caches its outputs in OUT; a re-run redoes only what "
        "changed.", formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--dataset", required=True, type=Path, help="dataset folder (docs/DATASET.md)")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument("--from", dest="from_stage", choices=STAGE_CHOICES, default=None,
                   help="re-run this stage and all later ones")
    _add_run_options(p)
    p.set_defaults(func=cmd_run)
    register_demo(sub)


def _require_extras(args, synth: bool = False) -> None:
    """One clear line, before any work, when an optional dependency is missing."""
    from calib.utils.extras import require

    require("cv2", extra="synth" if synth else None)  # the renderer; vision reads the images
    if "://" in args.scheduler:
        require("distributed", what=f"--scheduler {args.scheduler}")


def cmd_run(args) -> int:
    from pipeline.run import run_pipeline

    _require_extras(args)
    res = run_pipeline(args.dataset, args.out, _options(args), progress=_progress(args))
    print(f"report: {res.report}")
    return 0


def register_demo(sub) -> None:
    from pipeline.scenario import DEFAULT_LOADS_KG

    p = sub.add_parser(
        "demo", help="render the paper's experiment in the synthetic world and calibrate it",
        description="The embedded default scenario: the 8-joint arm of Table 4, the 5120 x 5120 "
        "camera of Table 5, marker-1 and marker-2, a laser-tracker set-up, 60 DETMAX "
        "configurations with marker-1 visible, measured at several payloads, and 100 held-out "
        "validation configurations. Renders the dataset (reused when it exists with the same "
        "settings), runs 'elastocal run' on it and writes the report. --frames 50 reproduces "
        "the paper's picture count.", formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("elastocal-demo"),
                   help="output folder (dataset/ and run/ inside)")
    p.add_argument("--frames", type=positive_int, default=3, help="pictures per configuration")
    p.add_argument("--configs", type=positive_int, default=60, help="calibration configurations")
    p.add_argument("--loads", default=",".join(f"{m:g}" for m in DEFAULT_LOADS_KG),
                   help="payload masses (kg), comma-separated; every configuration at each")
    p.add_argument("--validation", type=nonnegative_int, default=100,
                   help="held-out configurations")
    p.add_argument("--validation-images", action="store_true",
                   help="also render the held-out configurations (measured validation)")
    p.add_argument("--hidden", action="append", default=[], metavar="NAME:KEY=VALUE",
                   help="plant a hidden effect in the true arm (see elastocal synth --hidden list)")
    p.add_argument("--seed", type=int, default=0, help="seed of the world, design and noise")
    p.add_argument("--scale", type=positive_float, default=1.0,
                   help="camera pixels per side relative to 5120 (e.g. 0.25 for a quick look)")
    p.add_argument("--world", choices=("lab", "clean"), default="lab",
                   help="lab: the user has a datasheet camera, board pictures, T_m2_0 to the "
                   "tracker's MPE, markers printed to a tolerance, and the arm has gravity, "
                   "backlash and friction; clean: the user is told the truth and the arm has "
                   "the model's physics only (docs/synthetic.md)")
    _add_run_options(p)
    p.set_defaults(func=cmd_demo, from_stage=None)


def cmd_demo(args) -> int:
    import json

    from calib.utils.errors import InputError
    from calib.utils.outputs import prepare_output_dir
    from pipeline.run import run_pipeline
    from pipeline.scenario import Scenario, write_scenario

    try:
        loads = tuple(float(x) for x in args.loads.split(",") if x.strip())
    except ValueError:
        raise InputError(f"--loads: '{args.loads}' is not a comma-separated list of kg") from None
    _require_extras(args, synth=True)
    out = prepare_output_dir(args.out, "demo", reuse=True).claim()
    report = out / "run" / "report.html"
    print(f"elastocal demo: the report will be {report.resolve()}", flush=True)
    sc = Scenario(configs=args.configs, validation=args.validation, loads_kg=loads,
                  frames=args.frames, seed=args.seed, scale=args.scale,
                  validation_images=args.validation_images, hidden=tuple(args.hidden),
                  workers=args.workers, world=args.world)
    ds = out / "dataset"
    wanted = json.loads(json.dumps(sc.__dict__))
    have = None
    if (ds / "dataset.json").is_file():
        have = json.loads((ds / "dataset.json").read_text()).get("demo_scenario")
    if have == wanted:
        print(f"reusing the rendered dataset {ds}")
    else:
        summary = write_scenario(ds, sc, force=True, progress=not args.quiet)
        print(summary.describe())
    res = run_pipeline(ds, out / "run", _options(args), progress=_progress(args))
    print(f"report: {res.report.resolve()}")
    return 0
