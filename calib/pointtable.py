"""Point tables: tool points measured by a motion-capture system or a laser tracker.

One row per configuration and measured point (documented in docs/points.md):

- ``config`` (text id) and ``seq`` (integer measurement order): the rows of one
  configuration share both, and their joint values, ``time_s`` and ``load_kg``;
- optional ``time_s`` (s) and ``load_kg`` (kg, default 0);
- the joint values, one column per robot joint, named after the joint with its unit:
  ``<joint>_deg`` or ``<joint>_rad`` for a revolute joint, ``<joint>_mm`` for a prismatic
  one, where ``<joint>`` is the robot's joint name (URDF joint name) or ``q<j>`` (1-based);
- ``point``: the id of the tool point (a marker of a rigid body on the hand, an SMR nest);
- ``x_mm, y_mm, z_mm``: the measured point in the measuring frame (the tracker's or the
  motion-capture system's frame, whose pose relative to the robot base is unknown);
- optional ``sigma_mm``: 1-sigma of each coordinate (and ``sigma_dof``, the degrees of
  freedom of that estimate, as in a pose table).

Pose rows may be mixed in: a row with an empty ``point`` and the pose columns
``qw, qx, qy, qz`` filled is a pose of the measured frame in the *base* frame, as in a pose
table (optional ``sigma_pos_mm``, ``sigma_rot_rad``). A table without ``x_mm`` etc. is a
configurations table. Any other column is an error.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from calib.tables.cells import parse_number
from calib.tables.posetable import QUAT_NORM_TOL, PoseTable
from calib.utils import se3
from calib.utils.errors import InputError
from calib.utils.fileio import atomic_write_text, read_csv_rows

XYZ = ("x_mm", "y_mm", "z_mm")
QUAT = ("qw", "qx", "qy", "qz")
OPTIONAL = ("time_s", "load_kg", "sigma_mm", "sigma_pos_mm", "sigma_rot_rad", "sigma_dof")


def joint_column_names(robot) -> list[str]:
    """The joint columns this module writes: ``<joint>_deg`` / ``<joint>_mm`` (``robot``:
    anything with ``joint_names`` and ``joint_types``)."""
    return [f"{n}_mm" if t == "prismatic" else f"{n}_deg"
            for n, t in zip(robot.joint_names, robot.joint_types)]


def _joint_columns(header, robot, path) -> list[tuple[str, float]]:
    """(column, factor to rad or mm) of every joint, in joint order."""
    out = []
    present = set(header)
    for j, (name, kind) in enumerate(zip(robot.joint_names, robot.joint_types), start=1):
        stems = [name] if name == f"q{j}" else [name, f"q{j}"]
        units = {"mm": 1.0} if kind == "prismatic" else {"deg": math.pi / 180.0, "rad": 1.0}
        found = [(f"{s}_{u}", f) for s in stems for u, f in units.items() if f"{s}_{u}" in present]
        wrong = [f"{s}_{u}" for s in stems for u in ("deg", "rad", "mm")
                 if u not in units and f"{s}_{u}" in present]
        if wrong:
            need = "in mm (_mm)" if kind == "prismatic" else "in _deg or _rad"
            raise InputError(f"joint {j} '{name}' is {kind}: give its value {need}",
                             path=path, row=0, column=wrong[0])
        if len(found) > 1:
            raise InputError(f"joint {j} '{name}' has several columns "
                             f"({', '.join(c for c, _ in found)})", path=path, row=0)
        if not found:
            unit = "mm" if kind == "prismatic" else "deg"
            raise InputError(f"missing column for joint {j} (expected {name}_{unit} or "
                             f"q{j}_{unit})", path=path, row=0)
        out.append(found[0])
    return out


def _check_header(header, joint_cols, path) -> None:
    if len(set(header)) != len(header):
        dup = sorted({h for h in header if header.count(h) > 1})
        raise InputError(f"duplicate column(s) {dup}", path=path, row=0)
    for req in ("config", "seq"):
        if req not in header:
            raise InputError("missing column", path=path, row=0, column=req)
    for group in (XYZ, QUAT):
        there = [c for c in group if c in header]
        if there and len(there) != len(group):
            miss = [c for c in group if c not in header][0]
            raise InputError("missing column", path=path, row=0, column=miss)
    if any(c in header for c in QUAT) and "x_mm" not in header:
        raise InputError("pose columns qw..qz need x_mm, y_mm, z_mm", path=path, row=0)
    known = {"config", "seq", "point", *XYZ, *QUAT, *OPTIONAL, *(c for c, _ in joint_cols)}
    extra = [h for h in header if h not in known]
    if extra:
        raise InputError(f"unknown column (known: config, seq, point, x_mm, y_mm, z_mm, "
                         f"qw..qz, joint columns, {', '.join(OPTIONAL)})",
                         path=path, row=0, column=extra[0])


def read_point_table(path, robot, require_measurements: bool = True) -> PoseTable:
    """Read a point table (see the module docstring) for ``robot``.

    Returns a :class:`PoseTable` with one row per table row: point rows (``point`` id set,
    ``T_0_K`` translation = the measured point), pose rows, or, without measurement
    columns, a configurations table. Raises :class:`InputError` naming the file, row
    (1-based data row, header = row 0) and column for every problem.
    """
    path = Path(path)
    header, data = read_csv_rows(path, "point table")
    joint_cols = _joint_columns(header, robot, path)
    _check_header(header, joint_cols, path)
    if not data:
        raise InputError("no data rows", path=path)
    measured = "x_mm" in header
    if require_measurements and not measured:
        raise InputError("missing column (a point table needs x_mm, y_mm, z_mm)", path=path,
                         row=0, column="x_mm")
    col = {h: i for i, h in enumerate(header)}
    rows = [_parse_row(line, col, joint_cols, r, path, len(header))
            for r, line in enumerate(data, start=1)]
    if measured:
        for r, row in enumerate(rows, start=1):
            if row["kind"] is None:
                raise InputError("row measures nothing: give a point id (or a pose in qw..qz)",
                                 path=path, row=r, column="point")
    _check_configurations(rows, path)
    return _table(rows, measured, path)


def _cell(line, col, name) -> str:
    return line[col[name]].strip() if name in col else ""


def _parse_row(line, col, joint_cols, r: int, path, width: int) -> dict:
    """One row: ids, joint values (rad, mm), optional columns, and its measurement."""
    if len(line) != width:
        raise InputError(f"has {len(line)} fields, header has {width}", path=path, row=r)
    cid = _cell(line, col, "config")
    if not cid:
        raise InputError("empty config id", path=path, row=r, column="config")
    s = _cell(line, col, "seq")
    try:
        seq = int(s)
    except ValueError:
        raise InputError(f"'{s}' is not an integer", path=path, row=r, column="seq") from None
    q = [parse_number(line[col[c]], path, r, c) * f for c, f in joint_cols]
    opt = {c: parse_number(line[col[c]], path, r, c) for c in OPTIONAL
           if c in col and _cell(line, col, c) != ""}
    for c in ("sigma_mm", "sigma_pos_mm", "sigma_rot_rad", "sigma_dof"):
        if c in opt and not opt[c] > 0:
            raise InputError("uncertainty must be positive", path=path, row=r, column=c)
    if opt.get("load_kg", 0.0) < 0:
        raise InputError("negative load", path=path, row=r, column="load_kg")
    point = _cell(line, col, "point")
    row = {"config": cid, "seq": seq, "q": q, "opt": opt, "point": point, "kind": None}
    if "x_mm" not in col:
        return row
    quat_given = any(_cell(line, col, c) for c in QUAT)
    if point and quat_given:
        raise InputError("a point row must leave qw..qz empty", path=path, row=r, column="qw")
    if not point and not quat_given:
        return row
    row["xyz"] = [parse_number(line[col[c]], path, r, c) for c in XYZ]
    row["kind"] = "point" if point else "pose"
    if quat_given:
        quat = np.array([parse_number(line[col[c]], path, r, c) for c in QUAT])
        nq = np.linalg.norm(quat)
        if abs(nq - 1.0) > QUAT_NORM_TOL:
            raise InputError(f"quaternion (qw, qx, qy, qz) has norm {nq:.9g}, expected 1",
                             path=path, row=r, column="qw")
        row["quat"] = quat / nq
    return row


def _check_configurations(rows, path) -> None:
    """Rows of one configuration agree; (config, point) and seq <-> config are unique."""
    first: dict = {}
    seq_of: dict = {}
    seen: dict = {}
    for r, row in enumerate(rows, start=1):
        cid = row["config"]
        if cid in first:
            r0, ref = first[cid]
            for key in ("seq", "q"):
                if row[key] != ref[key]:
                    raise InputError(f"config '{cid}': its {'joint values' if key == 'q' else key}"
                                     f" differ from row {r0}", path=path, row=r,
                                     column=None if key == "q" else key)
            for key in ("time_s", "load_kg"):
                if row["opt"].get(key) != ref["opt"].get(key):
                    raise InputError(f"config '{cid}': {key} differs from row {r0}", path=path,
                                     row=r, column=key)
        else:
            first[cid] = (r, row)
            if row["seq"] in seq_of:
                raise InputError(f"seq {row['seq']} is also config '{seq_of[row['seq']]}'",
                                 path=path, row=r, column="seq")
            seq_of[row["seq"]] = cid
        key = (cid, row["point"] if row["kind"] == "point" else "<pose>")
        if row["kind"] is not None and key in seen:
            what = f"point '{row['point']}'" if row["kind"] == "point" else "a pose"
            raise InputError(f"config '{cid}' has {what} twice (also row {seen[key]})",
                             path=path, row=r, column="point")
        seen[key] = r


def _table(rows, measured: bool, path) -> PoseTable:
    n = len(rows)

    def optional(name):
        vals = [row["opt"].get(name) for row in rows]
        return None if all(v is None for v in vals) else vals

    for name in ("time_s",):
        vals = optional(name)
        if vals is not None and any(v is None for v in vals):
            r = vals.index(None) + 1
            raise InputError("empty value", path=path, row=r, column=name)
    T = None
    sigma_pos = sigma_rot = None
    if measured:
        T = np.tile(np.eye(4), (n, 1, 1))
        for i, row in enumerate(rows):
            T[i, :3, 3] = row["xyz"]
            if "quat" in row:
                T[i, :3, :3] = se3.matrix_from_quat_wxyz(row["quat"])
        sigma_pos = _row_sigmas(rows, path)
        rot = optional("sigma_rot_rad")
        if rot is not None:
            sigma_rot = [1.0 if v is None else v for v in rot]
    dof = optional("sigma_dof") if sigma_pos is not None else None
    load = optional("load_kg")
    return PoseTable(
        config=tuple(row["config"] for row in rows),
        seq=np.array([row["seq"] for row in rows], dtype=np.int64),
        q_rad=np.array([row["q"] for row in rows], dtype=float),
        load_kg=None if load is None else [0.0 if v is None else v for v in load],
        time_s=optional("time_s"),
        T_0_K=T,
        sigma_pos_mm=sigma_pos,
        sigma_rot_rad=sigma_rot,
        sigma_dof=None if dof is None else [np.inf if v is None else v for v in dof],
        source=str(path),
        point=tuple(row["point"] if row["kind"] == "point" or not measured else ""
                    for row in rows),
    )


def _row_sigmas(rows, path):
    """Position 1-sigma per row: ``sigma_mm`` of point rows, ``sigma_pos_mm`` of pose rows;
    None when the table gives none; an error when only some rows have one."""
    vals = [row["opt"].get("sigma_mm" if row["kind"] == "point" else "sigma_pos_mm")
            for row in rows]
    if all(v is None for v in vals):
        return None
    if any(v is None for v in vals):
        r = vals.index(None) + 1
        col = "sigma_mm" if rows[r - 1]["kind"] == "point" else "sigma_pos_mm"
        raise InputError("empty uncertainty (give it for every row or none)", path=path, row=r,
                         column=col)
    return vals


def point_table_text(table: PoseTable, robot, with_measurements: bool | None = None) -> str:
    """CSV text of a point table (joint values 12 decimals in deg / mm, points 9);
    ``robot``: anything with ``joint_names`` and ``joint_types``."""
    measured = table.has_poses if with_measurements is None else with_measurements
    header = ["config", "seq", "load_kg"] + (["time_s"] if table.time_s is not None else [])
    header += joint_column_names(robot) + ["point"]
    poses = measured and bool(np.any(~table.is_point))
    if measured:
        header += list(XYZ) + (list(QUAT) if poses else [])
        if table.sigma_pos_mm is not None:
            header.append("sigma_mm")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    prismatic = np.array([t == "prismatic" for t in robot.joint_types])
    q_out = np.where(prismatic, table.q_rad, np.degrees(table.q_rad))
    points = table.point or ("",) * table.n
    for i in range(table.n):
        row = [table.config[i], int(table.seq[i]), f"{table.load_kg[i]:.6f}"]
        if table.time_s is not None:
            row.append(f"{table.time_s[i]:.6f}")
        row += [f"{v:.12f}" for v in q_out[i]] + [points[i]]
        if measured:
            row += [f"{v:.9f}" for v in table.T_0_K[i, :3, 3]]
            if poses:
                quat = se3.quat_wxyz_from_matrix(table.T_0_K[i, :3, :3])
                row += [""] * 4 if points[i] else [f"{v:.12f}" for v in quat]
            if table.sigma_pos_mm is not None:
                row.append(f"{table.sigma_pos_mm[i]:.6g}")
        w.writerow(row)
    return buf.getvalue()


def write_point_table(path, table: PoseTable, robot) -> Path:
    """Write ``table`` as a point table atomically."""
    return atomic_write_text(path, point_table_text(table, robot))
