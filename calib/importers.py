"""Import point measurements from common exports into the point-table format.

Two layouts, both "wide" (one row per configuration, every point's coordinates in columns):

- ``figaroh``: FIGAROH's calibration files as they are: points ``x1,y1,z1 .. xN,yN,zN``
  in metres become point ids ``1..N`` in mm; every column named after a joint of the URDF
  is a joint value in FIGAROH's units (m for prismatic joints, rad for revolute ones) and
  keeps its name; ``t_start_robot`` becomes ``time_s``; ``t_end_robot``, ``shipped_row`` and
  ``marker_std_mm`` are FIGAROH's bookkeeping and are left out; row order is ``seq``.
- ``wide``: any such CSV, with the point and joint columns and their units named by the
  caller (:class:`WideLayout`).

Every problem is one :class:`~calib.utils.errors.InputError` naming the file, row and column: a
missing or unknown column, a non-number or NaN (or, with ``skip_nan``, the row is left out
and counted), and units that cannot be right -- angles beyond one turn (2 pi rad, 360 deg),
joint values far outside the robot's limits, points 1000 times off (a cloud smaller than
5 mm or larger than 100 m).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calib.tables.posetable import PoseTable
from calib.utils import se3
from calib.utils.errors import InputError
from calib.utils.fileio import read_csv_rows

FORMATS = ("figaroh", "wide")
LENGTH_UNITS = {"m": 1000.0, "mm": 1.0}
ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}
FIGAROH_IGNORED = ("t_end_robot", "shipped_row", "marker_std_mm")
FIGAROH_TIME = "t_start_robot"
_FIGAROH_POINT = re.compile(r"^([xyz])(\d+)$")
#: a point cloud smaller than this (mm) or larger than MAX_CLOUD_MM is 1000x off
MIN_CLOUD_MM, MAX_CLOUD_MM = 5.0, 1e5
#: joint values beyond the limits by more than this fraction of the range: wrong unit
LIMIT_SLACK = 0.5


@dataclass(frozen=True)
class WideLayout:
    """Columns of a wide CSV.

    points : ``[(point id, (x column, y column, z column)), ...]``
    point_unit : "m" or "mm"
    joints : ``[(joint name, column, unit), ...]`` with unit m, mm (prismatic) or rad, deg
    config_column, time_column : optional column names (default: the row number; no time)
    ignored : columns present in the file that are deliberately not read
    """

    points: tuple
    point_unit: str = "mm"
    joints: tuple = ()
    config_column: str | None = None
    time_column: str | None = None
    ignored: tuple = field(default_factory=tuple)

    @property
    def joint_types(self) -> tuple[str, ...]:
        return tuple("prismatic" if u in LENGTH_UNITS else "revolute" for _, _, u in self.joints)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(n for n, _, _ in self.joints)


def figaroh_layout(path, urdf_model) -> WideLayout:
    """The layout of a FIGAROH calibration file, its joints typed by the URDF's joints."""
    header, _ = read_csv_rows(path, "FIGAROH file")
    joints_by_name = urdf_model.joints
    points: dict = {}
    joints, ignored = [], []
    for h in header:
        m = _FIGAROH_POINT.match(h)
        if m:
            points.setdefault(m.group(2), {})[m.group(1)] = h
        elif h in joints_by_name and joints_by_name[h].moving:
            joints.append((h, h, "m" if joints_by_name[h].type == "prismatic" else "rad"))
        elif h in FIGAROH_IGNORED or h == FIGAROH_TIME:
            ignored.append(h)
        else:
            raise InputError(f"unknown column: not x<N>/y<N>/z<N>, not a moving joint of "
                             f"{urdf_model.path}, not {', '.join((FIGAROH_TIME,) + FIGAROH_IGNORED)}",
                             path=path, row=0, column=h)
    if not points:
        raise InputError("no point columns x1, y1, z1", path=path, row=0)
    if not joints:
        raise InputError(f"no column is a joint of {urdf_model.path}", path=path, row=0)
    out = []
    for pid in sorted(points, key=int):
        cols = points[pid]
        missing = [c for c in "xyz" if c not in cols]
        if missing:
            raise InputError("missing column", path=path, row=0, column=f"{missing[0]}{pid}")
        out.append((pid, (cols["x"], cols["y"], cols["z"])))
    return WideLayout(points=tuple(out), point_unit="m", joints=tuple(joints),
                      time_column=FIGAROH_TIME if FIGAROH_TIME in header else None,
                      ignored=tuple(h for h in ignored if h != FIGAROH_TIME))


