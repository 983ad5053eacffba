"""Reader of ``poses_cam.csv`` (vision -> handeye; format in docs/DATASET.md).

One row per configuration and marker: ``config, marker_id, role, frames_found, frames_used,
frames_rejected, x_mm, y_mm, z_mm, qw, qx, qy, qz, std_x_mm, std_y_mm, std_z_mm, std_rot_rad,
reproj_rms_px, flags``. The pose is ``T_c_m`` (marker in the camera frame), the std columns
the 1-sigma of the averaged pose in the camera frame. A row with empty pose fields is a
marker that was not measured; its flags say why. The optional ``corners`` column (the
corner route: ``edge`` or ``apriltag-fallback``) is kept when present (files without it
read as ''); other extra columns (the gate values, anything a newer vision writes) are
ignored.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib.tables.cells import check_width, parse_integer, parse_number, require_columns
from calib.tables.posetable import QUAT_NORM_TOL
from calib.utils import se3
from calib.utils.errors import InputError
from calib.utils.fileio import read_csv_rows

__all__ = ["CamPose", "PosesCam", "read_poses_cam", "write_poses_cam"]

COLUMNS = ("config", "marker_id", "role", "frames_found", "frames_used", "frames_rejected",
           "x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz",
           "std_x_mm", "std_y_mm", "std_z_mm", "std_rot_rad", "reproj_rms_px", "flags")
POSE = ("x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz")
STD = ("std_x_mm", "std_y_mm", "std_z_mm", "std_rot_rad")


@dataclass(frozen=True)
class CamPose:
    """One marker's averaged pose in one configuration (None pose: not measured).

    T_c_m (4, 4) or None; std_pos_mm (3,) camera-frame 1-sigma (NaN if not given);
    std_rot_rad 1-sigma per rotation component; frames_used; flags (tuple of words); row;
    corners: the corner route ('' when the file has no ``corners`` column).
    """

    config: str
    marker_id: int
    role: str
    T_c_m: np.ndarray | None
    std_pos_mm: np.ndarray
    std_rot_rad: float
    frames_used: int
    flags: tuple
    row: int
    corners: str = ""

    @property
    def ok(self) -> bool:
        return self.T_c_m is not None

    def cov_body(self, floor_mm: float = 0.0, floor_rad: float = 0.0) -> np.ndarray | None:
        """6x6 covariance of the pose's body twist [v, w] (marker frame) from the
        camera-frame std (plus a floor in quadrature), None when the std is missing."""
        if self.T_c_m is None or not np.all(np.isfinite(self.std_pos_mm)) \
                or not math.isfinite(self.std_rot_rad):
            return None
        R = self.T_c_m[:3, :3]
        S = np.diag(np.concatenate([self.std_pos_mm**2 + floor_mm**2,
                                    np.full(3, self.std_rot_rad**2 + floor_rad**2)]))
        B = np.zeros((6, 6))
        B[:3, :3] = R.T
        B[3:, 3:] = R.T
        return B @ S @ B.T


@dataclass(frozen=True)
class PosesCam:
    """All rows of a poses_cam.csv: ``rows`` in file order; look-ups by config and role."""

    path: str
    rows: tuple

    def get(self, config: str, role: str) -> CamPose | None:
        for r in self.rows:
            if r.config == config and r.role == role:
                return r
        return None

    def by_role(self, role: str) -> dict:
        """{config: CamPose} of one marker role (rows with a pose only)."""
        return {r.config: r for r in self.rows if r.role == role and r.ok}

    def configs(self) -> list[str]:
        seen = []
        for r in self.rows:
            if r.config not in seen:
                seen.append(r.config)
        return seen


def _float(s: str, path, row, col, allow_empty=False):
    """A number; with ``allow_empty`` an empty or non-finite cell is NaN (not given)."""
    s = s.strip()
    if s == "" and allow_empty:
        return math.nan
    v = parse_number(s, path, row, col, finite=not allow_empty)
    return v if math.isfinite(v) else math.nan


def read_poses_cam(path, markers=None) -> PosesCam:
    """Read and validate a poses_cam.csv.

    markers : optional marker definitions (e.g. a ``vision.MarkerSet``: anything whose
    ``by_id(marker_id)`` returns a definition with ``.role``, or None); when given, a row's
    role must match its marker id there. Raises InputError naming the file, row and column for missing
    columns, non-numbers, non-unit quaternions, non-positive std, duplicate
    (config, role) rows and partially filled poses.
    """
    path = Path(path)
    header, rows = read_csv_rows(path, "camera poses file (write it with 'elastocal vision')")
    require_columns(header, ("config", "marker_id", "role") + POSE, path)
    col = {h: i for i, h in enumerate(header)}
    out = []
    seen = {}
    for r, line in enumerate(rows, start=1):
        check_width(line, header, path, r)
        cfg = line[col["config"]].strip()
        if not cfg:
            raise InputError("empty config id", path=path, row=r, column="config")
        role = line[col["role"]].strip()
        mid = parse_integer(line[col["marker_id"]].strip(), path, r, "marker_id")
        if markers is not None:
            m = markers.by_id(mid)
            if m is None:
                raise InputError(f"marker id {mid} is not in the marker definitions",
                                 path=path, row=r, column="marker_id")
            if role and role != m.role:
                raise InputError(f"role '{role}' does not match marker id {mid} ('{m.role}' in "
                                 "the marker definitions)", path=path, row=r, column="role")
            role = m.role
        key = (cfg, role)
        if key in seen:
            raise InputError(f"second row for configuration '{cfg}', {role} (first: row "
                             f"{seen[key]})", path=path, row=r)
        seen[key] = r
        raw = [line[col[c]].strip() for c in POSE]
        T = None
        if any(raw):
            if not all(raw):
                miss = POSE[[bool(v) for v in raw].index(False)]
                raise InputError("partially filled pose", path=path, row=r, column=miss)
            v = [_float(x, path, r, c) for x, c in zip(raw, POSE)]
            qn = math.sqrt(sum(x * x for x in v[3:]))
            if abs(qn - 1.0) > QUAT_NORM_TOL:
                raise InputError(f"quaternion (qw, qx, qy, qz) has norm {qn:.9g}, expected 1",
                                 path=path, row=r, column="qw")
            q = np.asarray(v[3:]) / qn
            T = se3.make_T(se3.matrix_from_quat_wxyz(q), v[:3])
        std = np.array([_float(line[col[c]], path, r, c, True) if c in col else math.nan
                        for c in STD])
        for c, sv in zip(STD, std):
            if math.isfinite(sv) and sv <= 0:
                raise InputError("std must be positive", path=path, row=r, column=c)
        fu = 0
        if "frames_used" in col and line[col["frames_used"]].strip():
            fu = int(_float(line[col["frames_used"]], path, r, "frames_used"))
        flags = tuple(f for f in (line[col["flags"]].split(";") if "flags" in col else [])
                      if f.strip())
        route = line[col["corners"]].strip() if "corners" in col else ""
        out.append(CamPose(cfg, mid, role, T, std[:3], float(std[3]), fu,
                           tuple(f.strip() for f in flags), r, route))
    if not out:
        raise InputError("no data rows", path=path)
    return PosesCam(str(path), tuple(out))


def write_poses_cam(path, rows) -> Path:
    """Write rows (dicts with the COLUMNS keys; T_c_m as a 4x4 under 'T_c_m') atomically --
    for tests and simulations that stand in for 'elastocal vision'."""
    from calib.utils.fileio import atomic_write_text

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for d in rows:
        T = d.get("T_c_m")
        if T is not None:
            q = se3.quat_wxyz_from_matrix(np.asarray(T)[:3, :3])
            pose = [f"{v:.9f}" for v in np.asarray(T)[:3, 3]] + [f"{v:.12f}" for v in q]
        else:
            pose = [""] * 7
        std = [("" if d.get(c) is None else f"{d[c]:.6g}") for c in STD]
        w.writerow([d["config"], d["marker_id"], d["role"], d.get("frames_found", 0),
                    d.get("frames_used", 0), d.get("frames_rejected", 0), *pose, *std,
                    "" if d.get("reproj_rms_px") is None else f"{d['reproj_rms_px']:.4g}",
                    d.get("flags", "ok")])
    return atomic_write_text(path, buf.getvalue())
