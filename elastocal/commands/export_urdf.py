"""``elastocal export-urdf``: write the calibrated geometry into a copy of the URDF.

The command only parses arguments and calls the public API; heavy modules are imported
inside the functions, so that ``elastocal --help`` starts fast.
"""

from __future__ import annotations

from pathlib import Path

from elastocal.commands.options import print_unless_quiet


def register(sub) -> None:
    p = sub.add_parser(
        "export-urdf", help="write the calibrated geometry into a copy of the URDF",
        description="Write the calibrated rigid geometry (every placement error and the joint "
        "zero offsets) of a model calibrated on a URDF robot into a copy of that URDF: the "
        "moving joints' <origin> elements change, nothing else. The measuring frame's "
        "registration and the tool points are not robot geometry and are not written.")
    p.add_argument("--model", required=True, type=Path, metavar="DIR/model.json",
                   help="model.json from calibrate (robot given as URDF)")
    p.add_argument("--out", required=True, type=Path, metavar="calibrated.urdf",
                   help="the URDF to write")
    p.set_defaults(func=cmd_export_urdf)


def cmd_export_urdf(args) -> int:
    from calib.calibration import Calibration
    from calib.robot.urdf_export import export_urdf
    from calib.utils.errors import InputError
    from calib.utils.fileio import atomic_write_text

    if args.out.is_dir():
        raise InputError("--out is a folder; give the URDF file to write", path=args.out)
    cal = Calibration.load(args.model)
    text, summary = export_urdf(cal.model, cal.params)
    src = cal.robot.source.get("path", "")
    if src and Path(src).exists() and args.out.resolve() == Path(src).resolve():
        raise InputError("--out is the model's own URDF; give another name", path=args.out)
    atomic_write_text(args.out, text)
    print_unless_quiet(args, f"wrote {args.out}: origins of {len(summary['changed'])} joints corrected "
                 f"({', '.join(summary['changed'])})")
    if summary["left_out"]:
        print_unless_quiet(args, "not expressible in a URDF, left out: " + ", ".join(summary["left_out"]))
    return 0
