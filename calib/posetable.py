"""Pose tables and configuration tables (CSV), in the format fixed by DESIGN.md.

Columns, one row per configuration:
``config`` (text id), ``seq`` (integer measurement order), optional ``time_s`` and
``load_kg`` (default 0), ``q1_deg ... qK_deg`` (commanded joint angles) and, in a pose
table, ``x_mm, y_mm, z_mm, qw, qx, qy, qz`` (pose of the measured frame in the base frame,
unit quaternion, scalar first). Optional per-row uncertainty columns ``sigma_pos_mm`` and
``sigma_rot_rad`` (1-sigma per component) are read when present, and ``sigma_dof``: the
degrees of freedom behind each row's sigmas when they are estimated (a spread of N frames
over three components: ``3 (N - 1)``), which the model lab uses for the uncertainty of its
noise floor. A configurations table is
the same without the pose columns. Any other column is an error (it is most often a typo).
"""

from __future__ import annotations

import csv
import io
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from calib.tables.cells import (
    check_width,
    parse_integer,
    parse_number,
    parse_numbers,
    require_columns,
)
from calib.utils import se3
from calib.utils.errors import InputError
from calib.utils.fileio import atomic_write_text, read_csv_rows

POSE_COLUMNS = ("x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz")
OPTIONAL_COLUMNS = ("time_s", "load_kg", "sigma_pos_mm", "sigma_rot_rad", "sigma_dof")
SIGMA_COLUMNS = ("sigma_pos_mm", "sigma_rot_rad", "sigma_dof")
_Q_RE = re.compile(r"^q(\d+)_deg$")
#: accepted deviation of a quaternion's norm from 1 (it is normalised then). A quaternion
#: written with 5 decimals is off by at most 2 * 0.5e-5 = 1e-5 (10x margin); one off by
#: more than 1e-4 is not rounding but a wrong cell
QUAT_NORM_TOL = 1e-4


