"""``elastocal demo``: render the paper's experiment in the synthetic world and calibrate it.

The command only parses arguments and calls the public API; heavy modules are imported
inside the functions, so that ``elastocal --help`` starts fast.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from elastocal.commands.argtypes import nonnegative_int, positive_float, positive_int
from elastocal.commands.options import add_run_options, progress_callback, require_run_extras, run_options


def register(sub) -> None:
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
    add_run_options(p)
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
    require_run_extras(args, synth=True)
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
    res = run_pipeline(ds, out / "run", run_options(args), progress=progress_callback(args))
    print(f"report: {res.report.resolve()}")
    return 0
