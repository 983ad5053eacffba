"""``elastocal run`` and ``elastocal demo``."""

from __future__ import annotations

import argparse
from pathlib import Path

STAGE_CHOICES = ("vision", "handeye", "poses", "identify", "validate", "lab", "report")


def _add_run_options(p) -> None:
    p.add_argument("--method", default="default",
                   help="method whose model is the result: default (ours) or adaptive (M1)")
    p.add_argument("--compare", default="adaptive,iterative,lm",
                   help="methods also run and reported, comma-separated ('' for none)")
    p.add_argument("--order", type=int, default=2, help="Chebyshev order of the model")
    p.add_argument("--effects", default=None, help="extra model effects (specs, comma-separated)")
    p.add_argument("--scheduler", default="local",
                   help="'local' (process pool), 'serial', or a Dask scheduler tcp://host:port")
    p.add_argument("--workers", type=int, default=2, help="processes of the local pool")
    p.add_argument("--no-lab", action="store_true", help="skip the model-lab stage")


def _options(args):
    from .run import RunOptions

    return RunOptions(
        method=args.method,
        compare_methods=tuple(m.strip() for m in args.compare.split(",") if m.strip()),
        order=args.order, effects=args.effects, scheduler=args.scheduler,
        workers=args.workers, from_stage=getattr(args, "from_stage", None),
        lab=not args.no_lab, quiet=args.quiet,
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


def cmd_run(args) -> int:
    from calib.errors import InputError

    from .run import run_pipeline

    if args.workers < 1:
        raise InputError(f"--workers must be at least 1, got {args.workers}")
    res = run_pipeline(args.dataset, args.out, _options(args))
    print(f"report: {res.report}")
    return 0
