"""The hand-eye computation: tracker fits -> joint axes -> F_K -> ``T_K_m1``; camera +
tracker -> ``T_c_0`` (dual-target, direct, combined); the classic solvers for comparison;
first-order uncertainty of everything.

Uncertainty: the chain after the per-target fits is a deterministic function of a few
independent inputs -- every marker-plate pose fitted from its touches (6x6 covariance from
its fit), every nest reading (sigma from the tracker model), every camera pose (the
vision spread plus a floor for its bias), and optionally ``T_m2_0``. Its Jacobian is taken
by finite differences through the whole chain (each input is perturbed and only the stages
that depend on it are re-run), so correlations between stages (the set-up pose of
marker-1 enters both ``T_K_m1`` and the dual-target ``T_c_0``) are carried exactly to first
order. Tests and benchmarks/bench_handeye.py check the result against Monte Carlo.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from calib import se3
from calib.errors import InputError

from .axes import MIN_ARC_DEG, freeze_transforms, joint_axis, mdh_last_frame
from .markerframe import fit_marker_frame
from .poses_cam import PosesCam, read_poses_cam
from .result import Estimate, HandEyeResult
from .trackerfile import NEST_FEATURE, TrackerData, read_tracker

log = logging.getLogger(__name__)

__all__ = ["HandEyeOptions", "compute_handeye", "load_setup", "solve_handeye",
           "DatasetFiles", "dataset_files"]

METHODS = ("combined", "dual-target", "direct")


@dataclass(frozen=True)
class HandEyeOptions:
    """Settings of :func:`compute_handeye`.

    method : which ``T_c_0`` feeds the pose table: "combined" (inverse-covariance weighted
        mean of the dual-target and direct routes; the default), "dual-target" (the
        paper's) or "direct" (camera view of marker-2). A route that is not available is
        skipped with a note.
    axis_points : "frame" fits each joint axis to the arcs of the marker origin and of
        three points one half plate along the marker axes (uses the fitted orientation
        too); "origin" uses the origin alone (the paper's wording)
    min_arc_deg : shortest arc accepted (issue 4: 30 deg)
    force : turn the checks that make a transform untrustworthy into warnings
    vision_floor_mm, vision_floor_rad : 1-sigma floor added in quadrature to every camera
        pose's spread (the vision's bias does not average out over frames; 0.005 mm is the
        vision issue's depth-bias bound)
    m2_sigma_mm, m2_sigma_rad : 1-sigma of the known ``T_m2_0`` per axis (default exact)
    p_min : the dual-target and direct routes are "inconsistent" when the chi-square
        probability of their difference falls below it
    max_fit_rms_ratio : a marker fit whose touches scatter more than this times the
        tracker's sigma is not trusted (a wrong plate size, SMR radius or touch label)
    classic : also run the OpenCV solvers with the nominal kinematics
    uncertainty : propagate the uncertainty (the finite-difference Jacobian, ~1 s)
    """

    method: str = "combined"
    axis_points: str = "frame"
    min_arc_deg: float = MIN_ARC_DEG
    force: bool = False
    vision_floor_mm: float = 0.005
    vision_floor_rad: float = 1e-5
    m2_sigma_mm: float = 0.0
    m2_sigma_rad: float = 0.0
    p_min: float = 1e-3
    max_fit_rms_ratio: float = 3.0
    classic: bool = True
    uncertainty: bool = True

    def __post_init__(self):
        if self.method not in METHODS:
            raise InputError(f"unknown T_c_0 method '{self.method}' (expected one of "
                             f"{', '.join(METHODS)})")
        if self.axis_points not in ("frame", "origin"):
            raise InputError(f"axis_points must be 'frame' or 'origin', got '{self.axis_points}'")


# ------------------------------------------------------------------------------ dataset


@dataclass(frozen=True)
class DatasetFiles:
    root: Path
    robot: Path
    markers: Path
    setup: Path
    configs: Path
    tracker: Path
    validation_configs: Path | None = None


def dataset_files(dataset_dir) -> DatasetFiles:
    """Paths of a dataset's files from its dataset.json (defaults of docs/DATASET.md)."""
    from calib.fileio import read_json

    root = Path(dataset_dir)
    if not root.is_dir():
        raise InputError("dataset folder not found", path=root)
    man = {}
    if (root / "dataset.json").is_file():
        man = read_json(root / "dataset.json", "dataset manifest")
        if not isinstance(man, dict):
            raise InputError("expected a JSON object", path=root / "dataset.json")
    vc = man.get("validation_configs", "validation_configs.csv")
    return DatasetFiles(
        root=root,
        robot=root / man.get("robot", "robot.toml"),
        markers=root / man.get("markers", "markers.json"),
        setup=root / man.get("setup", "setup.json"),
        configs=root / man.get("configs", "configs.csv"),
        tracker=root / man.get("tracker", "tracker"),
        validation_configs=(root / vc) if (root / vc).is_file() else None,
    )


def _rigid(T, what, path):
    try:
        T = np.asarray(T, float)
    except (TypeError, ValueError):
        raise InputError(f"'{what}' is not a 4x4 matrix", path=path) from None
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError(f"'{what}' must be a finite 4x4 matrix", path=path)
    if not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6) or \
            not np.allclose(T[3], [0, 0, 0, 1]) or np.linalg.det(T[:3, :3]) < 0:
        raise InputError(f"'{what}' is not a rigid transform (rotation not orthonormal)",
                         path=path)
    return T


def load_setup(path) -> dict:
    """Read setup.json: ``T_m2_0`` (required; base in the marker-2 frame, mm) and the
    optional ``T_8_m1_nominal`` (or ``T_K_m1_nominal``) and ``T_m2_0_sigma_mm`` /
    ``T_m2_0_sigma_rad``."""
    from calib.fileio import read_json

    d = read_json(path, "set-up file")
    if not isinstance(d, dict):
        raise InputError("expected a JSON object", path=path)
    if "T_m2_0" not in d:
        raise InputError("missing 'T_m2_0' (pose of the robot base in the marker-2 frame)",
                         path=path)
    out = {"T_m2_0": _rigid(d["T_m2_0"], "T_m2_0", path)}
    for key in ("T_8_m1_nominal", "T_K_m1_nominal"):
        if key in d:
            out["T_K_m1_nominal"] = _rigid(d[key], key, path)
    for key in ("T_m2_0_sigma_mm", "T_m2_0_sigma_rad"):
        if key in d:
            v = d[key]
            if isinstance(v, bool) or not isinstance(v, int | float) or not v >= 0:
                raise InputError(f"'{key}' must be a number >= 0", path=path)
            out[key] = float(v)
    return out


# ------------------------------------------------------------------------------ chain


@dataclass
class _Meas:
    """Inputs of the deterministic chain (what the finite differences perturb)."""

    T_L_m1: dict
    T_L_m2: np.ndarray | None
    nests: dict
    T_c_m1: dict
    T_c_m2: np.ndarray | None
    T_m2_0: np.ndarray

    def copy(self) -> _Meas:
        return _Meas(dict(self.T_L_m1), self.T_L_m2, dict(self.nests), dict(self.T_c_m1),
                     self.T_c_m2, self.T_m2_0)


@dataclass
class _Ctx:
    robot: object
    tracker: TrackerData
    K: int
    setup: str
    sweeps: dict  # joint -> tuple of config ids
    q: dict  # joint -> (n,) commanded angle per sweep config
    freeze: dict  # joint -> tuple of nest names (link joint-1)
    moving: dict  # joint -> ("marker-1",) or nest names on link joint
    half_plate: float
    dual_configs: tuple
    axis_points: str
    min_arc_deg: float
    set_sigma: dict = field(default_factory=dict)


def _virtual_points(T, s, which):
    o = T[:3, 3]
    if which == "origin":
        return [o]
    return [o, o + s * T[:3, 0], o + s * T[:3, 1], o + s * T[:3, 2]]


def _stage_axis(ctx: _Ctx, m: _Meas, joint: int, force: bool, start=None):
    ids = ctx.sweeps[joint]
    names = ctx.freeze[joint]
    A = {}
    if names:
        A = freeze_transforms({(c, n): m.nests[(c, n)] for c in ids for n in names}, ids,
                              ctx.setup)
    if ctx.moving[joint] == ("marker-1",):
        pts = [_virtual_points(A.get(c, np.eye(4)) @ m.T_L_m1[c], ctx.half_plate,
                               ctx.axis_points) for c in ids]
        sets = [np.array([p[i] for p in pts]) for i in range(len(pts[0]))]
        sig = ctx.set_sigma.get((joint, "marker-1"))
        if sig is not None:
            sig = sig[:len(sets)]
    else:
        sets = []
        for n in ctx.moving[joint]:
            P = np.array([m.nests[(c, n)] for c in ids])
            if A:
                P = np.array([A[c][:3, :3] @ p + A[c][:3, 3] for c, p in zip(ids, P)])
            sets.append(P)
        sig = ctx.set_sigma.get((joint, "nests"))
    ax = joint_axis(joint, sets, ctx.q[joint], ids, sigma_mm=sig, min_arc_deg=ctx.min_arc_deg,
                    force=force, frozen_by=names if A else (), moving=ctx.moving[joint],
                    start=start)
    return A, ax


def _mean_pose(Ts) -> np.ndarray:
    Ts = np.asarray(Ts)
    return se3.make_T(se3.chordal_mean_rotation(Ts[:, :3, :3]), Ts[:, :3, 3].mean(axis=0))


def _solve(ctx: _Ctx, m: _Meas, force: bool, base: dict | None = None, dirty=None) -> dict:
    """Run the chain (all stages, or those in ``dirty`` on top of ``base``)."""
    K = ctx.K
    out = dict(base) if base else {}
    dirty = {"axisK", "axisK1", "dual", "direct"} if dirty is None else set(dirty)
    if "axisK" in dirty:
        out["A_K"], out["axisK"] = _stage_axis(ctx, m, K, force, base and base["axisK"])
    if "axisK1" in dirty:
        out["A_K1"], out["axisK1"] = _stage_axis(ctx, m, K - 1, force, base and base["axisK1"])
    if "axisK" in dirty or "axisK1" in dirty:
        a1, a2 = out["axisK1"], out["axisK"]
        qK = ctx.tracker.q_rad(ctx.setup)[K - 1]
        out["frame"] = mdh_last_frame(a1.point, a1.direction, a2.point, a2.direction,
                                      ctx.robot, qK)
        dirty.add("TKm1")
    if "TKm1" in dirty:
        T_L_K = out["frame"].T_L_K
        qs = ctx.tracker.q_rad(ctx.setup)[K - 1]
        per = {}
        for c, qc in zip(ctx.sweeps[K], ctx.q[K]):
            T_L_Kc = T_L_K @ se3.make_T(se3.rot_z(qc - qs))
            per[c] = se3.inv(T_L_Kc) @ out["A_K"].get(c, np.eye(4)) @ m.T_L_m1[c]
        out["TKm1_per"] = per
        out["TKm1"] = _mean_pose(list(per.values()))
    if "dual" in dirty:
        per = {}
        if m.T_L_m2 is not None:
            for c in ctx.dual_configs:
                per[c] = m.T_c_m1[c] @ se3.inv(m.T_L_m1[c]) @ m.T_L_m2 @ m.T_m2_0
        out["dual_per"] = per
        out["dual"] = _mean_pose(list(per.values())) if per else None
    if "direct" in dirty:
        out["direct"] = None if m.T_c_m2 is None else m.T_c_m2 @ m.T_m2_0
    return out


def _axis_coords(ax, ref) -> np.ndarray:
    """[position across (u, v) at the reference point, tilt towards u, v] of axis ``ax``
    relative to the axis ``ref`` (4,)."""
    u, v = ref.fit.axes
    n0, p0 = ref.direction, ref.point
    n = ax.direction
    t = np.dot(p0 - ax.point, n0) / np.dot(n, n0)
    p = ax.point + t * n
    return np.array([np.dot(p - p0, u), np.dot(p - p0, v), np.dot(n - n0, u), np.dot(n - n0, v)])


_NAN6 = np.full(6, np.nan)


def _outputs(base: dict, r: dict) -> np.ndarray:
    def err(a, b):
        return _NAN6 if a is None or b is None else se3.pose_error(a, b)

    y = [err(base["dual"], r["dual"]), err(base["direct"], r["direct"]),
         err(r["dual"], r["direct"]), err(base["TKm1"], r["TKm1"]),
         _axis_coords(r["axisK"], base["axisK"]), _axis_coords(r["axisK1"], base["axisK1"]),
         np.array([r["frame"].alpha_rad, r["frame"].a_mm])]
    return np.concatenate(y)


_Y = {"dual": slice(0, 6), "direct": slice(6, 12), "d": slice(12, 18), "TKm1": slice(18, 24),
      "axisK": slice(24, 28), "axisK1": slice(28, 32), "mdh": slice(32, 34)}


def _perturb(T, i, h):
    xi = np.zeros(6)
    xi[i] = h
    return T @ se3.make_T(se3.exp_so3(xi[3:]), xi[:3])


def _jacobian(ctx: _Ctx, m: _Meas, base: dict, inputs: list, h: float = 1e-5):
    """Finite-difference Jacobian of the chain outputs w.r.t. each input block.

    inputs : list of (key, cov) with key ("T_L_m1", c) / ("T_L_m2",) / ("nest", c, n) /
    ("T_c_m1", c) / ("T_c_m2",) / ("T_m2_0",). Returns the output covariance (34, 34) and
    the per-input Jacobians.
    """
    K = ctx.K
    y0 = _outputs(base, base)
    sweepK, sweepK1 = set(ctx.sweeps[K]), set(ctx.sweeps[K - 1])
    marker_moves_K1 = ctx.moving[K - 1] == ("marker-1",)
    Sy = np.zeros((y0.size, y0.size))
    blocks = []
    for key, cov in inputs:
        kind = key[0]
        dirty = set()
        if kind == "T_L_m1":
            c = key[1]
            if c in sweepK:
                dirty |= {"axisK"}
            if c in sweepK1 and marker_moves_K1:
                dirty |= {"axisK1"}
            if c in ctx.dual_configs:
                dirty.add("dual")
        elif kind == "nest":
            c, n = key[1], key[2]
            if c in sweepK and n in ctx.freeze[K]:
                dirty.add("axisK")
            if c in sweepK1 and (n in ctx.freeze[K - 1] or n in ctx.moving[K - 1]):
                dirty.add("axisK1")
        elif kind in ("T_L_m2", "T_c_m1"):
            dirty.add("dual")
        elif kind == "T_c_m2":
            dirty.add("direct")
        elif kind == "T_m2_0":
            dirty |= {"dual", "direct"}
        if not dirty:
            continue
        dim = 3 if kind == "nest" else 6
        J = np.zeros((y0.size, dim))
        for i in range(dim):
            mm = m.copy()
            if kind == "nest":
                p = np.array(mm.nests[(key[1], key[2])], float)
                p[i] += h
                mm.nests[(key[1], key[2])] = p
            elif kind == "T_L_m1":
                mm.T_L_m1[key[1]] = _perturb(mm.T_L_m1[key[1]], i, h)
            elif kind == "T_c_m1":
                mm.T_c_m1[key[1]] = _perturb(mm.T_c_m1[key[1]], i, h)
            else:
                attr = {"T_L_m2": "T_L_m2", "T_c_m2": "T_c_m2", "T_m2_0": "T_m2_0"}[kind]
                setattr(mm, attr, _perturb(getattr(mm, attr), i, h))
            r = _solve(ctx, mm, True, base, dirty)
            J[:, i] = (_outputs(base, r) - y0) / h
        J = np.nan_to_num(J)
        Sy += J @ cov @ J.T
        blocks.append((key, J, cov))
    return Sy, blocks


# ------------------------------------------------------------------------------ public API


def _fit_markers(tracker: TrackerData, options: HandEyeOptions, issues: list):
    """Fit every marker-plate group. Returns ({(config, target): MarkerFrameFit},
    marker-2 fit or None)."""
    fits = {}
    r = tracker.smr_radius_mm
    src = tracker.path / "touches.csv"
    fixed = {}
    for (cfg, tgt), grp in sorted(tracker.points.items()):
        t = tracker.targets[tgt]
        if t.kind != "marker":
            continue
        if t.link == 0:
            fixed.setdefault(tgt, []).append(cfg)
            continue
        sig = tracker.sigma_mm(cfg, tgt)
        fits[(cfg, tgt)] = fit_marker_frame(grp, t.plate_size_mm, r, sig,
                                            label=f"{src}: configuration '{cfg}', {tgt}")
    for tgt, cfgs in fixed.items():
        pooled = {}
        for cfg in cfgs:
            for f, P in tracker.points[(cfg, tgt)].items():
                pooled.setdefault(f, []).append(P)
        pooled = {f: np.vstack(v) for f, v in pooled.items()}
        sig = float(np.sqrt(np.mean([tracker.sigma_mm(c, tgt) ** 2 for c in cfgs])))
        t = tracker.targets[tgt]
        fits[("*", tgt)] = fit_marker_frame(pooled, t.plate_size_mm, r, sig,
                                            label=f"{src}: {tgt} (all configurations)")
    for key, f in fits.items():
        sig = tracker.sigma_mm(key[0], key[1]) if key[0] != "*" else None
        if sig is None:
            cfgs = fixed.get(key[1], [])
            sig = float(np.sqrt(np.mean([tracker.sigma_mm(c, key[1]) ** 2 for c in cfgs])))
        ratio = f.rms_mm / sig
        if ratio > options.max_fit_rms_ratio:
            issues.append(f"{f.label}: the touches scatter {1e3 * f.rms_mm:.1f} um RMS about the "
                          f"plate, {ratio:.1f} x the tracker's {1e3 * sig:.1f} um (a wrong plate "
                          "size or SMR radius, a mislabelled feature, or the marker moved)")
        for axn, e in f.plate_size_error_mm.items():
            lim = max(0.05, 5 * sig)
            if abs(e) > lim:
                issues.append(f"{f.label}: the rims are {e * 1e3:+.0f} um from the declared "
                              f"plate size along {axn} (check plate_size_mm and smr_radius_mm)")
    return fits


def _check_tracker(robot, tracker: TrackerData) -> tuple[dict, dict]:
    """The sweeps of joints K and K-1 and their commanded angles, after checking that the
    tracker job fits the robot and has marker-1 on the last link, touched at every angle of
    joint K. Returns ({joint: config ids}, {joint: (n,) rad})."""
    K = robot.k
    if K < 2:
        raise InputError("the hand-eye procedure needs an arm with at least 2 joints")
    if tracker.configs.k != K:
        raise InputError(f"tracker configurations have {tracker.configs.k} joints, the robot "
                         f"has {K}", path=tracker.path)
    tdir = tracker.path
    sweeps, q = {}, {}
    for j in (K, K - 1):
        sw = tracker.sweep(j)
        if sw is None:
            raise InputError(f"tracker.json has no sweep of joint {j} (the procedure turns joint "
                             f"{K} and joint {K - 1}, see docs/TRACKER.md)", path=tdir)
        sweeps[j] = sw.configs
        q[j] = np.array([tracker.q_rad(c)[j - 1] for c in sw.configs])
    for c in sweeps[K]:
        if not tracker.has(c, "marker-1"):
            raise InputError(f"configuration '{c}' of the sweep of joint {K} has no marker-1 "
                             "touches", path=tdir / "touches.csv")
    if "marker-1" not in tracker.targets:
        raise InputError("no 'marker-1' target in tracker.json", path=tdir)
    if tracker.targets["marker-1"].link != K:
        raise InputError(f"marker-1 is declared on link {tracker.targets['marker-1'].link}; the "
                         f"procedure needs it on the last link ({K})", path=tdir / "tracker.json")
    return sweeps, q


def _nest_readings(tracker: TrackerData) -> tuple[dict, dict]:
    """Every nest reading {(config, nest): (3,) mm} and its 1-sigma per coordinate (mm)."""
    nests, nest_sigma = {}, {}
    for (c, t), grp in tracker.points.items():
        if tracker.targets[t].kind == "nest":
            nests[(c, t)] = grp[NEST_FEATURE][0]
            nest_sigma[(c, t)] = float(tracker.noise.sigma_mm(
                grp[NEST_FEATURE], tracker.n_readings[(c, t)][NEST_FEATURE])[0])
    return nests, nest_sigma


def _frozen_and_moving(tracker: TrackerData, K: int, sweeps: dict, nests: dict, T_L_m1: dict,
                       warnings: list) -> tuple[dict, dict]:
    """Per swept joint: the nests on the link before it that take out the arm's motion
    (none when fewer than 3 were read at every angle) and the points that trace its arcs
    (marker-1, or for joint K-1 the nests on link K-1 when there are any)."""

    def nests_everywhere(link, ids):
        return tuple(n for n in tracker.targets_on(link, "nest")
                     if all((c, n) in nests for c in ids))

    freeze, moving = {}, {}
    for j in (K, K - 1):
        freeze[j] = nests_everywhere(j - 1, sweeps[j]) if j - 1 >= 1 else ()
        if len(freeze[j]) < 3:
            if freeze[j]:
                warnings.append(f"only {len(freeze[j])} nest(s) on link {j - 1} read at every "
                                f"angle of joint {j}: at least 3 are needed to take out the arm's "
                                "motion")
            freeze[j] = ()
    for j in (K, K - 1):
        if not freeze[j]:
            warnings.append(
                f"Z{j} is fitted without nests on link {j - 1}: the arcs include the arm's "
                f"elastic deflection while joint {j} turned (on the synthetic paper arm ~20 mrad"
                f" of tilt); glue 3-4 nests on link {j - 1} and read them at every angle "
                "(docs/TRACKER.md)" + (" -- this affects T_K_m1 directly" if j == K else
                                       " -- this affects only the convention part of F_K"))
    moving[K] = ("marker-1",)
    on_link = nests_everywhere(K - 1, sweeps[K - 1])
    if on_link:
        moving[K - 1] = on_link
    else:
        for c in sweeps[K - 1]:
            if c not in T_L_m1:
                raise InputError(f"configuration '{c}' of the sweep of joint {K - 1} has neither "
                                 f"marker-1 touches nor nests on link {K - 1}",
                                 path=tracker.path / "touches.csv")
        moving[K - 1] = ("marker-1",)
    return freeze, moving


@dataclass
class _Camera:
    """The camera side: marker-1 poses by configuration, the marker-2 poses, the
    configurations of the dual-target route and the mean marker-2 pose with its covariance
    (None without marker-2 poses)."""

    cam1: dict
    cam2: list
    dual_configs: tuple
    T_c_m2: np.ndarray | None
    cov_c_m2: np.ndarray | None


def _mean_marker2(cam2: list, options: HandEyeOptions, warnings: list):
    """Mean camera pose of the static marker-2 and the covariance (6, 6) of that mean (its
    std columns, else the spread of the poses; plus the vision floor)."""
    if not cam2:
        return None, None
    Ts = np.array([r.T_c_m for r in cam2])
    T_c_m2 = _mean_pose(Ts)
    covs = [r.cov_body() for r in cam2]
    covs = [c for c in covs if c is not None]
    if covs:
        cov_c_m2 = np.mean(covs, axis=0) / len(cam2)
    else:
        d = se3.pose_error(T_c_m2, Ts)
        cov_c_m2 = (np.cov(d.T) / len(cam2) if len(cam2) > 2
                    else np.diag([1e-4] * 3 + [1e-8] * 3))
        warnings.append("marker-2 camera poses have no std columns: their spread is used")
    fl = options.vision_floor_mm ** 2, options.vision_floor_rad ** 2
    return T_c_m2, cov_c_m2 + np.diag([fl[0]] * 3 + [fl[1]] * 3)


def _camera_side(tracker: TrackerData, poses_cam: PosesCam | None, T_L_m1: dict, m2,
                 options: HandEyeOptions, warnings: list) -> _Camera:
    """Which camera poses feed the dual-target and direct routes; InputError when neither
    route is possible."""
    if poses_cam is None:
        raise InputError("no camera poses: T_c_0 needs poses_cam.csv (elastocal vision)")
    cam1 = poses_cam.by_role("marker-1")
    cam2 = list(poses_cam.by_role("marker-2").values())
    wanted = tracker.camera_configs or tuple(tracker.configs.config)
    dual_cfgs = tuple(c for c in wanted if c in cam1 and c in T_L_m1)
    if m2 is None:
        warnings.append("marker-2 was not touched: no dual-target T_c_0")
        dual_cfgs = ()
    elif not dual_cfgs:
        warnings.append(
            "no camera pose of marker-1 at the tracker's set-up configurations "
            f"({', '.join(wanted[:4])}{'...' if len(wanted) > 4 else ''}) in "
            f"{poses_cam.path}: the dual-target route is skipped (render/photograph and "
            "process images/<config> for them)")
    T_c_m2, cov_c_m2 = _mean_marker2(cam2, options, warnings)
    if not dual_cfgs and T_c_m2 is None:
        raise InputError("T_c_0 cannot be computed: no camera pose of marker-2 and no camera pose "
                         "of marker-1 at a tracker set-up configuration", path=poses_cam.path)
    return _Camera(cam1, cam2, dual_cfgs, T_c_m2, cov_c_m2)


def _arc_sigma(fits: dict, tracker: TrackerData, K: int, sweeps: dict, moving: dict,
               nest_sigma: dict) -> dict:
    """Per-set 1-sigma of the arc points (for the axis fits' chi-square diagnostics):
    marker-1's origin and its three virtual points, or each nest on link K-1."""
    set_sigma = {}
    sK = [fits[(c, "marker-1")] for c in sweeps[K]]
    half = 0.5 * tracker.targets["marker-1"].plate_size_mm
    so = float(np.sqrt(np.mean([np.mean(np.diag(f.T_L_m[:3, :3] @ f.cov[:3, :3] @ f.T_L_m[:3, :3].T))
                                for f in sK])))
    sr = float(np.sqrt(np.mean([np.mean(np.diag(f.cov[3:, 3:])) for f in sK])))
    st = math.hypot(so, half * sr)
    set_sigma[(K, "marker-1")] = [so, st, st, st]
    set_sigma[(K - 1, "marker-1")] = [so, st, st, st]
    if moving[K - 1] != ("marker-1",):
        set_sigma[(K - 1, "nests")] = [float(np.sqrt(np.mean([nest_sigma[(c, n)] ** 2
                                                               for c in sweeps[K - 1]])))
                                       for n in moving[K - 1]]
    return set_sigma


def _uncertainty_inputs(fits: dict, m2, nests: dict, nest_sigma: dict, cam: _Camera,
                        T_m2_0_sigma, options: HandEyeOptions, warnings: list) -> list:
    """The independent inputs of the chain with their covariances, as :func:`_jacobian`
    takes them: [(key, cov)]."""
    inputs = []
    for (c, t), f in fits.items():
        if t == "marker-1":
            inputs.append((("T_L_m1", c), f.cov))
    if m2 is not None:
        inputs.append((("T_L_m2",), m2.cov))
    for key in nests:
        inputs.append((("nest", key[0], key[1]), np.eye(3) * nest_sigma[key] ** 2))
    fl = options.vision_floor_mm, options.vision_floor_rad
    for c in cam.dual_configs:
        cv = cam.cam1[c].cov_body(*fl)
        if cv is None:
            warnings.append(f"camera pose of marker-1 at '{c}' has no std: 0.02 mm / 0.1 mrad "
                            "assumed")
            R = cam.cam1[c].T_c_m[:3, :3]
            B = np.zeros((6, 6))
            B[:3, :3] = B[3:, 3:] = R.T
            cv = B @ np.diag([0.02**2] * 3 + [1e-4**2] * 3) @ B.T
        inputs.append((("T_c_m1", c), cv))
    if cam.T_c_m2 is not None:
        inputs.append((("T_c_m2",), cam.cov_c_m2))
    s_mm = T_m2_0_sigma[0] if T_m2_0_sigma[0] is not None else options.m2_sigma_mm
    s_rad = T_m2_0_sigma[1] if T_m2_0_sigma[1] is not None else options.m2_sigma_rad
    if s_mm > 0 or s_rad > 0:
        inputs.append((("T_m2_0",), np.diag([s_mm**2] * 3 + [s_rad**2] * 3)))
    return inputs


def _disagreement(consistency: dict) -> str:
    return (f"the dual-target and direct T_c_0 disagree by {consistency['diff_pos_mm']*1e3:.0f}"
            f" um and {consistency['diff_rot_mrad']:.3f} mrad, expected "
            f"{consistency['expected_pos_mm']*1e3:.0f} um and "
            f"{consistency['expected_rot_mrad']:.3f} mrad (chi2 p = "
            f"{consistency['p_value']:.2g}): check T_m2_0 in setup.json, the marker-2 touches "
            "and the camera poses")


def _routes(base: dict, Sy: np.ndarray, blocks: list, cam: _Camera, options: HandEyeOptions,
            issues: list):
    """The T_c_0 estimates of the dual-target, direct and combined routes (None where not
    available), their consistency check, and the weight W of the combination (or None)."""
    Y = _Y
    routes = {"dual-target": None, "direct": None, "combined": None}
    if base["dual"] is not None:
        routes["dual-target"] = Estimate(base["dual"], Sy[Y["dual"], Y["dual"]], "dual-target",
                                         len(cam.dual_configs), "T_c_m1 inv(T_L_m1) T_L_m2 T_m2_0, "
                                         "mean over the photographed set-up configurations")
    if base["direct"] is not None:
        routes["direct"] = Estimate(base["direct"], Sy[Y["direct"], Y["direct"]], "direct",
                                    len(cam.cam2), "T_c_m2 T_m2_0, T_c_m2 averaged over the "
                                    "configurations")
    consistency, W = {"available": False}, None
    if routes["dual-target"] is None or routes["direct"] is None:
        return routes, consistency, W
    d = se3.pose_error(base["dual"], base["direct"])
    Sd = Sy[Y["d"], Y["d"]]
    consistency = _consistency(d, Sd, options.p_min)
    if options.uncertainty and np.all(np.isfinite(Sd)):
        A = Sy[Y["dual"], Y["dual"]]
        C = Sy[Y["dual"], Y["direct"]]
        W = (A - C) @ np.linalg.pinv(Sd)
        consistency["combine_weight_W"] = W.tolist()
        wd = W @ d
        T_comb = base["dual"] @ se3.make_T(se3.exp_so3(wd[3:]), wd[:3])
        Jc = []
        for key, J, cov in blocks:
            Jc.append((key, J[Y["dual"]] + W @ J[Y["d"]], J[Y["TKm1"]], cov))
        S_comb = sum(a @ cov @ a.T for _, a, _, cov in Jc)
        routes["combined"] = Estimate(T_comb, S_comb, "combined", 2,
                                      "inverse-covariance weighted mean of dual-target and "
                                      "direct")
    if not consistency["consistent"]:
        issues.append(_disagreement(consistency))
    return routes, consistency, W


def _choose_route(routes: dict, consistency: dict, options: HandEyeOptions,
                  warnings: list) -> str:
    """The route whose T_c_0 is used: the one asked for, else the one that is available
    (combined falls back to dual-target when the routes disagree)."""
    want = options.method
    if want == "combined" and routes["combined"] is None:
        want = "dual-target" if routes["dual-target"] is not None else "direct"
    if want == "combined" and not consistency.get("consistent", True):
        want = "dual-target"
    if routes[want] is None:
        alt = "direct" if want == "dual-target" else "dual-target"
        if routes[alt] is None:
            raise InputError(f"T_c_0 by the {want} route is not available")
        warnings.append(f"the {want} route is not available: T_c_0 from the {alt} route")
        want = alt
    return want


def _joint_covariance(blocks: list, want: str, W) -> np.ndarray:
    """Covariance (12, 12) of [xi(T_c_0) of route ``want``, xi(T_K_m1)]."""
    Y = _Y
    cov_joint = np.zeros((12, 12))
    for _key, J, cov in blocks:
        if want == "combined":
            Jt = J[Y["dual"]] + W @ J[Y["d"]]
        else:
            Jt = J[Y["dual" if want == "dual-target" else "direct"]]
        G = np.vstack([Jt, J[Y["TKm1"]]])
        cov_joint += G @ cov @ G.T
    return cov_joint


def _T_K_m1(base: dict, Sy: np.ndarray, fits: dict, K: int, warnings: list,
            issues: list) -> tuple[Estimate, dict]:
    """``T_K_m1`` (the mean over the joint-K sweep) and the spread of its per-angle values;
    a spread of the components that are not a convention (z along Z_K, tilts about x_K,
    y_K) beyond what the marker fits explain is a warning, far beyond it an issue."""
    per = base["TKm1_per"]
    T_K_m1 = base["TKm1"]
    dev = np.array([se3.pose_error(T_K_m1, T) for T in per.values()])
    R = T_K_m1[:3, :3]
    dpos = dev[:, :3] @ R.T  # in frame K
    drot = dev[:, 3:] @ R.T
    spread = {"std_pos_mm": dpos.std(axis=0, ddof=1).tolist(),
              "std_rot_mrad": (1e3 * drot.std(axis=0, ddof=1)).tolist(),
              "max_pos_mm": float(np.max(np.linalg.norm(dpos, axis=1))),
              "max_rot_mrad": float(1e3 * np.max(np.linalg.norm(drot, axis=1))),
              "note": f"deviations of the per-angle T_{K}_m1 from their mean, in frame {K}; the "
                      f"rotation about z{K} includes joint {K}'s elastic angle error"}
    est_K = Estimate(T_K_m1, Sy[_Y["TKm1"], _Y["TKm1"]], f"tracker sweep of joint {K}",
                     len(per), "mean over the angles of the sweep")
    exp = []
    for c in per:
        Cm = fits[(c, "marker-1")].cov
        Rm = per[c][:3, :3]
        exp.append([np.diag(Rm @ Cm[:3, :3] @ Rm.T)[2]] + list(np.diag(Rm @ Cm[3:, 3:] @ Rm.T)[:2]))
    exp = np.sqrt(np.mean(exp, axis=0))
    obs = np.array([spread["std_pos_mm"][2], *(np.asarray(spread["std_rot_mrad"][:2]) * 1e-3)])
    spread["expected_std_z_mm_rx_ry_rad"] = exp.tolist()
    lim = 3.0 * exp + np.array([0.002, 2e-5, 2e-5])
    if len(per) > 2 and np.any(obs > lim):
        # far beyond the noise: the mean is off by about as much (not trusted)
        (issues if np.any(obs > 5 * lim) else warnings).append(
            f"T_{K}_m1 varies over the angles of joint {K} more than the tracker noise explains "
            f"(z {1e3 * obs[0]:.1f} um, tilts {1e3 * obs[1]:.3f} / {1e3 * obs[2]:.3f} mrad RMS; "
            f"expected {1e3 * exp[0]:.1f} um, {1e3 * exp[1]:.3f} / {1e3 * exp[2]:.3f} mrad): the "
            f"arm moved while joint {K} turned (nests on link {K - 1}?), or the marker moved "
            "under the SMR")
    return est_K, spread


def _alpha_check(lf, K: int, issues: list) -> None:
    """The tracker axes' alpha_K far from robot.toml's: wrong numbering or labels."""
    if abs(math.degrees(math.remainder(lf.alpha_rad - lf.alpha_nominal_rad, 2 * math.pi))) > 10:
        issues.append(f"the tracker axes Z{K - 1}, Z{K} make alpha_{K} = "
                      f"{math.degrees(lf.alpha_rad):.2f} deg but robot.toml says "
                      f"{math.degrees(lf.alpha_nominal_rad):.2f} deg: wrong joint numbering or "
                      "sweep labels?")


def _raise_if_untrusted(issues: list, options: HandEyeOptions) -> None:
    if issues and not options.force:
        raise InputError(issues[0] + (f" (and {len(issues) - 1} more problem(s))"
                                      if len(issues) > 1 else "")
                         + "; use --force to write the result anyway")


def _settings(options: HandEyeOptions, tracker: TrackerData, cam: _Camera) -> dict:
    return {"method_requested": options.method, "axis_points": options.axis_points,
            "min_arc_deg": options.min_arc_deg, "force": options.force,
            "vision_floor_mm": options.vision_floor_mm,
            "vision_floor_rad": options.vision_floor_rad,
            "smr_radius_mm": tracker.smr_radius_mm,
            "tracker_sigma_rule": "MPE(d)/2 per coordinate" if tracker.noise.sigma_um is None
            else f"{tracker.noise.sigma_um} um", "setup_config": tracker.setup_config,
            "dual_target_configs": list(cam.dual_configs),
            "n_marker2_camera_poses": len(cam.cam2)}


def solve_handeye(robot, tracker: TrackerData, poses_cam: PosesCam | None, T_m2_0,
                  options: HandEyeOptions | None = None, configs=None, dataset: str = "",
                  T_m2_0_sigma=(None, None)) -> HandEyeResult:
    """The hand-eye computation on loaded inputs (see :func:`compute_handeye`).

    robot : calib.robot.Robot; tracker : read_tracker(...); poses_cam : read_poses_cam(...)
    or None (no camera routes: T_c_0 cannot be computed and InputError is raised);
    T_m2_0 : (4, 4) known base pose in the marker-2 frame; configs : the calibration
    configurations (PoseTable) for the classic solvers (optional).
    """
    options = options or HandEyeOptions()
    K = robot.k
    sweeps, q = _check_tracker(robot, tracker)
    warnings: list[str] = []
    issues: list[str] = []  # make a transform untrustworthy (errors unless force)
    # ---- the tracker side: marker fits, nests, which points trace which arcs
    fits = _fit_markers(tracker, options, issues)
    T_L_m1 = {c: f.T_L_m for (c, t), f in fits.items() if t == "marker-1"}
    m2 = fits.get(("*", "marker-2"))
    nests, nest_sigma = _nest_readings(tracker)
    freeze, moving = _frozen_and_moving(tracker, K, sweeps, nests, T_L_m1, warnings)
    cam = _camera_side(tracker, poses_cam, T_L_m1, m2, options, warnings)
    # ---- the chain and its uncertainty
    meas = _Meas(T_L_m1, None if m2 is None else m2.T_L_m, nests,
                 {c: cam.cam1[c].T_c_m for c in cam.dual_configs}, cam.T_c_m2,
                 np.asarray(T_m2_0, float))
    ctx = _Ctx(robot, tracker, K, tracker.setup_config, sweeps, q, freeze, moving,
               0.5 * tracker.targets["marker-1"].plate_size_mm, cam.dual_configs,
               options.axis_points, options.min_arc_deg,
               _arc_sigma(fits, tracker, K, sweeps, moving, nest_sigma))
    base = _solve(ctx, meas, options.force)
    for key in ("axisK", "axisK1"):
        warnings.extend(base[key].warnings)
    inputs = _uncertainty_inputs(fits, m2, nests, nest_sigma, cam, T_m2_0_sigma, options,
                                 warnings)
    if options.uncertainty:
        Sy, blocks = _jacobian(ctx, meas, base, inputs)
    else:
        Sy, blocks = np.full((34, 34), np.nan), []
    # ---- T_c_0 by each route, the one used, T_K_m1
    routes, consistency, W = _routes(base, Sy, blocks, cam, options, issues)
    want = _choose_route(routes, consistency, options, warnings)
    cov_joint = (_joint_covariance(blocks, want, W) if options.uncertainty
                 else np.full((12, 12), np.nan))
    est_K, spread = _T_K_m1(base, Sy, fits, K, warnings, issues)
    # ---- checks
    cam_cov = {key[1]: cov for key, cov in inputs if key[0] == "T_c_m1"}
    _dual_outliers(base, meas, fits, cam_cov, warnings, issues)
    frame_check = _frame_check(robot, tracker, base, meas, issues, options)
    _alpha_check(base["frame"], K, issues)
    classic, classic_inputs = [], {"n": 0}
    if options.classic and configs is not None and poses_cam is not None:
        classic, classic_inputs = _run_classic(robot, configs, cam.cam1)
    _raise_if_untrusted(issues, options)
    Y = _Y
    return HandEyeResult(
        dataset=dataset, K=K, T_c_0=routes[want], routes=routes,
        T_c_0_per_config=dict(base["dual_per"]),
        T_K_m1=est_K, T_K_m1_per_config=dict(base["TKm1_per"]), T_K_m1_spread=spread,
        cov_joint=cov_joint,
        axes={K: base["axisK"], K - 1: base["axisK1"]},
        axes_cov={K: Sy[Y["axisK"], Y["axisK"]], K - 1: Sy[Y["axisK1"], Y["axisK1"]]},
        last_frame=base["frame"], marker_fits=fits, consistency=consistency, classic=classic,
        classic_inputs=classic_inputs, frame_check=frame_check,
        warnings=tuple(warnings + (issues if options.force else [])),
        trusted=not issues, untrusted_reasons=tuple(issues),
        settings=_settings(options, tracker, cam),
    )


def _dual_outliers(base, meas, fits, cam_cov, warnings, issues):
    """Each photographed configuration's dual-target T_c_0 against the mean of the others,
    in units of its own uncertainty (camera pose + marker-1 fit): a configuration where the
    marker moved between the pictures and the touches, or a wrong detection, stands out."""
    per = base["dual_per"]
    if len(per) < 3:
        return
    worst = (0.0, None, None)
    for c, T in per.items():
        others = [per[o] for o in per if o != c]
        d = se3.pose_error(_mean_pose(others), T)
        T_0_m1 = se3.inv(se3.inv(meas.T_L_m1[c]) @ meas.T_L_m2 @ meas.T_m2_0)
        A = se3.adjoint(T_0_m1)
        C = A @ (cam_cov[c] + fits[(c, "marker-1")].cov) @ A.T
        C = C * (1.0 + 1.0 / len(others))
        z2 = float(d @ np.linalg.solve(C, d))
        if z2 > worst[0]:
            worst = (z2, c, d)
    z2, c, d = worst
    if z2 > 40.0:  # chi2(6) beyond p ~ 1e-6
        msg = (f"the dual-target T_c_0 of configuration '{c}' is {1e3 * np.linalg.norm(d[:3]):.0f}"
               f" um / {1e3 * np.linalg.norm(d[3:]):.3f} mrad from the other configurations' "
               f"(chi2(6) = {z2:.0f}): did marker-1 move between the pictures and the touches, "
               "or is its camera pose wrong?")
        (issues if z2 > 400.0 else warnings).append(msg)


def _consistency(d, Sd, p_min) -> dict:
    from scipy.stats import chi2

    out = {"available": True,
           "diff_pos_mm": float(np.linalg.norm(d[:3])),
           "diff_rot_mrad": float(1e3 * np.linalg.norm(d[3:])),
           "diff_body_twist_mm_rad": d.tolist(),
           "note": "direct minus dual-target, in the base frame; the shared T_m2_0 cancels"}
    if np.all(np.isfinite(Sd)):
        c2 = float(d @ np.linalg.pinv(Sd) @ d)
        p = float(chi2.sf(c2, 6))
        out.update({"expected_pos_mm": float(np.sqrt(np.trace(Sd[:3, :3]))),
                    "expected_rot_mrad": float(1e3 * np.sqrt(np.trace(Sd[3:, 3:]))),
                    "z_scores": (d / np.sqrt(np.diag(Sd))).tolist(),
                    "chi2": c2, "p_value": p, "consistent": p >= p_min})
    else:
        out.update({"expected_pos_mm": float("nan"), "expected_rot_mrad": float("nan"),
                    "chi2": float("nan"), "p_value": float("nan"), "consistent": True})
    return out


def _frame_check(robot, tracker, base, meas, issues, options) -> dict:
    """Compare the tracker axes with the nominal kinematics at the set-up configuration."""
    if meas.T_L_m2 is None:
        return {}
    from calib.kinematics import frames_of

    K = robot.k
    T_L_0 = meas.T_L_m2 @ meas.T_m2_0
    F = frames_of(robot, tracker.q_rad(tracker.setup_config)[None])[0]
    out = {}
    for j, key in ((K, "axisK"), (K - 1, "axisK1")):
        ax = base[key]
        z0 = T_L_0[:3, :3].T @ ax.direction
        p0 = se3.inv(T_L_0)[:3, :3] @ ax.point + se3.inv(T_L_0)[:3, 3]
        zn, on = F[j][:3, 2], F[j][:3, 3]
        ang = math.degrees(math.acos(float(np.clip(np.dot(z0, zn), -1, 1))))
        dist = float(np.linalg.norm(np.cross(on - p0, z0)))
        out[f"Z{j}_vs_nominal_deg"] = ang
        out[f"Z{j}_distance_from_nominal_origin_mm"] = dist
        if ang > 15.0:
            issues.append(f"Z{j} from the tracker is {ang:.1f} deg from the nominal kinematics' "
                          f"Z{j} at the set-up configuration (expected a few deg): wrong joint "
                          "numbering, angle signs, or T_m2_0?")
    out["note"] = ("axes in the base frame via T_L_0 = T_L_m2 T_m2_0, against robot.toml's "
                   "nominal kinematics at the set-up configuration (differences of a few deg "
                   "and mm are the arm's geometric errors and deflection)")
    return out


def _run_classic(robot, configs, cam1):
    from calib.kinematics import frames_of

    from .classic import classic_hand_eye

    ids = [c for c in configs.config if c in cam1]
    if len(ids) < 3:
        return [], {"n": len(ids), "note": "fewer than 3 configurations with a marker-1 pose"}
    idx = [configs.config.index(c) for c in ids]
    T_0_K = frames_of(robot, configs.q_rad[idx])[:, -1]
    T_c_m1 = np.array([cam1[c].T_c_m for c in ids])
    res = classic_hand_eye(T_0_K, T_c_m1)
    return res, {"n": len(ids), "kinematics": "nominal (robot.toml, commanded angles)",
                 "note": "what a standard hand-eye calibration would give on this arm"}


def compute_handeye(dataset_dir, poses_cam=None, options: HandEyeOptions | None = None,
                    markers=None) -> HandEyeResult:
    """Hand-eye transforms of a dataset folder (docs/DATASET.md, docs/TRACKER.md).

    dataset_dir : the dataset (robot.toml, setup.json, configs.csv, tracker/)
    poses_cam : path of a poses_cam.csv, a loaded PosesCam, or None to look for
        ``dataset_dir/poses_cam.csv``
    markers : the marker definitions, e.g. ``vision.MarkerSet.load(dataset/markers.json)``;
        anything with ``by_role(role)`` (a definition with ``.size_mm``, InputError when
        there is none) and ``by_id(marker_id)`` (a definition with ``.role``, or None). The
        tracker's marker targets and the camera rows are checked against it, and plates
        without ``plate_size_mm`` take the marker's size; None skips the checks (then
        tracker.json must give every plate size). This package reads no image formats.
    Returns a :class:`HandEyeResult` (``T_c_0``, ``T_K_m1`` with covariances, axes, checks,
    the classic solvers). Raises InputError for bad or untrustworthy input (unless
    ``options.force``).
    """
    from calib.posetable import read_pose_table
    from calib.robot import load_robot

    options = options or HandEyeOptions()
    f = dataset_files(dataset_dir)
    robot = load_robot(f.robot)
    setup = load_setup(f.setup)
    tracker = read_tracker(f.tracker, k=robot.k, markers=markers)
    if poses_cam is None:
        cand = f.root / "poses_cam.csv"
        if not cand.is_file():
            raise InputError("no camera poses given and no poses_cam.csv in the dataset "
                             "(run 'elastocal vision --dataset DIR --out poses_cam.csv')",
                             path=f.root)
        poses_cam = cand
    if not isinstance(poses_cam, PosesCam):
        poses_cam = read_poses_cam(poses_cam, markers)
    configs = read_pose_table(f.configs, k=robot.k, require_poses=False) \
        if f.configs.is_file() else None
    return solve_handeye(robot, tracker, poses_cam, setup["T_m2_0"], options, configs,
                         dataset=str(f.root),
                         T_m2_0_sigma=(setup.get("T_m2_0_sigma_mm"),
                                       setup.get("T_m2_0_sigma_rad")))


def with_options(options: HandEyeOptions, **changes) -> HandEyeOptions:
    """Copy of ``options`` with some fields changed."""
    return replace(options, **changes)
