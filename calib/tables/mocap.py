"""Import motion-capture body poses: one tracked body in another body's frame.

The export has one row per static plateau, with the poses of several tracked rigid bodies
in the motion-capture frame (docs/points.md, "Motion-capture body poses"):

- per body ``b``: ``b_x, b_y, b_z`` (m), ``b_qx, b_qy, b_qz, b_qw`` (unit quaternion, scalar
  last), and optionally ``n_b`` (samples averaged over the plateau) and ``b_std_mm`` (the
  spread of the body's position over the plateau, mm, 1-sigma of one sample);
- one column per joint of the chain, named after the URDF joint (rad; m for prismatic);
- optional ``plateau`` (the row id), ``t_start_robot`` (becomes ``time_s``) and
  ``t_end_robot`` (not read). Joints of the URDF off the chain are not read.

The measurement is body ``measure`` in the frame of body ``in_body``:
``T_in_measure = T_W_in^-1 T_W_measure`` (mm), a pose row in the measuring frame: the
``in_body`` is fixed to the chain's base (unknown 6D registration), the ``measure`` body
to its tip link (unknown 6D tool frame).

Row sigmas (when the spread columns are there): each body's plateau standard error
``se = std / sqrt(n)`` (the spread itself without ``n``, see
:func:`calib.tables.importers.plateau_sigma_mm`); its orientation error ``se / body_radius_mm``
(a body whose markers spread over that radius; the export gives no orientation spread).
Per row: ``sigma_rot = sqrt(r_m^2 + r_in^2)`` and per position component
``sigma_pos = sqrt(se_m^2 + se_in^2 + 2/3 L^2 r_in^2)``, with ``L`` the distance between the
two bodies (the reference body's orientation error moves the measured position by ``L r``
across the line between them: 2 of 3 components). The degrees of freedom are
Welch-Satterthwaite's from ``3 (n - 1)`` per body.

Relabelled bodies (no model fit): for a body on a known link, with unknown constant mounting
B and unknown mocap frame A, ``R_W_b = A R_0_L(q) B``, with the link's nominal orientation
``R_0_L`` (FK). The session medoid is the row whose motions to the others agree best in
angle with the link's (an angle that A and B do not change); each row's body orientation
is compared with the medoid's moved by the link's nominal motion (B from the rows' rotation
axes in closed form, :func:`relabel_flags`); a row more than ``relabel_deg`` (45 deg) off is
flagged, naming the row and the body.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from calib.tables.cells import parse_number
from calib.tables.importers import plateau_sigma_mm
from calib.tables.posetable import PoseTable
from calib.utils import se3
from calib.utils.errors import InputError
from calib.utils.fileio import read_csv_rows

POSE_FIELDS = ("x", "y", "z", "qx", "qy", "qz", "qw")
BOOKKEEPING = ("plateau", "t_start_robot", "t_end_robot")
RELABEL_DEG = 45.0
BODY_RADIUS_MM = 100.0
#: accepted deviation of a quaternion's norm from 1 (an exporter's rounding)
QUAT_NORM_TOL = 1e-3


@dataclass(frozen=True)
class RelabelFlag:
    """A row whose body orientation disagrees with its link's by more than the threshold."""

    row: int  # 1-based data row of the file
    config: str
    body: str
    link: str
    angle_deg: float  # discrepancy to the medoid row
    medoid_row: int

    def text(self) -> str:
        return (f"row {self.row} (config {self.config}): body '{self.body}' {self.angle_deg:.0f} "
                f"deg off the session medoid (row {self.medoid_row}) relative to link "
                f"'{self.link}' (relabelled?)")


@dataclass(frozen=True)
class MocapImport:
    """What :func:`read_mocap_bodies` returns: the pose rows (every file row that has both
    bodies), the relabel flags, the bodies of the file and the columns not read."""

    table: PoseTable
    flags: tuple
    bodies: tuple
    ignored: tuple
    rows: np.ndarray  # 1-based file row of each table row


def body_names(header) -> list[str]:
    """Bodies with all seven pose columns, in header order."""
    out = []
    for h in header:
        if h.endswith("_x"):
            b = h[:-2]
            if all(f"{b}_{f}" in header for f in POSE_FIELDS) and b not in out:
                out.append(b)
    return out


