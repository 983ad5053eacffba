"""``elastocal multiload``: combine models identified at several payloads.

The command only parses arguments and calls the public API; heavy modules are imported
inside the functions, so that ``elastocal --help`` starts fast.
"""

from __future__ import annotations

from pathlib import Path

from elastocal.commands.options import print_unless_quiet


def register(sub) -> None:
    p = sub.add_parser(
        "multiload", help="combine models identified at several payloads",
        description="Combine model.json files identified at one payload each into a "
        "multi-load model: load-independent parameters (z0, d_alpha, d_a, d_d) averaged, "
        "elastic ones interpolated linearly in the tool mass (paper Step 5, eq. 26).")
    p.add_argument("--models", required=True, nargs="+", type=Path,
                   help="model.json files, one per payload")
    p.add_argument("--out", required=True, type=Path, help="multi-load model to write (JSON)")
    p.set_defaults(func=cmd_multiload)


def cmd_multiload(args) -> int:
    from calib.calibration import Calibration
    from calib.design.multiload import MultiLoadCalibration
    from calib.utils.errors import InputError
    from calib.utils.outputs import check_output_file

    if len(args.models) < 2:
        raise InputError("--models: give at least two model.json files, one per payload (a "
                         "single model is already the model of its payload)")
    check_output_file(args.out, args.models)
    cals = [Calibration.load(p) for p in args.models]
    ml = MultiLoadCalibration.from_calibrations(cals)
    ml.save(args.out)
    print_unless_quiet(args, f"{ml.describe()}\nwrote {args.out}")
    return 0
