"""The hand-eye computation: tracker fits -> joint axes -> F_K -> ``T_K_m1``; camera +
tracker -> ``T_c_0`` (dual-target, direct, combined); the classic solvers for comparison;
first-order uncertainty of everything.

This module reads the dataset, fits the tracker targets, decides which points trace
which arcs and which camera poses feed which route, and checks the result. The chain after
the per-target fits and its first-order uncertainty (finite-difference Jacobian through
every stage) are in :mod:`handeye.uncertainty`.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from calib.utils import se3
from calib.utils.errors import InputError
from handeye.axes import MIN_ARC_DEG
from handeye.checks import angle_check, arc_check, dual_scatter_check, marker_fit_checks, route_check
from handeye.markerframe import fit_marker_frame
from handeye.poses_cam import PosesCam, read_poses_cam
from handeye.result import Estimate, HandEyeResult
from handeye.trackerfile import NEST_FEATURE, TrackerData, read_tracker
from handeye.trust import TrustPolicy, goals_verdict, inflation
from handeye.uncertainty import (
    OUTPUT_SLICES,
    ChainContext,
    ChainInputs,
    chain_jacobian,
    joint_covariance,
    joint_jacobian,
    mean_pose,
    output_layout,
    solve_chain,
)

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
    p_warn, p_refuse, ratio_refuse : a consistency check whose chi-square probability
        falls below ``p_warn`` inflates the 1-sigma of what it concerns by its Birge ratio
        sqrt(chi2 / dof); below ``p_refuse``, or at a ratio of ``ratio_refuse`` or more, the
        result is not trusted (:mod:`handeye.trust`)
    max_fit_rms_ratio : a marker fit whose touches scatter this many times the tracker's
        sigma or more is not trusted (a wrong plate size, SMR radius or touch label); below
        it an excess inflates that fit's covariance
    goals : {"T_c_0": (mm, mrad), "T_K_m1": (mm, mrad)} the RMS errors the summary says are
        met or not given the reported sigma (default: the README's, ``handeye.trust.GOALS``)
    classic : also run the OpenCV solvers with the nominal kinematics
    uncertainty : propagate the uncertainty (the finite-difference Jacobian, ~1 s); without
        it the checks that need it (arcs, angles, dual-target configurations, routes) are
        not evaluated -- for Monte Carlo loops that only want the estimates
    """

    method: str = "combined"
    axis_points: str = "frame"
    min_arc_deg: float = MIN_ARC_DEG
    force: bool = False
    vision_floor_mm: float = 0.005
    vision_floor_rad: float = 1e-5
    m2_sigma_mm: float = 0.0
    m2_sigma_rad: float = 0.0
    p_warn: float = 1e-3
    p_refuse: float = 1e-6
    ratio_refuse: float = 10.0
    max_fit_rms_ratio: float = 3.0
    goals: dict | None = None
    classic: bool = True
    uncertainty: bool = True

    @property
    def policy(self) -> TrustPolicy:
        return TrustPolicy(self.p_warn, self.p_refuse, self.ratio_refuse,
                           self.max_fit_rms_ratio)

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
    from calib.utils.fileio import read_json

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
    optional ``T_K_m1_nominal`` and ``T_m2_0_sigma_mm`` /
    ``T_m2_0_sigma_rad``."""
    from calib.utils.fileio import read_json

    d = read_json(path, "set-up file")
    if not isinstance(d, dict):
        raise InputError("expected a JSON object", path=path)
    if "T_m2_0" not in d:
        raise InputError("missing 'T_m2_0' (pose of the robot base in the marker-2 frame)",
                         path=path)
    out = {"T_m2_0": _rigid(d["T_m2_0"], "T_m2_0", path)}
    if "T_K_m1_nominal" in d:
        out["T_K_m1_nominal"] = _rigid(d["T_K_m1_nominal"], "T_K_m1_nominal", path)
    for key in ("T_m2_0_sigma_mm", "T_m2_0_sigma_rad"):
        if key in d:
            v = d[key]
            if isinstance(v, bool) or not isinstance(v, int | float) or not v >= 0:
                raise InputError(f"'{key}' must be a number >= 0", path=path)
            out[key] = float(v)
    return out


# ------------------------------------------------------------------------------ public API


def _fit_markers(tracker: TrackerData) -> tuple[dict, dict]:
    """Fit every marker-plate group (a fixed target's touches of every configuration
    pooled, under the key ("*", target)). Returns ({key: MarkerFrameFit}, {key: the
    declared 1-sigma (mm) per coordinate of its touches})."""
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
    sigma = {}
    for key in fits:
        cfgs = fixed.get(key[1], []) if key[0] == "*" else [key[0]]
        sigma[key] = float(np.sqrt(np.mean([tracker.sigma_mm(c, key[1]) ** 2 for c in cfgs])))
    return fits, sigma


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
    if not freeze[K - 1]:
        warnings.append(
            f"Z{K - 1} is fitted without nests on link {K - 2}: the arcs include the arm's "
            f"elastic deflection while joint {K - 1} turned; glue 3-4 nests on link {K - 2} and "
            "read them at every angle (docs/TRACKER.md) -- this affects only the convention "
            f"part of F_{K} (its rotation about and shift along Z{K}, which the identification "
            f"absorbs into z0_{K} and d_{K})")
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
    T_c_m2 = mean_pose(Ts)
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
                        T_m2_0_sigma, options: HandEyeOptions, warnings: list,
                        size_sigma_rel=None) -> list:
    """The independent inputs of the chain with their covariances, as :func:`_jacobian`
    takes them: [(key, cov)]. ``size_sigma_rel`` {role: relative 1-sigma of the printed
    marker's size}: a marker printed larger is seen farther away in every picture."""
    inputs = [(("size", role), np.array([[s**2]])) for role, s in (size_sigma_rel or {}).items()
              if s > 0]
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


def _routes(base: dict, Sy: np.ndarray, blocks: list, cam: _Camera) -> tuple[dict, object]:
    """The T_c_0 estimates of the dual-target, direct and combined routes (None where not
    available) with their propagated covariance, and the weight W (6, 6) of the combination
    (None without it)."""
    Y = OUTPUT_SLICES
    routes = {"dual-target": None, "direct": None, "combined": None}
    if base["dual"] is not None:
        routes["dual-target"] = Estimate(base["dual"], Sy[Y["dual"], Y["dual"]], "dual-target",
                                         len(cam.dual_configs), "T_c_m1 inv(T_L_m1) T_L_m2 T_m2_0, "
                                         "mean over the photographed set-up configurations")
    if base["direct"] is not None:
        routes["direct"] = Estimate(base["direct"], Sy[Y["direct"], Y["direct"]], "direct",
                                    len(cam.cam2), "T_c_m2 T_m2_0, T_c_m2 averaged over the "
                                    "configurations")
    Sd = Sy[Y["d"], Y["d"]]
    if routes["dual-target"] is None or routes["direct"] is None or not np.all(np.isfinite(Sd)):
        return routes, None
    d = se3.pose_error(base["dual"], base["direct"])
    W = (Sy[Y["dual"], Y["dual"]] - Sy[Y["dual"], Y["direct"]]) @ np.linalg.pinv(Sd)
    wd = W @ d
    T_comb = base["dual"] @ se3.make_T(se3.exp_so3(wd[3:]), wd[:3])
    S_comb = sum((J[Y["dual"]] + W @ J[Y["d"]]) @ cov @ (J[Y["dual"]] + W @ J[Y["d"]]).T
                 for _, J, cov in blocks)
    routes["combined"] = Estimate(T_comb, S_comb, "combined", 2,
                                  "inverse-covariance weighted mean of dual-target and direct")
    return routes, W


def _choose_route(routes: dict, consistency: dict, options: HandEyeOptions,
                  warnings: list) -> str:
    """The route whose T_c_0 is used: the one asked for, else the one that is available
    (combined falls back to dual-target when the routes disagree beyond the refusal level)."""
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


def _chain_checks(base: dict, Sy: np.ndarray, layout: dict, K: int, policy: TrustPolicy
                  ) -> tuple[list, dict, dict]:
    """The checks on the chain's result (angles, arcs, dual-target configurations, routes;
    handeye/checks.py), the T_K_m1 spread dict and the route consistency dict."""
    angles, spread = angle_check(base, Sy, layout, K, policy)
    checks = [angles, arc_check(K, "axisK", base, Sy, layout, K, policy),
              arc_check(K - 1, "axisK1", base, Sy, layout, K, policy),
              dual_scatter_check(base, Sy, layout, policy)]
    consistency = {"available": False}
    if base["dual"] is not None and base["direct"] is not None:
        Y = OUTPUT_SLICES
        route, consistency = route_check(se3.pose_error(base["dual"], base["direct"]),
                                         Sy[Y["d"], Y["d"]], policy)
        checks.append(route)
    return [c for c in checks if c is not None], spread, consistency


SIGMA_NAMES = ("dual-target", "direct", "combined", "T_K_m1", "axis K", "axis K-1")


def _inflated(routes: dict, base: dict, Sy: np.ndarray, cov_joint: np.ndarray, want: str,
              factors: dict, K: int) -> tuple[dict, Estimate, np.ndarray, dict]:
    """The routes, T_K_m1, the joint covariance and the axes' covariances with the 1-sigma
    factors of the checks applied."""
    Y = OUTPUT_SLICES
    routes = {k: (None if r is None else replace(r, cov=r.cov * factors[k] ** 2))
              for k, r in routes.items()}
    fK = factors["T_K_m1"]
    est_K = Estimate(base["TKm1"], Sy[Y["TKm1"], Y["TKm1"]] * fK ** 2,
                     f"tracker sweep of joint {K}", len(base["TKm1_per"]),
                     "mean over the angles of the sweep")
    D = np.diag([factors[want]] * 6 + [fK] * 6)
    axes_cov = {K: Sy[Y["axisK"], Y["axisK"]] * factors["axis K"] ** 2,
                K - 1: Sy[Y["axisK1"], Y["axisK1"]] * factors["axis K-1"] ** 2}
    return routes, est_K, D @ cov_joint @ D, axes_cov


#: the inputs of the chain by source, for the error budget of ``elastocal run``
BUDGET_SOURCES = {"tracker": ("T_L_m1", "T_L_m2", "nest"), "camera": ("T_c_m1", "T_c_m2"),
                  "T_m2_0": ("T_m2_0",), "marker size": ("size",)}


def _budget(blocks: list, want: str, W, factors: dict) -> dict:
    """What each source of the chain puts into [xi(T_c_0), xi(T_K_m1)]: its covariance
    (12, 12), with the checks' inflation, and the sensitivity (12, 6) to a body twist of
    every camera pose, of marker-2 in the tracker and of all marker-1 plates in the
    tracker at once, and to the relative size of each printed marker (keys
    ``T_c_m1:<config>``, ``T_c_m2``, ``T_L_m2``, ``T_L_m1:all``, ``size:<role>``)."""
    D = np.diag([factors[want]] * 6 + [factors["T_K_m1"]] * 6)
    cov = {name: D @ joint_covariance([b for b in blocks if b[0][0] in kinds], want, W) @ D
           for name, kinds in BUDGET_SOURCES.items()}
    sens, all_m1 = {}, np.zeros((12, 6))
    for key, J, _cov in blocks:
        if key[0] in ("T_c_m1", "T_c_m2", "T_L_m2", "size"):
            sens[":".join(map(str, key))] = joint_jacobian(J, want, W)
        elif key[0] == "T_L_m1":
            all_m1 += joint_jacobian(J, want, W)
    sens["T_L_m1:all"] = all_m1
    return {"covariance_by_source": cov, "sensitivity": sens}


def _unfrozen(K: int) -> str:
    """Why T_K_m1 from plain arcs (no nests on link K-1) is not trusted."""
    return (f"Z{K} is fitted without nests on link {K - 1}: on an elastic arm link {K - 1} moves "
            f"while joint {K} turns, and the part of that motion that turns with the joint "
            f"looks exactly like a tilted axis -- no check on the arcs can see it, and T_K_m1 "
            f"can be off by far more than its sigma (on the synthetic paper arm 1 mm / 11 mrad "
            f"with perfect-looking arcs); glue 3-4 nests on link {K - 1} and read them at every "
            "angle (docs/TRACKER.md)")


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


@dataclass(frozen=True)
class _TrackerSide:
    """The tracker's inputs to the chain: the plate fits (``fits`` with the covariances the
    checks inflated, ``raw_fits`` as fitted), their checks, marker-1 by configuration,
    the marker-2 fit, the nest readings with their sigma, and per swept joint the nests
    that freeze it and the points that trace its arcs."""

    fits: dict
    raw_fits: dict
    checks: list
    T_L_m1: dict
    m2: object
    nests: dict
    nest_sigma: dict
    freeze: dict
    moving: dict
    noise_factor: float = 1.0  # the tracker-noise check's factor (scales the nests' sigma)


def _tracker_side(tracker: TrackerData, K: int, sweeps: dict, policy: TrustPolicy,
                  warnings: list) -> _TrackerSide:
    raw_fits, fit_sigma = _fit_markers(tracker)
    checks, fits, noise_factor = marker_fit_checks(raw_fits, fit_sigma.get, policy)
    T_L_m1 = {c: f.T_L_m for (c, t), f in fits.items() if t == "marker-1"}
    nests, nest_sigma = _nest_readings(tracker)
    freeze, moving = _frozen_and_moving(tracker, K, sweeps, nests, T_L_m1, warnings)
    return _TrackerSide(fits, raw_fits, checks, T_L_m1, fits.get(("*", "marker-2")), nests,
                        nest_sigma, freeze, moving, noise_factor)


def _propagate(robot, tracker: TrackerData, ts: _TrackerSide, cam: _Camera, T_m2_0,
               sweeps: dict, q: dict, options: HandEyeOptions, T_m2_0_sigma, warnings: list,
               size_sigma_rel=None):
    """Run the chain and propagate its uncertainty. Returns (inputs, result dict,
    output covariance Sy, Jacobian blocks, output layout); Sy is NaN without
    ``options.uncertainty``."""
    K = robot.k
    m2 = ts.m2
    meas = ChainInputs(ts.T_L_m1, None if m2 is None else m2.T_L_m, ts.nests,
                       {c: cam.cam1[c].T_c_m for c in cam.dual_configs}, cam.T_c_m2,
                       np.asarray(T_m2_0, float))
    # the arc weights come from the fits as fitted, so the estimates do not depend on the
    # checks; the covariances that are propagated carry the checks' inflation
    ctx = ChainContext(robot, tracker, K, tracker.setup_config, sweeps, q, ts.freeze, ts.moving,
                       0.5 * tracker.targets["marker-1"].plate_size_mm, cam.dual_configs,
                       options.axis_points, options.min_arc_deg,
                       _arc_sigma(ts.raw_fits, tracker, K, sweeps, ts.moving, ts.nest_sigma))
    base = solve_chain(ctx, meas, options.force)
    for key in ("axisK", "axisK1"):
        warnings.extend(base[key].warnings)
    nest_sigma = {k: v * ts.noise_factor for k, v in ts.nest_sigma.items()}
    inputs = _uncertainty_inputs(ts.fits, m2, ts.nests, nest_sigma, cam, T_m2_0_sigma,
                                 options, warnings, size_sigma_rel)
    layout = output_layout(base)
    if options.uncertainty:
        Sy, blocks = chain_jacobian(ctx, meas, base, inputs)
    else:
        Sy, blocks = np.full((layout["size"], layout["size"]), np.nan), []
        warnings.append("the uncertainty was not propagated: the arc, angle, dual-target and "
                        "route checks were not evaluated")
    return meas, base, Sy, blocks, layout


def solve_handeye(robot, tracker: TrackerData, poses_cam: PosesCam | None, T_m2_0,
                  options: HandEyeOptions | None = None, configs=None, dataset: str = "",
                  T_m2_0_sigma=(None, None), size_sigma_rel=None) -> HandEyeResult:
    """The hand-eye computation on loaded inputs (see :func:`compute_handeye`).

    robot : calib.robot.nominal.Robot; tracker : read_tracker(...); poses_cam : read_poses_cam(...)
    or None (no camera routes: T_c_0 cannot be computed and InputError is raised);
    T_m2_0 : (4, 4) known base pose in the marker-2 frame; configs : the calibration
    configurations (PoseTable) for the classic solvers (optional); size_sigma_rel
    {role: relative 1-sigma of the printed marker's size} (markers.json ``size_sigma_mm``).
    """
    options = options or HandEyeOptions()
    policy = options.policy
    K = robot.k
    sweeps, q = _check_tracker(robot, tracker)
    warnings: list[str] = []
    issues: list[str] = []  # make a transform untrustworthy (errors unless force)
    ts = _tracker_side(tracker, K, sweeps, policy, warnings)
    cam = _camera_side(tracker, poses_cam, ts.T_L_m1, ts.m2, options, warnings)
    meas, base, Sy, blocks, layout = _propagate(robot, tracker, ts, cam, T_m2_0, sweeps, q,
                                                options, T_m2_0_sigma, warnings, size_sigma_rel)
    # ---- the checks, T_c_0 by each route, the one used, T_K_m1 -- with inflated sigma
    chain_checks, spread, consistency = _chain_checks(base, Sy, layout, K, policy)
    checks = ts.checks + chain_checks
    routes, W = _routes(base, Sy, blocks, cam)
    if W is not None:
        consistency["combine_weight_W"] = W.tolist()
    want = _choose_route(routes, consistency, options, warnings)
    cov_joint = (joint_covariance(blocks, want, W) if options.uncertainty
                 else np.full((12, 12), np.nan))
    factors = {n: inflation(checks, n) for n in SIGMA_NAMES}
    budget = _budget(blocks, want, W, factors) if options.uncertainty else {}
    routes, est_K, cov_joint, axes_cov = _inflated(routes, base, Sy, cov_joint, want,
                                                   factors, K)
    if not ts.freeze[K]:
        issues.append(_unfrozen(K))
    frame_check = _frame_check(robot, tracker, base, meas, issues, options)
    _alpha_check(base["frame"], K, issues)
    issues = [c.text() for c in checks if c.level == "refuse"] + issues
    warnings += [c.text() for c in checks if c.level == "inflate"]
    classic, classic_inputs = [], {"n": 0}
    if options.classic and configs is not None and poses_cam is not None:
        classic, classic_inputs = _run_classic(robot, configs, cam.cam1)
    _raise_if_untrusted(issues, options)
    return HandEyeResult(
        dataset=dataset, K=K, T_c_0=routes[want], routes=routes,
        T_c_0_per_config=dict(base["dual_per"]),
        T_K_m1=est_K, T_K_m1_per_config=dict(base["TKm1_per"]), T_K_m1_spread=spread,
        cov_joint=cov_joint, axes={K: base["axisK"], K - 1: base["axisK1"]}, axes_cov=axes_cov,
        last_frame=base["frame"], marker_fits=ts.fits, consistency=consistency, classic=classic,
        classic_inputs=classic_inputs, frame_check=frame_check,
        warnings=tuple(warnings + (issues if options.force else [])),
        trusted=not issues, untrusted_reasons=tuple(issues),
        settings=_settings(options, tracker, cam), checks=tuple(checks),
        goals=goals_verdict(routes[want].cov, est_K.cov, K, options.goals),
        sigma_factors=factors, budget=budget,
    )


def _frame_check(robot, tracker, base, meas, issues, options) -> dict:
    """Compare the tracker axes with the nominal kinematics at the set-up configuration."""
    if meas.T_L_m2 is None:
        return {}
    from calib.robot.kinematics import frames_of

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
    from calib.robot.kinematics import frames_of
    from handeye.classic import classic_hand_eye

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
    from calib.robot.nominal import load_robot
    from calib.tables.posetable import read_pose_table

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
                                       setup.get("T_m2_0_sigma_rad")),
                         size_sigma_rel=marker_size_sigma_rel(markers))


def marker_size_sigma_rel(markers) -> dict:
    """{role: relative 1-sigma} of the markers whose definition gives ``size_sigma_mm``
    (markers.json: how well the printed size is known), {} for None."""
    out = {}
    for role in ("marker-1", "marker-2"):
        try:
            m = markers.by_role(role) if markers is not None else None
        except InputError:
            m = None
        extra = getattr(m, "extra", None) or {}
        s = extra.get("size_sigma_mm")
        if isinstance(s, int | float) and not isinstance(s, bool) and s > 0:
            out[role] = float(s) / float(m.size_mm)
    return out


def with_options(options: HandEyeOptions, **changes) -> HandEyeOptions:
    """Copy of ``options`` with some fields changed."""
    return replace(options, **changes)