def _columns(header, bodies, joints, path) -> list[str]:
    """Columns not read (off-chain joints of the URDF); an InputError for unknown ones."""
    known = set(BOOKKEEPING) | set(joints)
    for b in bodies:
        known |= {f"{b}_{f}" for f in POSE_FIELDS} | {f"n_{b}", f"{b}_std_mm"}
    return [h for h in header if h not in known]


def _body_poses(data, col, body, path, rows) -> tuple[np.ndarray, np.ndarray | None, ...]:
    """(T (m, 4, 4) mm, std mm or None, n or None) of ``body`` on the 1-based ``rows``."""
    v = np.array([[parse_number(data[r - 1][col[f"{body}_{f}"]], path, r, f"{body}_{f}")
                   for f in POSE_FIELDS] for r in rows])
    qn = np.linalg.norm(v[:, 3:], axis=1)
    bad = np.flatnonzero(np.abs(qn - 1.0) > QUAT_NORM_TOL)
    if bad.size:
        raise InputError(f"quaternion of body '{body}' has norm {qn[bad[0]]:.6g}, expected 1",
                         path=path, row=int(rows[bad[0]]), column=f"{body}_qw")
    R = Rotation.from_quat(v[:, 3:] / qn[:, None]).as_matrix()  # scalar last
    std = n = None
    if f"{body}_std_mm" in col:
        std = np.array([parse_number(data[r - 1][col[f"{body}_std_mm"]], path, r,
                                     f"{body}_std_mm") for r in rows])
        bad = np.flatnonzero(~(std > 0))
        if bad.size:
            raise InputError("spread must be positive", path=path, row=int(rows[bad[0]]),
                             column=f"{body}_std_mm")
    if std is not None and f"n_{body}" in col:
        n = np.array([parse_number(data[r - 1][col[f"n_{body}"]], path, r, f"n_{body}")
                      for r in rows])
        bad = np.flatnonzero((n < 2) | (n != np.round(n)))
        if bad.size:
            raise InputError("sample count must be an integer of at least 2", path=path,
                             row=int(rows[bad[0]]), column=f"n_{body}")
    return se3.make_T(R, 1000.0 * v[:, :3]), std, n


def _complete_rows(data, col, bodies, path, skip_nan: bool) -> np.ndarray:
    """1-based rows where the two bodies' cells are all numbers (others: error or skip)."""
    keep = []
    for r, line in enumerate(data, start=1):
        cells = [f"{b}_{f}" for b in bodies for f in POSE_FIELDS]
        empty = [c for c in cells if line[col[c]].strip().lower() in ("", "nan")]
        if empty and not skip_nan:
            raise InputError("body pose missing (--skip-nan leaves such rows out)", path=path,
                             row=r, column=empty[0])
        if not empty:
            keep.append(r)
    if not keep:
        raise InputError("no row has both bodies", path=path)
    return np.array(keep)


def row_sigmas(T_in, T_m, std_in, n_in, std_m, n_m, body_radius_mm=BODY_RADIUS_MM):
    """``(sigma_pos_mm, sigma_rot_rad, sigma_dof)`` (m,) of the measured body in the reference
    body's frame (module docstring); ``(None, None, None)`` without spreads."""
    if std_in is None or std_m is None:
        return None, None, None
    se_in, dof_in = plateau_sigma_mm(std_in, n_in)
    se_m, dof_m = plateau_sigma_mm(std_m, n_m)
    r_in, r_m = se_in / body_radius_mm, se_m / body_radius_mm
    L = np.linalg.norm(T_m[:, :3, 3] - T_in[:, :3, 3], axis=1)
    parts = np.array([se_m**2, se_in**2, 2.0 / 3.0 * (L * r_in) ** 2])
    sigma_pos = np.sqrt(parts.sum(axis=0))
    dof = None
    if dof_in is not None and dof_m is not None:
        dof = parts.sum(axis=0) ** 2 / (parts[0] ** 2 / dof_m + (parts[1] ** 2 + parts[2] ** 2)
                                        / dof_in)
    return sigma_pos, np.sqrt(r_in**2 + r_m**2), dof