@dataclass(frozen=True)
class PoseTable:
    """Configurations (and optionally their measured poses) of one data set.

    Attributes
    ----------
    config : tuple of str, (n,)
    seq : ndarray (n,) int, measurement order
    q_rad : ndarray (n, k), commanded joint angles
    load_kg : ndarray (n,)
    time_s : ndarray (n,) or None
    T_0_K : ndarray (n, 4, 4) or None, measured pose of the measured frame (mm)
    sigma_pos_mm, sigma_rot_rad : ndarray (n,) or None, per-row measurement 1-sigma
    sigma_dof : ndarray (n,) or None, degrees of freedom of each row's estimated sigmas
        (None: not stated; the sigmas are then taken as exact)
    source : str, where the table came from (for messages)
    point : tuple of str (n,) or None: for a point table (:mod:`calib.tables.pointtable`) the id
        of the tool point each row measures ("" for a pose row). A point row's ``T_0_K``
        holds the measured point (translation, in the measuring frame) and no rotation; its
        rotation error is not observed. Rows of one configuration share ``seq``.

    ``q_rad`` holds rad for revolute joints and mm for prismatic ones.
    """

    config: tuple[str, ...]
    seq: np.ndarray
    q_rad: np.ndarray
    load_kg: np.ndarray = None
    time_s: np.ndarray | None = None
    T_0_K: np.ndarray | None = None
    sigma_pos_mm: np.ndarray | None = None
    sigma_rot_rad: np.ndarray | None = None
    source: str = "<memory>"
    extra: dict = field(default_factory=dict)
    sigma_dof: np.ndarray | None = None
    point: tuple[str, ...] | None = None

    def __post_init__(self):
        q = np.atleast_2d(np.asarray(self.q_rad, dtype=float))
        n = q.shape[0]
        object.__setattr__(self, "q_rad", q)
        object.__setattr__(self, "config", tuple(str(c) for c in self.config))
        object.__setattr__(self, "seq", np.asarray(self.seq, dtype=np.int64).reshape(n))
        load = np.zeros(n) if self.load_kg is None else np.asarray(self.load_kg, float)
        object.__setattr__(self, "load_kg", np.broadcast_to(load, (n,)).copy())
        for f in ("time_s", *SIGMA_COLUMNS):
            v = getattr(self, f)
            if v is not None:
                object.__setattr__(self, f, np.broadcast_to(np.asarray(v, float), (n,)).copy())
        if self.T_0_K is not None:
            object.__setattr__(self, "T_0_K", np.asarray(self.T_0_K, float).reshape(n, 4, 4))
        if len(self.config) != n:
            raise ValueError(f"{len(self.config)} config ids for {n} rows")
        if self.point is not None:
            object.__setattr__(self, "point", tuple(str(c) for c in self.point))
            if len(self.point) != n:
                raise ValueError(f"{len(self.point)} point ids for {n} rows")

    @property
    def n(self) -> int:
        """Number of configurations (rows)."""
        return self.q_rad.shape[0]

    @property
    def k(self) -> int:
        """Number of joints."""
        return self.q_rad.shape[1]

    @property
    def has_poses(self) -> bool:
        return self.T_0_K is not None

    @property
    def is_point(self) -> np.ndarray:
        """Boolean (n,): rows that measure a tool point (position only)."""
        if self.point is None:
            return np.zeros(self.n, dtype=bool)
        return np.array([p != "" for p in self.point])

    @property
    def observed(self) -> np.ndarray:
        """Boolean (n, 6): which pose-error components each row measures."""
        obs = np.ones((self.n, 6), dtype=bool)
        obs[self.is_point, 3:] = False
        return obs

    @property
    def n_configurations(self) -> int:
        """Number of distinct configurations (rows that share ``seq`` are one)."""
        return int(np.unique(self.seq).size)

    def previous_commands(self) -> np.ndarray:
        """Commands (n, k) of the configuration visited before each row's: rows are visited
        in ``seq`` order (rows sharing a ``seq`` are one configuration), the first from the
        all-zero home pose."""
        order = np.argsort(self.seq, kind="stable")
        s = self.seq[order]
        first = np.r_[True, s[1:] != s[:-1]]
        group = np.cumsum(first) - 1
        q_group = self.q_rad[order][first]
        prev_group = np.vstack([np.zeros((1, self.k)), q_group[:-1]])
        out = np.empty_like(self.q_rad)
        out[order] = prev_group[group]
        return out

    def approach_direction(self) -> np.ndarray:
        """Approach direction ``sign(q_j - q_j,previous)`` per row and joint, (n, k) in {-1,0,1}
        (see :meth:`previous_commands`)."""
        return np.sign(self.q_rad - self.previous_commands())

    def subset(self, index) -> PoseTable:
        """Rows selected by a boolean mask or integer index array."""
        idx = np.arange(self.n)[index]

        def pick(v):
            return None if v is None else v[idx]

        return replace(
            self,
            config=tuple(self.config[i] for i in idx),
            seq=self.seq[idx],
            q_rad=self.q_rad[idx],
            load_kg=self.load_kg[idx],
            time_s=pick(self.time_s),
            T_0_K=pick(self.T_0_K),
            sigma_pos_mm=pick(self.sigma_pos_mm),
            sigma_rot_rad=pick(self.sigma_rot_rad),
            sigma_dof=pick(self.sigma_dof),
            extra={key: np.asarray(v)[idx] for key, v in self.extra.items()},
            point=None if self.point is None else tuple(self.point[i] for i in idx),
        )

    def with_poses(self, T_0_K: np.ndarray | None) -> PoseTable:
        """Copy with the measured poses replaced (``None`` makes a configurations table)."""
        return replace(self, T_0_K=None if T_0_K is None else np.asarray(T_0_K, float))

    def to_csv_text(self, with_poses: bool | None = None) -> str:
        """CSV text in the interchange format (angles 10 decimals, positions 9)."""
        with_poses = self.has_poses if with_poses is None else with_poses
        header = ["config", "seq", "load_kg"]
        if self.time_s is not None:
            header.append("time_s")
        header += [f"q{j + 1}_deg" for j in range(self.k)]
        if with_poses:
            header += list(POSE_COLUMNS)
        for f in SIGMA_COLUMNS:
            if getattr(self, f) is not None:
                header.append(f)
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(header)
        q_deg = np.degrees(self.q_rad)
        if with_poses:
            quat = se3.quat_wxyz_from_matrix(self.T_0_K[:, :3, :3])
            pos = self.T_0_K[:, :3, 3]
        for i in range(self.n):
            row = [self.config[i], int(self.seq[i]), f"{self.load_kg[i]:.6f}"]
            if self.time_s is not None:
                row.append(f"{self.time_s[i]:.6f}")
            row += [f"{v:.10f}" for v in q_deg[i]]
            if with_poses:
                row += [f"{v:.9f}" for v in pos[i]] + [f"{v:.12f}" for v in quat[i]]
            for f in SIGMA_COLUMNS:
                v = getattr(self, f)
                if v is not None:
                    row.append(f"{v[i]:.6g}")
            w.writerow(row)
        return buf.getvalue()


