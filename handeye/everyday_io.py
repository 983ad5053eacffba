"""Pose files of the everyday hand-eye (eye-in-hand / eye-to-hand, docs/handeye.md).

One row per robot pose, paired by the text id in column ``pose``:

- position: ``x_mm, y_mm, z_mm`` or ``x_m, y_m, z_m``;
- rotation: ``qw, qx, qy, qz`` (scalar first, normalised to 1e-3) or
  ``roll_rad, pitch_rad, yaw_rad`` / ``roll_deg, pitch_deg, yaw_deg`` (fixed axes,
  R = Rz(yaw) Ry(pitch) Rx(roll));
- optional 1-sigma per row: ``sigma_pos_mm`` (every axis) or ``sigma_x_mm, sigma_y_mm,
  sigma_z_mm``; ``sigma_rot_mrad`` or ``sigma_rx_mrad, sigma_ry_mrad, sigma_rz_mrad``.

Camera poses are the board in the camera frame (``T_cam_board``) or, read with
``direction="camera-in-board"``, the camera in the board frame. Their sigmas always describe
the board's pose along the *camera* axes: the board origin's position and a rotation about
the camera axes (``R' = exp(dw) R``) -- the frame a board-pose covariance is computed in.
Robot poses are the flange in the base frame (``T_base_flange``); their sigmas are along the
*flange* axes (``T' = T exp([dp, dw])``). A joints file has ``pose`` and one column per joint
(``<joint>_rad`` / ``<joint>_deg``, ``<joint>`` the URDF joint name or ``q<j>``) plus the
optional robot sigmas, and is turned into flange poses by the robot's forward kinematics.

Every pose is returned with a 6x6 covariance of its body twist (``T exp(d)``, ``d = [v mm,
w rad]``) and whether the sigmas came from the file or the stated default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib.tables.cells import parse_number
from calib.utils import se3
from calib.utils.errors import InputError
from calib.utils.fileio import read_csv_rows

__all__ = ["PoseRows", "camera_rows", "read_camera_poses", "read_joint_poses", "read_robot_poses",
           "write_pose_rows", "DEFAULT_CAMERA_SIGMA", "DEFAULT_ROBOT_SIGMA"]

#: default 1-sigma (mm, mrad) when a file gives none: a board pose from a calibrated camera
#: at 0.3-1 m (stated in every result)
DEFAULT_CAMERA_SIGMA = (0.1, 0.5)
#: default 1-sigma (mm, mrad) of a flange pose: a controller's repeatability-level pose
DEFAULT_ROBOT_SIGMA = (0.1, 0.2)

_POS = {"_mm": 1.0, "_m": 1000.0}
_ROT_ANGLES = {"_rad": 1.0, "_deg": math.pi / 180.0}
_QUAT = ("qw", "qx", "qy", "qz")
_SIG_ISO = ("sigma_pos_mm", "sigma_rot_mrad")
_SIG_POS = ("sigma_x_mm", "sigma_y_mm", "sigma_z_mm")
_SIG_ROT = ("sigma_rx_mrad", "sigma_ry_mrad", "sigma_rz_mrad")
_QUAT_TOL = 1e-3


@dataclass(frozen=True)
class PoseRows:
    """Poses of one side, in file order.

    ids : list of str; T : ndarray (n, 4, 4), mm; cov : ndarray (n, 6, 6), body-twist
    covariance ``[v mm, w rad]``; sigma_source : "file" or "not in the file: assumed x mm,
    y mrad" (the stated default or the user's value);
    path : the file read."""

    ids: list
    T: np.ndarray
    cov: np.ndarray
    sigma_source: str
    path: str


def _one_of(header, options, what, path):
    found = [o for o in options if all(c in header for c in o[0])]
    if len(found) != 1:
        names = " or ".join(", ".join(o[0]) for o in options)
        msg = "has several" if found else "needs the columns"
        raise InputError(f"{msg} {what}: {names}", path=path, row=0)
    return found[0]


def _header(header, path, extra=()):
    if len(set(header)) != len(header):
        dup = sorted({h for h in header if header.count(h) > 1})
        raise InputError(f"duplicate column(s) {dup}", path=path, row=0)
    if "pose" not in header:
        raise InputError("missing column (the pose id)", path=path, row=0, column="pose")
    known = {"pose", *_SIG_ISO, *_SIG_POS, *_SIG_ROT, *extra}
    for axis in "xyz":
        known |= {f"{axis}{u}" for u in _POS}
    known |= set(_QUAT) | {f"{a}{u}" for a in ("roll", "pitch", "yaw") for u in _ROT_ANGLES}
    bad = [h for h in header if h not in known]
    if bad:
        raise InputError("unknown column (docs/handeye.md, 'Eye-in-hand and eye-to-hand')",
                         path=path, row=0, column=bad[0])
    for iso, per in ((_SIG_ISO[0], _SIG_POS), (_SIG_ISO[1], _SIG_ROT)):
        there = [c for c in per if c in header]
        if there and (iso in header or len(there) != 3):
            raise InputError(f"give either {iso} or all of {', '.join(per)}", path=path, row=0)


def _sigmas(line, col, r, path, default):
    """(6,) 1-sigma [mm x3, rad x3] of one row, and whether the file gave it."""
    out, given = [], True
    for iso, per, dflt, f in ((_SIG_ISO[0], _SIG_POS, default[0], 1.0),
                              (_SIG_ISO[1], _SIG_ROT, default[1], 1e-3)):
        names = [iso] * 3 if iso in col else (list(per) if per[0] in col else None)
        if names is None:
            out += [dflt * f] * 3
            given = False
            continue
        for c in names:
            v = parse_number(line[col[c]].strip(), path, r, c)
            if not v > 0:
                raise InputError(f"sigma must be > 0, got {v:g}", path=path, row=r, column=c)
            out.append(v * f)
    return np.array(out), given


def _read(path, what, default, extra=()):
    """ids, data lines, column index, sigma (n, 6) and whether the sigmas are given."""
    path = Path(path)
    header, data = read_csv_rows(path, what)
    _header(header, path, extra)
    if not data:
        raise InputError("no data rows", path=path)
    col = {h: i for i, h in enumerate(header)}
    ids, sig, given = [], [], []
    for r, line in enumerate(data, start=1):
        if len(line) != len(header):
            raise InputError(f"has {len(line)} cells, the header {len(header)}", path=path, row=r)
        pid = line[col["pose"]].strip()
        if not pid:
            raise InputError("empty pose id", path=path, row=r, column="pose")
        if pid in ids:
            raise InputError(f"pose id '{pid}' repeats row {ids.index(pid) + 1}", path=path,
                             row=r, column="pose")
        ids.append(pid)
        s, g = _sigmas(line, col, r, path, default)
        sig.append(s)
        given.append(g)
    if any(given) and not all(given):
        raise InputError("sigma cells are given on some rows only", path=path)
    source = ("file" if all(given)
              else f"not in the file: assumed {default[0]:g} mm, {default[1]:g} mrad")
    return ids, data, col, np.array(sig), source


def _poses(data, col, path) -> np.ndarray:
    """(n, 4, 4) poses (mm) of the rows."""
    header = list(col)
    (pos, fpos) = _one_of(header, [((f"x{u}", f"y{u}", f"z{u}"), f) for u, f in _POS.items()],
                          "position columns", path)
    rots = [(_QUAT, None)] + [((f"roll{u}", f"pitch{u}", f"yaw{u}"), f)
                              for u, f in _ROT_ANGLES.items()]
    rcols, frot = _one_of(header, rots, "rotation columns", path)
    T = np.zeros((len(data), 4, 4))
    for r, line in enumerate(data, start=1):
        p = [parse_number(line[col[c]].strip(), path, r, c) * fpos for c in pos]
        v = np.array([parse_number(line[col[c]].strip(), path, r, c) for c in rcols])
        if frot is None:
            nq = float(np.linalg.norm(v))
            if abs(nq - 1.0) > _QUAT_TOL:
                raise InputError(f"quaternion norm {nq:.6f} is not 1", path=path, row=r,
                                 column="qw")
            R = se3.matrix_from_quat_wxyz(v / nq)
        else:
            R = se3.transform_from_xyz_rpy(np.zeros(3), v * frot)[:3, :3]
        T[r - 1] = se3.make_T(R, np.array(p))
    return T


def _diag_cov(sig):
    return np.einsum("ni,ij->nij", sig ** 2, np.eye(6))


def read_camera_poses(path, direction: str = "board-in-camera",
                      default=DEFAULT_CAMERA_SIGMA) -> PoseRows:
    """Camera poses of ``path`` as ``T_cam_board`` (n, 4, 4) mm with the body-twist
    covariance of ``T_cam_board``; ``direction``: "board-in-camera" (rows are T_cam_board)
    or "camera-in-board" (rows are T_board_cam)."""
    if direction not in ("board-in-camera", "camera-in-board"):
        raise InputError(f"unknown camera pose direction '{direction}'")
    ids, data, col, sig, source = _read(path, "camera pose file", default)
    T = _poses(data, col, Path(path))
    if direction == "camera-in-board":
        T = se3.inv(T)
    return camera_rows(ids, T, _diag_cov(sig), source, path)


def camera_rows(ids, T_cam_board, cov_camera_axes, source: str, path) -> PoseRows:
    """PoseRows of board poses ``T_cam_board`` (n, 4, 4) mm whose covariance (n, 6, 6) is
    given along/about the camera axes (``p + dp``, ``exp(dw) R``; mm, rad), as a board-pose
    solver reports it: turned into the body-twist covariance (``v = R^T dp, w = R^T dw``)."""
    T = np.asarray(T_cam_board, float)
    Rt = np.zeros((len(ids), 6, 6))
    Rt[:, :3, :3] = Rt[:, 3:, 3:] = np.swapaxes(T[:, :3, :3], 1, 2)
    cov = Rt @ np.asarray(cov_camera_axes, float) @ np.swapaxes(Rt, 1, 2)
    return PoseRows(list(ids), T, cov, source, str(path))


def read_robot_poses(path, default=DEFAULT_ROBOT_SIGMA) -> PoseRows:
    """Flange poses ``T_base_flange`` (n, 4, 4) mm of ``path`` with their body-twist
    covariance (sigmas along the flange axes)."""
    ids, data, col, sig, source = _read(path, "robot pose file", default)
    return PoseRows(ids, _poses(data, col, Path(path)), _diag_cov(sig), source, str(path))


def _joint_columns(header, robot, path):
    out = []
    for j, name in enumerate(robot.joint_names, start=1):
        if robot.joint_types[j - 1] == "prismatic":
            units = {"_mm": 1.0}
        else:
            units = _ROT_ANGLES
        cands = [(f"{s}{u}", f) for s in dict.fromkeys((name, f"q{j}")) for u, f in units.items()
                 if f"{s}{u}" in header]
        if len(cands) != 1:
            msg = "has several columns" if cands else "has no column"
            raise InputError(f"{msg} for joint {j} '{name}' (expected {name}_rad, {name}_deg "
                             f"or q{j}_rad / q{j}_deg)", path=path, row=0)
        out.append(cands[0])
    return out


def read_joint_poses(path, robot, default=DEFAULT_ROBOT_SIGMA) -> tuple[PoseRows, np.ndarray]:
    """Flange poses from a joints file and ``robot`` (a calib Robot, e.g. from a URDF chain
    whose tip is the flange): PoseRows of ``robot.fk(q)`` (mm) and q (n, k) rad."""
    path = Path(path)
    header, _ = read_csv_rows(path, "joints file")
    jcols = _joint_columns(header, robot, path)
    ids, data, col, sig, source = _read(path, "joints file", default, extra=[c for c, _ in jcols])
    q = np.array([[parse_number(line[col[c]].strip(), path, r, c) * f for c, f in jcols]
                  for r, line in enumerate(data, start=1)])
    return PoseRows(ids, robot.fk(q), _diag_cov(sig), source, str(path)), q


def write_pose_rows(path, ids, T, sigma=None) -> None:
    """Write poses ``T`` (n, 4, 4) mm with ids in the format above (x_mm.., qw..qz), with
    per-row ``sigma`` (n, 6) ``[sx, sy, sz mm, srx, sry, srz mrad]`` when given."""
    from calib.utils.fileio import atomic_write_text

    head = ["pose", "x_mm", "y_mm", "z_mm", *_QUAT]
    if sigma is not None:
        head += [*_SIG_POS, *_SIG_ROT]
    lines = [",".join(head)]
    q = se3.quat_wxyz_from_matrix(np.asarray(T)[:, :3, :3])
    for i, pid in enumerate(ids):
        cells = [str(pid)] + [repr(float(v)) for v in (*T[i, :3, 3], *q[i])]
        if sigma is not None:
            cells += [repr(float(v)) for v in sigma[i]]
        lines.append(",".join(cells))
    atomic_write_text(path, "\n".join(lines) + "\n")
