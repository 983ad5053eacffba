"""Import pose measurements in a measuring frame (docs/points.md, "Pose rows in a measuring
frame").

- :func:`read_figaroh_poses`: FIGAROH's eye-in-hand files (``x1, y1, z1`` in m and
  ``phix1, phiy1, phiz1`` in rad: the camera's pose in the board frame, roll-pitch-yaw as
  Pinocchio composes it, ``R = Rz(phiz) Ry(phiy) Rx(phix)``; then one column per robot
  joint, rad, m for a prismatic joint).
- the motion-capture body poses are in :mod:`calib.tables.mocap`.

Each row becomes a pose row with ``measuring_frame`` set: the pose of a tool frame (unknown
on the hand) in a measuring frame (unknown relative to the base).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from calib.tables.cells import parse_number
from calib.tables.posetable import PoseTable
from calib.utils import se3
from calib.utils.errors import InputError
from calib.utils.fileio import read_csv_rows

FIGAROH_POSE = ("x1", "y1", "z1", "phix1", "phiy1", "phiz1")


def joint_values(header, data, robot, path, units: dict | None = None) -> np.ndarray:
    """Joint values (n, k) in rad / mm of the columns named after ``robot``'s joints (in rad,
    prismatic in m unless ``units`` maps a joint name to a factor); InputError naming a
    missing column or a bad cell."""
    col = {h: i for i, h in enumerate(header)}
    q = np.empty((len(data), robot.k))
    for j, (name, kind) in enumerate(zip(robot.joint_names, robot.joint_types)):
        if name not in col:
            raise InputError(f"missing column for joint {j + 1} '{name}'", path=path, row=0,
                             column=name)
        f = (units or {}).get(name, 1000.0 if kind == "prismatic" else 1.0)
        for r, line in enumerate(data, start=1):
            q[r - 1, j] = parse_number(line[col[name]], path, r, name) * f
    return q


def read_figaroh_poses(path, robot) -> PoseTable:
    """A FIGAROH eye-in-hand calibration file as measuring-frame pose rows (module
    docstring); config ids are the 1-based row numbers, ``seq`` the row order."""
    path = Path(path)
    header, data = read_csv_rows(path, "pose file")
    if not data:
        raise InputError("no data rows", path=path)
    col = {h: i for i, h in enumerate(header)}
    missing = [c for c in FIGAROH_POSE if c not in col]
    if missing:
        raise InputError("missing column", path=path, row=0, column=missing[0])
    v = np.array([[parse_number(line[col[c]], path, r, c) for c in FIGAROH_POSE]
                  for r, line in enumerate(data, start=1)])
    for r, line in enumerate(data, start=1):
        if len(line) != len(header):
            raise InputError(f"has {len(line)} fields, header has {len(header)}", path=path, row=r)
    R = Rotation.from_euler("xyz", v[:, 3:]).as_matrix()  # extrinsic x, y, z = Rz Ry Rx
    n = len(data)
    return PoseTable(config=[f"{r:03d}" for r in range(1, n + 1)], seq=np.arange(1, n + 1),
                     q_rad=joint_values(header, data, robot, path),
                     T_0_K=se3.make_T(R, 1000.0 * v[:, :3]), source=str(path),
                     point=("",) * n, measuring_frame=np.ones(n, bool))
