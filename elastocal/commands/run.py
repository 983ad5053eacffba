"""``elastocal run``: full calibration from a dataset folder: images -> report.

The command only parses arguments and calls the public API; heavy modules are imported
inside the functions, so that ``elastocal --help`` starts fast.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from elastocal.commands.options import add_run_options, progress_callback, require_run_extras, run_options
from pipeline.options import STAGES as STAGE_CHOICES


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
    add_run_options(p)
    p.set_defaults(func=cmd_run)


def cmd_run(args) -> int:
    from pipeline.run import run_pipeline

    require_run_extras(args)
    res = run_pipeline(args.dataset, args.out, run_options(args), progress=progress_callback(args))
    print(f"report: {res.report}")
    return 0
