"""Command-line inputs shared by the calibration commands: the robot (robot.toml or a URDF
chain) and the measurements (pose table or point table)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_robot_options(p: argparse.ArgumentParser, required: bool = True) -> None:
    p.add_argument("--robot", required=required, type=Path, metavar="robot.toml|arm.urdf",
                   help="nominal robot: robot.toml, or a URDF file (.urdf)")
    p.add_argument("--base", default=None, metavar="LINK",
                   help="URDF: base link of the chain (default: the root link)")
    p.add_argument("--tip", default=None, metavar="LINK",
                   help="URDF: tip link of the chain, the measured frame (default: the one leaf "
                        "link; refused with the candidates when there are several)")


def add_measurement_options(p: argparse.ArgumentParser, required: bool = True) -> None:
    g = p.add_mutually_exclusive_group(required=required)
    g.add_argument("--poses", type=Path, default=None, metavar="poses.csv",
                   help="pose table (CSV)")
    g.add_argument("--points", type=Path, default=None, metavar="points.csv",
                   help="point table (CSV, docs/points.md): measured tool points, pose rows "
                        "may be mixed in")
    p.add_argument("--point-ids", default=None, metavar="ID[,ID...]",
                   help="use only these tool points of the point table (default: all)")


def robot_from_args(args):
    """The robot of ``--robot`` (with ``--base``/``--tip`` for a URDF)."""
    from calib.robot.urdf_convert import load_robot_description

    return load_robot_description(args.robot, getattr(args, "base", None),
                                  getattr(args, "tip", None))
