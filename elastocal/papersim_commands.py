"""``elastocal paper-sim``: the paper's simulation study (:mod:`elastocal.papersim`)."""

from __future__ import annotations

import sys
from pathlib import Path

from elastocal.commands.calibrate import print_unless_quiet


def register(sub) -> None:
    p = sub.add_parser("paper-sim", help="reproduce the paper's simulation study (Section 5)",
                       description="k=12 arm of Tables 2-3, DETMAX configurations, random test "
                       "configurations; every method side by side; figures as PNG; plus a "
                       "noisy variant (held-out error vs number of configurations).")
    p.add_argument("--out", type=Path, default=Path("paper-sim"),
                   help="output folder (default ./paper-sim)")
    p.add_argument("--configs", type=int, default=60,
                   help="calibration configurations (paper: 60)")
    p.add_argument("--test", type=int, default=1000, help="test configurations (paper: 1000)")
    p.add_argument("--candidates", type=int, default=3000, help="DETMAX candidate pool size")
    p.add_argument("--design", choices=("detmax", "random"), default="detmax",
                   help="how to choose the calibration configurations")
    p.add_argument("--methods", default="adaptive,iterative,lm,default",
                   help="methods to compare (comma-separated)")
    p.add_argument("--noise", default="0.06,2e-4", metavar="SIGMA_POS_MM,SIGMA_ROT_RAD",
                   help="noise of the noisy variant, 1-sigma per component (default 0.06,2e-4)")
    p.add_argument("--noisy-configs", default="60,120,300",
                   help="configuration counts of the noisy variant (default 60,120,300)")
    p.add_argument("--no-noisy", action="store_true", help="skip the noisy variant")
    p.add_argument("--limit-deg", type=float, default=90.0,
                   help="joint limits +/- (deg) of the k=12 arm (the paper gives none; default 90)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.set_defaults(func=cmd_paper_sim)


def _positive_list(text: str, what: str, n: int | None = None, integer: bool = False):
    from calib.utils.errors import InputError

    try:
        vals = [int(x) if integer else float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"{what}: '{text}' is not a comma-separated list of numbers") from None
    if not vals or (n is not None and len(vals) != n) or any(v <= 0 for v in vals):
        need = f"{n} positive numbers" if n else "positive numbers"
        raise InputError(f"{what}: expected {need}, got '{text}'")
    return vals


def _paper_sim_config(args):
    from calib.utils.errors import InputError
    from elastocal.papersim import PaperSimConfig

    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    if not methods:
        raise InputError("--methods: give at least one method")
    sp, sr = _positive_list(args.noise, "--noise", n=2)
    noisy_n = tuple(_positive_list(args.noisy_configs, "--noisy-configs", integer=True))
    if not 0 < args.limit_deg <= 180:
        raise InputError(f"--limit-deg must be in (0, 180], got {args.limit_deg}")
    for name, v, lo in (("--configs", args.configs, 1), ("--test", args.test, 1),
                        ("--candidates", args.candidates, 1)):
        if v < lo:
            raise InputError(f"{name} must be at least {lo}, got {v}")
    if args.candidates < max((args.configs, *noisy_n)):
        raise InputError(f"--candidates ({args.candidates}) must be at least the largest "
                         f"number of configurations ({max((args.configs, *noisy_n))})")
    return PaperSimConfig(n_configs=args.configs, n_test=args.test, n_candidates=args.candidates,
                          design=args.design, methods=methods, seed=args.seed,
                          noisy=not args.no_noisy, sigma_pos_mm=sp, sigma_rot_rad=sr,
                          noisy_configs=noisy_n, limit_deg=args.limit_deg)


def cmd_paper_sim(args) -> int:
    from calib.utils.outputs import prepare_output_dir
    from elastocal.papersim import format_table, run_paper_sim, write_outputs

    prepare_output_dir(args.out, "paper-sim")
    cfg = _paper_sim_config(args)
    argv = sys.argv[1:]
    tail = argv[argv.index("paper-sim") + 1:] if "paper-sim" in argv else []
    command = ("elastocal paper-sim " + " ".join(tail)).strip()
    res = run_paper_sim(cfg, progress=not args.quiet)
    paths = write_outputs(res, args.out, command=command)
    print_unless_quiet(args, format_table(res))
    if res["design"]["design"] != "detmax":
        print_unless_quiet(args, f"note: configurations chosen as '{res['design']['design']}'")
    print_unless_quiet(args, f"\n{res['elapsed_s']:.1f} s; wrote " + ", ".join(str(p) for p in paths))
    return 0