def _check_layout(layout: WideLayout, header, path) -> None:
    if layout.point_unit not in LENGTH_UNITS:
        raise InputError(f"point unit must be m or mm, got {layout.point_unit!r}")
    if not layout.points:
        raise InputError("no point columns given")
    for name, _, unit in layout.joints:
        if unit not in LENGTH_UNITS and unit not in ANGLE_UNITS:
            raise InputError(f"joint '{name}': unit must be m, mm, rad or deg, got {unit!r}")
    wanted = [c for _, cols in layout.points for c in cols] + [c for _, c, _ in layout.joints]
    wanted += [c for c in (layout.config_column, layout.time_column) if c]
    for c in wanted:
        if c not in header:
            raise InputError("missing column", path=path, row=0, column=c)
    dup = sorted({c for c in wanted if wanted.count(c) > 1})
    if dup:
        raise InputError(f"column '{dup[0]}' is named for two quantities", path=path, row=0)


def read_wide(path, layout: WideLayout, skip_nan: bool = False, limits=None):
    """``(PoseTable of point rows, layout, rows skipped)`` from a wide CSV.

    ``limits``: ``{joint name: (lower, upper)}`` in rad / mm (from a robot), to catch joint
    values in the wrong unit. Rows with a NaN are an error, or with ``skip_nan`` left out.
    """
    path = Path(path)
    header, data = read_csv_rows(path, "table")
    _check_layout(layout, header, path)
    if not data:
        raise InputError("no data rows", path=path)
    col = {h: i for i, h in enumerate(header)}
    numeric = [c for _, cols in layout.points for c in cols] + [c for _, c, _ in layout.joints]
    numeric += [layout.time_column] if layout.time_column else []
    values, kept = [], []
    for r, line in enumerate(data, start=1):
        if len(line) != len(header):
            raise InputError(f"has {len(line)} fields, header has {len(header)}", path=path, row=r)
        row = [_number(line[col[c]], path, r, c) for c in numeric]
        bad = [c for c, v in zip(numeric, row) if not math.isfinite(v)]
        if bad:
            if skip_nan:
                continue
            raise InputError(f"value is {line[col[bad[0]]].strip() or 'empty'} (must be finite; "
                             "--skip-nan leaves such rows out)", path=path, row=r, column=bad[0])
        values.append(row)
        kept.append(r)
    if not values:
        raise InputError("every row has a NaN", path=path)
    V = np.array(values)
    table = _points_table(path, layout, V, kept, data, col)
    _check_units(path, layout, V, limits)
    return table, layout, len(data) - len(kept)


def _number(text: str, path, r: int, c: str) -> float:
    t = text.strip()
    if t == "" or t.lower() in ("nan", "-nan", "+nan"):
        return math.nan
    try:
        return float(t)
    except ValueError:
        raise InputError(f"'{t}' is not a number", path=path, row=r, column=c) from None


def _points_table(path, layout, V, kept, lines, col) -> PoseTable:
    """The point rows: every kept row once per point."""
    n_pts = len(layout.points)
    scale = LENGTH_UNITS[layout.point_unit]
    xyz = V[:, : 3 * n_pts].reshape(-1, n_pts, 3) * scale
    q = np.column_stack([V[:, 3 * n_pts + j] * (LENGTH_UNITS.get(u) or ANGLE_UNITS[u])
                         for j, (_, _, u) in enumerate(layout.joints)]) if layout.joints else \
        np.zeros((len(kept), 0))
    if layout.config_column:
        ids = [lines[r - 1][col[layout.config_column]].strip() or f"{r:03d}" for r in kept]
    else:
        ids = [f"{r:03d}" for r in kept]
    if len(set(ids)) != len(ids):
        raise InputError("duplicate config id", path=path, column=layout.config_column)
    time_s = V[:, -1] if layout.time_column else None
    idx = np.repeat(np.arange(len(kept)), n_pts)
    return PoseTable(
        config=[ids[i] for i in idx], seq=np.array(kept)[idx], q_rad=q[idx],
        time_s=None if time_s is None else time_s[idx],
        T_0_K=se3.make_T(None, xyz.reshape(-1, 3)), source=str(path),
        point=tuple(pid for _ in kept for pid, _ in layout.points))


