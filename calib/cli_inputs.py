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


def uses_urdf_tables(robot) -> bool:
    """Whether tables of ``robot`` name joints by the robot (URDF, prismatic joints) rather
    than ``q<j>_deg`` only: then they are read by :mod:`calib.tables.pointtable`."""
    return robot.source is not None or bool(robot.prismatic.any())


def read_measurements(robot, poses=None, points=None, point_ids=None, require: bool = True,
                      configs=None):
    """The table of ``--poses``, ``--points`` or ``--configs`` for ``robot``.

    Pose tables of robot.toml robots are read as DESIGN.md fixes them; tables of URDF
    robots and point tables by :func:`calib.tables.pointtable.read_point_table` (joint columns by
    name or ``q<j>``). ``point_ids`` (comma-separated) keeps only those tool points.
    """
    import numpy as np

    from calib.tables.pointtable import read_point_table
    from calib.tables.posetable import read_pose_table
    from calib.utils.errors import InputError

    path = points or poses or configs
    if points is not None or uses_urdf_tables(robot):
        table = read_point_table(path, robot, require_measurements=require)
    else:
        table = read_pose_table(path, k=robot.k, require_poses=True if require else False)
    if point_ids:
        wanted = [s.strip() for s in str(point_ids).split(",") if s.strip()]
        have = sorted({p for p in (table.point or ()) if p})
        missing = [w for w in wanted if w not in have]
        if missing:
            raise InputError(f"--point-ids: no point '{missing[0]}' in the table "
                             f"(points: {', '.join(have) or 'none'})", path=path)
        keep = np.array([(not p) or p in wanted for p in (table.point or ("",) * table.n)])
        table = table.subset(np.flatnonzero(keep))
    return table