@dataclass(frozen=True)
class _Layout:
    """What the header of a pose or configurations table holds."""

    q_columns: tuple[str, ...]  # q1_deg ... qK_deg
    optional: tuple[str, ...]  # the OPTIONAL_COLUMNS present
    has_poses: bool


def _joint_columns(header, path, k) -> tuple[str, ...]:
    """The ``q1_deg ... qK_deg`` columns, checked for gaps and against ``k``."""
    qcols = {}
    for h in header:
        m = _Q_RE.match(h)
        if m:
            qcols[int(m.group(1))] = h
    kk = max(qcols) if qcols else 0
    if kk == 0:
        raise InputError("no joint columns q1_deg ... qK_deg", path=path, row=0)
    missing_q = [f"q{j}_deg" for j in range(1, kk + 1) if j not in qcols]
    if missing_q:
        raise InputError("missing column", path=path, row=0, column=missing_q[0])
    if k is not None and kk != k:
        raise InputError(
            f"table has {kk} joint columns (q1_deg..q{kk}_deg) but the robot has {k} joints",
            path=path,
            row=0,
        )
    return tuple(qcols[j] for j in range(1, kk + 1))


def _table_layout(header, path, k, require_poses, allow_pose_columns) -> _Layout:
    """Check the header: no duplicates, the required, joint and pose columns, nothing
    unknown."""
    if len(set(header)) != len(header):
        dup = sorted({h for h in header if header.count(h) > 1})
        raise InputError(f"duplicate column(s) {dup}", path=path, row=0)
    require_columns(header, ("config", "seq"), path)
    qcols = _joint_columns(header, path, k)
    has_poses = any(c in header for c in POSE_COLUMNS)
    if has_poses:
        require_columns(header, POSE_COLUMNS, path, "missing pose column")
    if require_poses and not has_poses:
        raise InputError("missing pose column", path=path, row=0, column="x_mm")
    if has_poses and not allow_pose_columns:
        raise InputError("a configurations table must not have pose columns", path=path, row=0)
    known = {"config", "seq", *qcols, *POSE_COLUMNS, *OPTIONAL_COLUMNS}
    extra = [h for h in header if h not in known]
    if extra:
        raise InputError(
            f"unknown column (known optional columns: {', '.join(OPTIONAL_COLUMNS)})",
            path=path,
            row=0,
            column=extra[0],
        )
    return _Layout(qcols, tuple(c for c in OPTIONAL_COLUMNS if c in header), has_poses)


def _check_quaternion(wxyz, path, row: int) -> None:
    nq = np.linalg.norm(wxyz)
    if abs(nq - 1.0) > QUAT_NORM_TOL:
        raise InputError(
            f"quaternion (qw, qx, qy, qz) has norm {nq:.9g}, expected 1",
            path=path,
            row=row,
            column="qw",
        )


