"""The marker frame from laser-tracker touches of a marker plate (face and edges).

Physical model (docs/TRACKER.md): the marker is printed on a square plate of side
``plate_size_mm`` (the plate's outline, centred on the printed square, edges parallel to the
marker axes). Marker frame (vision/markers.py): origin at the centre of the printed face,
x right, y up, z out of the face. A spherically mounted reflector (SMR) of radius ``r``
measures its *centre*, so

- a ``face`` touch (SMR resting on the printed face) has its centre at ``z = +r``;
- an ``edge+x`` touch (SMR pressed against the plate's rim on the +x side, centre at or
  below the face level) has its centre at ``x = plate/2 + r``; likewise ``edge-x``
  (``x = -(plate/2 + r)``), ``edge+y`` and ``edge-y``.

Fit: plane (SVD) of the face touches and 2D lines of the edge touches give the start; then
Gauss-Newton on SE(3) minimises the distances of every SMR centre from its offset surface.
The covariance of the pose is that of its body twist ``[v, w]`` (marker frame, mm / rad):
``T_true = T_fit exp(xi)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from calib.utils import se3
from calib.utils.errors import InputError
from handeye.geometry import DegenerateFitError, fit_plane

__all__ = ["FEATURES", "EDGE_FEATURES", "MarkerFrameFit", "fit_marker_frame", "feature_offsets"]

EDGE_FEATURES = ("edge+x", "edge-x", "edge+y", "edge-y")
FEATURES = ("face",) + EDGE_FEATURES
# (marker axis index, outward sign) of each edge feature
_EDGE_AXIS = {"edge+x": (0, 1.0), "edge-x": (0, -1.0), "edge+y": (1, 1.0), "edge-y": (1, -1.0)}

MIN_FACE = 3
MIN_EDGE_TOTAL = 3


def feature_offsets(feature: str, plate_size_mm: float, smr_radius_mm: float):
    """(axis, sign, offset_mm): a touch of ``feature`` has its SMR centre at
    ``sign * q[axis] = offset`` in marker coordinates ``q``."""
    if feature == "face":
        return 2, 1.0, smr_radius_mm
    if feature in _EDGE_AXIS:
        ax, sg = _EDGE_AXIS[feature]
        return ax, sg, plate_size_mm / 2.0 + smr_radius_mm
    raise InputError(f"unknown touch feature '{feature}' (expected one of {', '.join(FEATURES)})")


@dataclass(frozen=True)
class MarkerFrameFit:
    """Pose of a marker plate in the tracker frame from SMR touches.

    T_L_m : (4, 4) marker frame in the tracker frame (mm)
    cov : (6, 6) covariance of the body twist [v (mm), w (rad)] in the marker frame
    rms_mm : RMS distance of the SMR centres from their surfaces
    rms_by_feature_mm, n_by_feature : per feature (face, edge+x, ...)
    plate_size_error_mm : dict axis -> fitted minus declared plate size, where both
        opposite edges were touched (a wrong SMR radius or plate size shows here)
    sigma_source : "given" (tracker sigma) or "residuals"
    """

    T_L_m: np.ndarray
    cov: np.ndarray
    rms_mm: float
    n: int
    rms_by_feature_mm: dict
    n_by_feature: dict
    plate_size_error_mm: dict
    sigma_source: str
    label: str = ""
    residuals_mm: np.ndarray = field(default=None, repr=False)

    @property
    def sigma_pos_mm(self) -> np.ndarray:
        return np.sqrt(np.diag(self.cov)[:3])

    @property
    def sigma_rot_rad(self) -> np.ndarray:
        return np.sqrt(np.diag(self.cov)[3:])


def _check_counts(points: dict, label: str):
    unknown = sorted(set(points) - set(FEATURES))
    if unknown:
        raise InputError(f"{label}: unknown touch feature(s) {unknown} "
                         f"(expected {', '.join(FEATURES)})")
    nf = len(points.get("face", ()))
    if nf < MIN_FACE:
        raise InputError(f"{label}: {nf} face touch(es); at least {MIN_FACE} needed "
                         "(20+ recommended, or a scan)")
    xs = [f for f in ("edge+x", "edge-x") if len(points.get(f, ()))]
    ys = [f for f in ("edge+y", "edge-y") if len(points.get(f, ()))]
    if not xs or not ys:
        missing = "edge+x / edge-x" if not xs else "edge+y / edge-y"
        raise InputError(f"{label}: no touches of the {missing} edge: the marker's in-plane "
                         "position is undetermined (touch at least one x edge and one y edge)")
    ne = sum(len(points.get(f, ())) for f in EDGE_FEATURES)
    if ne < MIN_EDGE_TOTAL or max(len(points.get(f, ())) for f in EDGE_FEATURES) < 2:
        raise InputError(f"{label}: {ne} edge touch(es); at least {MIN_EDGE_TOTAL} needed with 2 "
                         "on one edge (5+ per edge recommended)")


def _initial_pose(points: dict, plate: float, r: float, label: str) -> np.ndarray:
    face = np.asarray(points["face"], float)
    edges = {f: np.asarray(points[f], float) for f in EDGE_FEATURES if len(points.get(f, ()))}
    all_edge = np.vstack(list(edges.values()))
    pf = fit_plane(face)
    n = pf.normal
    # the SMR centres on the face are above the plate; edge touches are at or below it
    if np.dot(face.mean(axis=0) - all_edge.mean(axis=0), n) < 0:
        n = -n
    origin_plane = pf.point - r * n  # a point on the printed face
    fc = face.mean(axis=0)
    # outward in-plane direction of each edge: from the face centroid to the edge's touches
    cands = []
    for f, P in edges.items():
        d = P.mean(axis=0) - fc
        d = d - n * np.dot(d, n)
        if len(P) >= 2:
            # refine with the edge's line direction (perpendicular to the outward direction)
            Q = P - n * ((P - fc) @ n)[:, None]
            _, s, Vt = np.linalg.svd(Q - Q.mean(axis=0), full_matrices=False)
            if s[0] > 1e-6:
                t = Vt[0] - n * np.dot(Vt[0], n)
                t /= np.linalg.norm(t)
                d = d - t * np.dot(d, t)
        if np.linalg.norm(d) < 1e-9:
            raise DegenerateFitError(f"{label}: {f} touches lie over the face touches")
        d /= np.linalg.norm(d)
        ax, sg = _EDGE_AXIS[f]
        o = sg * d  # direction of the marker axis 'ax'
        x = o if ax == 0 else np.cross(o, n)
        cands.append(x)
    x = np.mean(cands, axis=0)
    x = x - n * np.dot(x, n)
    x /= np.linalg.norm(x)
    y = np.cross(n, x)
    R = np.column_stack([x, y, n])
    # in-plane origin from the edges
    off = np.zeros(2)
    cnt = np.zeros(2)
    for f, P in edges.items():
        ax, sg = _EDGE_AXIS[f]
        e = R[:, ax]
        coord = ((P - origin_plane) @ e).mean()
        off[ax] += coord - sg * (plate / 2.0 + r)
        cnt[ax] += 1
    off /= np.maximum(cnt, 1)
    p = origin_plane + off[0] * x + off[1] * y
    return se3.make_T(R, p)


def fit_marker_frame(points: dict, plate_size_mm: float, smr_radius_mm: float,
                     sigma_mm: float | None = None, label: str = "marker",
                     max_iter: int = 50) -> MarkerFrameFit:
    """Fit a marker plate's pose from SMR-centre touches grouped by feature.

    points : {"face": (n, 3), "edge+x": (n, 3), ...} in the tracker frame (mm)
    plate_size_mm : side of the square plate; smr_radius_mm : SMR (ball) radius
    sigma_mm : 1-sigma of each coordinate of a touch (None: from the residuals)
    label : names the marker and configuration in error messages
    """
    if not (plate_size_mm > 0 and math.isfinite(plate_size_mm)):
        raise InputError(f"{label}: plate size must be a positive number, got {plate_size_mm}")
    if not (smr_radius_mm >= 0 and math.isfinite(smr_radius_mm)):
        raise InputError(f"{label}: SMR radius must be >= 0, got {smr_radius_mm}")
    points = {f: np.asarray(P, float).reshape(-1, 3) for f, P in points.items() if len(P)}
    _check_counts(points, label)
    for f, P in points.items():
        if not np.all(np.isfinite(P)):
            raise InputError(f"{label}: {f} touches contain NaN or infinite coordinates")
    feats = [f for f in FEATURES if f in points]
    P = np.vstack([points[f] for f in feats])
    spec = [feature_offsets(f, plate_size_mm, smr_radius_mm) for f in feats]
    ax = np.concatenate([np.full(len(points[f]), s[0]) for f, s in zip(feats, spec)])
    sg = np.concatenate([np.full(len(points[f]), s[1]) for f, s in zip(feats, spec)])
    off = np.concatenate([np.full(len(points[f]), s[2]) for f, s in zip(feats, spec)])
    rows = np.arange(P.shape[0])
    T = _initial_pose(points, plate_size_mm, smr_radius_mm, label)

    def residual_and_jac(T):
        Rt = T[:3, :3].T
        q = (P - T[:3, 3]) @ Rt.T  # marker coordinates
        res = sg * q[rows, ax] - off
        # q(xi) = exp(-xi) q  =>  dq/dv = -I, dq/dw = [q]x
        dq_dv = -np.eye(3)[ax]  # (N, 3)
        Q = se3.hat(q)  # (N, 3, 3)
        dq_dw = Q[rows, ax, :]
        J = sg[:, None] * np.hstack([dq_dv, dq_dw])
        return res, J

    for _ in range(max_iter):
        res, J = residual_and_jac(T)
        step, *_ = np.linalg.lstsq(J, -res, rcond=None)
        T = T @ se3.make_T(se3.exp_so3(step[3:]), step[:3])
        if np.linalg.norm(step[:3]) < 1e-12 and np.linalg.norm(step[3:]) < 1e-14:
            break
    res, J = residual_and_jac(T)
    JtJ = J.T @ J
    w = np.linalg.eigvalsh(JtJ)
    if w[0] <= 1e-10 * w[-1]:
        raise DegenerateFitError(f"{label}: the touches do not determine the marker pose "
                                 "(spread the edge touches along each edge)")
    n = P.shape[0]
    rss = float(res @ res)
    if sigma_mm is None:
        s2, src = (rss / (n - 6) if n > 6 else math.nan), "residuals"
    else:
        s2, src = float(sigma_mm) ** 2, "given"
    cov = np.linalg.inv(JtJ) * s2
    by_rms, by_n = {}, {}
    start = 0
    seg = {}
    for f in feats:
        k = len(points[f])
        rr = res[start:start + k]
        seg[f] = rr
        by_rms[f] = float(np.sqrt(np.mean(rr**2)))
        by_n[f] = k
        start += k
    size_err = {}
    for axis_name, (fp, fm) in (("x", ("edge+x", "edge-x")), ("y", ("edge+y", "edge-y"))):
        if fp in seg and fm in seg:
            # residual = measured distance beyond the declared rim, on each side
            size_err[axis_name] = float(seg[fp].mean() + seg[fm].mean())
    return MarkerFrameFit(T, cov, math.sqrt(rss / n), n, by_rms, by_n, size_err, src, label, res)
