"""The tables of one robot: which reader reads them and which writer writes them.

Pose tables of robot.toml robots are read as docs/DATASET.md fixes them (``q<j>_deg``
columns); tables of URDF robots (joints by name, prismatic joints) and point tables by
:func:`calib.tables.pointtable.read_point_table`.
"""

from __future__ import annotations


def uses_urdf_tables(robot) -> bool:
    """Whether tables of ``robot`` name joints by the robot (URDF, prismatic joints) rather
    than ``q<j>_deg`` only: then they are read by :mod:`calib.tables.pointtable`."""
    return robot.source is not None or bool(robot.prismatic.any())


def read_measurements(robot, poses=None, points=None, point_ids=None, require: bool = True,
                      configs=None):
    """The pose table ``poses``, point table ``points`` or configurations table ``configs``
    (one of them, a path) of ``robot``, read by the reader that fits (module docstring).

    ``point_ids`` (comma-separated) keeps only those tool points; ``require=False`` reads a
    table without measurements (configurations only).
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


def write_configurations(path, table, robot) -> None:
    """Write a configurations table of ``robot`` in the format its readers expect: a point
    table (joints by name) for URDF robots, else a pose table (``q<j>_deg``)."""
    if uses_urdf_tables(robot):
        from calib.tables.pointtable import write_point_table

        write_point_table(path, table, robot)
    else:
        from calib.tables.posetable import write_pose_table

        write_pose_table(path, table)


def is_real_robot_set(robot, table) -> bool:
    """Whether ``table`` of ``robot`` is a real-robot set in the URDF world: a point table
    (motion capture, tracker), or any table of a URDF robot."""
    return table.point is not None or uses_urdf_tables(robot)