@dataclass
class _Cells:
    """The parsed data rows of a table (filled row by row)."""

    config: list
    seq: np.ndarray
    q_deg: np.ndarray
    optional: dict
    pose: np.ndarray | None

    @classmethod
    def empty(cls, n: int, layout: _Layout) -> _Cells:
        return cls([], np.empty(n, dtype=np.int64), np.empty((n, len(layout.q_columns))),
                   {c: np.empty(n) for c in layout.optional},
                   np.empty((n, 7)) if layout.has_poses else None)

    def read_row(self, r: int, line, header, col: dict, layout: _Layout, path) -> None:
        """Parse data row ``r`` (1-based) into row ``r - 1``."""
        check_width(line, header, path, r)
        cid = line[col["config"]].strip()
        if not cid:
            raise InputError("empty config id", path=path, row=r, column="config")
        self.config.append(cid)
        self.seq[r - 1] = parse_integer(line[col["seq"]].strip(), path, r, "seq")
        self.q_deg[r - 1] = parse_numbers(line, col, layout.q_columns, path, r)
        for c, arr in self.optional.items():
            arr[r - 1] = parse_number(line[col[c]], path, r, c)
        if layout.has_poses:
            self.pose[r - 1] = parse_numbers(line, col, POSE_COLUMNS, path, r)
            _check_quaternion(self.pose[r - 1, 3:], path, r)


def _check_unique(cells: _Cells, path) -> None:
    """No ``seq`` and no config id twice."""
    n = cells.seq.size
    _, first = np.unique(cells.seq, return_index=True)
    if first.size != n:
        dup_rows = sorted(set(range(n)) - set(first.tolist()))
        r = dup_rows[0] + 1
        raise InputError(f"duplicate seq {cells.seq[r - 1]}", path=path, row=r, column="seq")
    seen = {}
    for r, cid in enumerate(cells.config, start=1):
        if cid in seen:
            raise InputError(
                f"duplicate config id '{cid}' (also row {seen[cid]})",
                path=path,
                row=r,
                column="config",
            )
        seen[cid] = r


def _check_optional_ranges(opt: dict, path) -> None:
    """Positive uncertainties, no negative load."""
    for c in SIGMA_COLUMNS:
        if c in opt and np.any(opt[c] <= 0):
            r = int(np.argmax(opt[c] <= 0)) + 1
            raise InputError("uncertainty must be positive", path=path, row=r, column=c)
    if "load_kg" in opt and np.any(opt["load_kg"] < 0):
        r = int(np.argmax(opt["load_kg"] < 0)) + 1
        raise InputError("negative load", path=path, row=r, column="load_kg")
    if "sigma_dof" in opt and "sigma_pos_mm" not in opt:
        raise InputError("sigma_dof needs the sigma_pos_mm column", path=path, row=0, column="sigma_dof")


def read_pose_table(
    path, k: int | None = None, require_poses: bool | None = True, allow_pose_columns=True
) -> PoseTable:
    """Read a pose table (``require_poses=True``), a configurations table (``False``) or either.

    ``k`` is the robot's joint count (the q columns must match it). Raises
    :class:`InputError` naming the file, row (1-based data row, header = row 0) and column
    for missing or extra columns, NaN, non-numbers, non-unit quaternions, duplicate
    ``seq`` or ``config``, and joint-count mismatches.
    """
    path = Path(path)
    header, data = read_csv_rows(path, "table")
    layout = _table_layout(header, path, k, require_poses, allow_pose_columns)
    if not data:
        raise InputError("no data rows", path=path)
    col = {h: i for i, h in enumerate(header)}
    cells = _Cells.empty(len(data), layout)
    for r, line in enumerate(data, start=1):
        cells.read_row(r, line, header, col, layout, path)
    _check_unique(cells, path)
    opt = cells.optional
    _check_optional_ranges(opt, path)
    T = None
    if layout.has_poses:
        pose = cells.pose
        quat = pose[:, 3:] / np.linalg.norm(pose[:, 3:], axis=1, keepdims=True)
        T = se3.make_T(se3.matrix_from_quat_wxyz(quat), pose[:, :3])
    return PoseTable(
        config=tuple(cells.config),
        seq=cells.seq,
        q_rad=np.radians(cells.q_deg),
        load_kg=opt.get("load_kg"),
        time_s=opt.get("time_s"),
        T_0_K=T,
        sigma_pos_mm=opt.get("sigma_pos_mm"),
        sigma_rot_rad=opt.get("sigma_rot_rad"),
        sigma_dof=opt.get("sigma_dof"),
        source=str(path),
    )


def write_pose_table(path, table: PoseTable, with_poses: bool | None = None) -> Path:
    """Write ``table`` as CSV atomically (pose columns when it has poses, unless told)."""
    return atomic_write_text(path, table.to_csv_text(with_poses))