def _angles_deg(R) -> np.ndarray:
    """Pairwise rotation angles (m, m) deg between rotations ``R`` (m, 3, 3)."""
    rel = np.einsum("aji,bjk->abik", R, R)  # R_a^T R_b
    c = (np.trace(rel, axis1=2, axis2=3) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def _angle_deg(R) -> np.ndarray:
    """Rotation angles (m,) deg of ``R`` (m, 3, 3)."""
    c = (np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def relabel_flags(R_body, R_link, relabel_deg=RELABEL_DEG) -> tuple[np.ndarray, int, np.ndarray]:
    """``(discrepancy to the medoid (m,) deg, medoid index, flagged (m,) bool)`` of a body's
    orientations ``R_body`` (m, 3, 3) against its link's nominal ones ``R_link``.

    With ``R_body = A R_link B`` (A, B unknown constants), a row's motion from the medoid row
    obeys ``dW = B^T dL B``. The medoid is chosen by the conjugation-invariant angles (the
    angle of dW equals that of dL); B by aligning the rotation vectors of dW and dL (one
    SVD, :meth:`scipy.spatial.transform.Rotation.align_vectors`, once more without the rows
    beyond the threshold); a row's discrepancy is the angle between its dW and
    ``B^T dL B``. No robot model is fitted."""
    d = np.abs(_angles_deg(R_body) - _angles_deg(R_link))
    medoid = int(np.argmin(d.sum(axis=1)))
    dW = np.einsum("ji,njk->nik", R_body[medoid], R_body)
    dL = np.einsum("ji,njk->nik", R_link[medoid], R_link)
    a = Rotation.from_matrix(dL).as_rotvec()
    b = Rotation.from_matrix(dW).as_rotvec()
    keep = np.ones(len(a), bool)
    resid = d[medoid]
    for _ in range(2):
        if np.linalg.matrix_rank(a[keep], tol=1e-3) < 2:
            # the link hardly turns (a body on the base): the body must not either
            resid = _angle_deg(np.einsum("nji,njk->nik", dL, dW))
            break
        Bt = Rotation.align_vectors(b[keep], a[keep])[0].as_matrix()
        pred = np.einsum("ij,njk,lk->nil", Bt, dL, Bt)
        resid = _angle_deg(np.einsum("nji,njk->nik", dW, pred))
        keep = resid <= relabel_deg
    return resid, medoid, resid > relabel_deg


def link_rotations(urdf_model, base, link, q_by_name: dict, m: int) -> np.ndarray:
    """Nominal orientations (m, 3, 3) of ``link`` in ``base`` (URDF composition)."""
    if link == base:
        return np.broadcast_to(np.eye(3), (m, 3, 3))
    ch = urdf_model.chain(base, link)
    missing = [j.name for j in ch.moving if j.name not in q_by_name]
    if missing:
        raise InputError(f"no column for joint '{missing[0]}' (it moves link '{link}')")
    q = np.column_stack([q_by_name[j.name] for j in ch.moving])
    return ch.fk(q)[:, :3, :3]


def read_mocap_bodies(path, urdf_model, base, tip, measure, in_body, links=None,
                      body_radius_mm=BODY_RADIUS_MM, relabel_deg=RELABEL_DEG,
                      skip_nan=False) -> MocapImport:
    """Body ``measure`` in body ``in_body``'s frame as measuring-frame pose rows for the
    chain ``base`` -> ``tip`` of ``urdf_model`` (module docstring). ``links``: ``{body: link}``
    of the bodies to check for relabelling (default: ``in_body`` on ``base``, ``measure``
    on ``tip``)."""
    path = Path(path)
    header, data = read_csv_rows(path, "motion-capture export")
    if not data:
        raise InputError("no data rows", path=path)
    bodies = body_names(header)
    for b, what in ((measure, "--measure"), (in_body, "--in")):
        if b not in bodies:
            raise InputError(f"{what}: no body '{b}' (bodies with all of _x.._qw: "
                             f"{', '.join(bodies) or 'none'})", path=path, row=0)
    if measure == in_body:
        raise InputError("--measure and --in name the same body", path=path)
    chain = urdf_model.chain(base, tip, source=str(path))
    urdf_joints = {j.name for j in urdf_model.joints.values() if j.moving}
    ignored = [h for h in _columns(header, bodies, urdf_joints, path)]
    if ignored:
        raise InputError("unknown column (not a body's, not a joint of the URDF, not "
                         f"{', '.join(BOOKKEEPING)})", path=path, row=0, column=ignored[0])
    col = {h: i for i, h in enumerate(header)}
    for r, line in enumerate(data, start=1):
        if len(line) != len(header):
            raise InputError(f"has {len(line)} fields, header has {len(header)}", path=path, row=r)
    rows = _complete_rows(data, col, (measure, in_body), path, skip_nan)
    q_by_name = _joint_values(data, col, urdf_model, rows, path)
    missing = [j.name for j in chain.moving if j.name not in q_by_name]
    if missing:
        raise InputError(f"missing column for joint '{missing[0]}'", path=path, row=0)
    T_in, std_in, n_in = _body_poses(data, col, in_body, path, rows)
    T_m, std_m, n_m = _body_poses(data, col, measure, path, rows)
    sigma_pos, sigma_rot, dof = row_sigmas(T_in, T_m, std_in, n_in, std_m, n_m, body_radius_mm)
    config = _config_ids(data, col, rows, path)
    flags = []
    for body, link in (links or {in_body: base, measure: tip}).items():
        T_b = T_in if body == in_body else T_m if body == measure else \
            _body_poses(data, col, body, path, rows)[0]
        R_link = link_rotations(urdf_model, base, link, q_by_name, rows.size)
        d, med, bad = relabel_flags(T_b[:, :3, :3], R_link, relabel_deg)
        flags += [RelabelFlag(int(rows[i]), config[i], body, link, float(d[i]), int(rows[med]))
                  for i in np.flatnonzero(bad)]
    time_s = None
    if "t_start_robot" in col:
        time_s = [parse_number(data[r - 1][col["t_start_robot"]], path, r, "t_start_robot")
                  for r in rows]
    table = PoseTable(config=config, seq=rows, time_s=time_s,
                      q_rad=np.column_stack([q_by_name[j.name] for j in chain.moving]),
                      T_0_K=se3.inv(T_in) @ T_m, sigma_pos_mm=sigma_pos, sigma_rot_rad=sigma_rot,
                      sigma_dof=dof, source=str(path), point=("",) * rows.size,
                      measuring_frame=np.ones(rows.size, bool))
    unread = tuple(h for h in header if h in urdf_joints
                   and h not in {j.name for j in chain.moving}) + (
        ("t_end_robot",) if "t_end_robot" in col else ())
    return MocapImport(table, tuple(sorted(flags, key=lambda f: f.row)), tuple(bodies), unread,
                       rows)


def _joint_values(data, col, urdf_model, rows, path) -> dict:
    """Joint name -> values (m,) in rad / mm of every URDF joint column present."""
    out = {}
    for j in urdf_model.joints.values():
        if j.moving and j.name in col:
            f = 1000.0 if j.type == "prismatic" else 1.0
            out[j.name] = np.array([parse_number(data[r - 1][col[j.name]], path, r, j.name) * f
                                    for r in rows])
    return out


def _config_ids(data, col, rows, path) -> list[str]:
    if "plateau" not in col:
        return [f"{r:03d}" for r in rows]
    ids = [data[r - 1][col["plateau"]].strip() or f"{r:03d}" for r in rows]
    seen = {}
    for r, i in zip(rows, ids):
        if i in seen:
            raise InputError(f"duplicate plateau id '{i}' (also row {seen[i]})", path=path,
                             row=int(r), column="plateau")
        seen[i] = int(r)
    return ids


def floor_text(sigma_mm) -> str:
    """Two lines: the noise floor the row sigmas give, and what it does not contain."""
    s = np.asarray(sigma_mm, dtype=float)
    rms = float(np.sqrt(np.mean(s**2)))
    return (f"noise floor {rms:.3f} mm per component ({np.sqrt(3) * rms:.3f} mm in 3D)\n"
            "that floor is random error only: it does not contain the motion capture's "
            "systematic error (camera calibration and scale, marker-body model)")