def _check_units(path, layout, V, limits) -> None:
    """Units that cannot be right: angles beyond a turn, joints far off their limits, a
    point cloud 1000x too small or too large."""
    n_pts = len(layout.points)
    for j, (name, column, unit) in enumerate(layout.joints):
        v = V[:, 3 * n_pts + j]
        worst = float(np.abs(v).max())
        if unit == "rad" and worst > 2 * math.pi:
            raise InputError(f"joint '{name}' in rad reaches {worst:.4g}, beyond 2 pi: degrees?",
                             path=path, column=column)
        if unit == "deg" and worst > 360.0:
            raise InputError(f"joint '{name}' in deg reaches {worst:.4g}, beyond 2 pi (360 deg)",
                             path=path, column=column)
        if limits and name in limits:
            lo, hi = limits[name]
            x = v * (LENGTH_UNITS.get(unit) or ANGLE_UNITS[unit])
            slack = LIMIT_SLACK * (hi - lo)
            if x.min() < lo - slack or x.max() > hi + slack:
                shown = "mm" if unit in LENGTH_UNITS else "rad"
                raise InputError(f"joint '{name}' spans {x.min():.4g}..{x.max():.4g} {shown}, far "
                                 f"outside its limits {lo:.4g}..{hi:.4g}: is its unit {unit}?",
                                 path=path, column=column)
    xyz = V[:, : 3 * n_pts].reshape(-1, 3) * LENGTH_UNITS[layout.point_unit]
    span = float(np.linalg.norm(xyz.max(axis=0) - xyz.min(axis=0)))
    if not MIN_CLOUD_MM <= span <= MAX_CLOUD_MM:
        hint = "metres given as mm" if span < MIN_CLOUD_MM else "mm given as metres"
        raise InputError(f"the points span {span:.4g} mm: 1000x off ({hint})? "
                         f"(point unit {layout.point_unit})", path=path,
                         column=layout.points[0][1][0])


def parse_point_columns(items, path=None) -> tuple:
    """``["BL=x1,y1,z1", ...]`` -> ``(("BL", ("x1", "y1", "z1")), ...)``."""
    out = []
    for item in items or ():
        pid, sep, cols = item.partition("=")
        parts = [c.strip() for c in cols.split(",")]
        if not sep or not pid.strip() or len(parts) != 3 or not all(parts):
            raise InputError(f"--point '{item}': expected ID=XCOL,YCOL,ZCOL")
        out.append((pid.strip(), tuple(parts)))
    return tuple(out)


def parse_joint_columns(items) -> tuple:
    """``["arm_1_joint=a1:rad", "torso:m", ...]`` -> ``((name, column, unit), ...)``."""
    out = []
    for item in items or ():
        left, sep, unit = item.rpartition(":")
        name, eq, column = left.partition("=")
        column = column if eq else name
        if not sep or not name.strip() or not column.strip():
            raise InputError(f"--joint '{item}': expected NAME[=COLUMN]:UNIT (unit m, mm, rad, deg)")
        out.append((name.strip(), column.strip(), unit.strip()))
    return tuple(out)


def read_figaroh(path, urdf_model, skip_nan: bool = False) -> PoseTable:
    """A FIGAROH calibration file as a point table (see the module docstring)."""
    return read_wide(path, figaroh_layout(path, urdf_model), skip_nan=skip_nan,
                     limits={j.name: (j.lower, j.upper) for j in urdf_model.joints.values()
                             if j.moving})[0]
