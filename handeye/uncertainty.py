"""The hand-eye chain as a deterministic function of its independent inputs, and its
first-order uncertainty.

After the per-target fits, everything handeye computes is a function of a few independent
inputs (:class:`ChainInputs`): every marker-1 plate pose fitted from its touches (6x6
covariance from its fit), the marker-2 plate pose, every nest reading (sigma from the
tracker model), every camera pose of marker-1 at a photographed set-up configuration, the
mean camera pose of marker-2 (the vision spread plus a floor for its bias), and
optionally ``T_m2_0``. :func:`solve_chain` runs the stages (joint axes, F_K, ``T_K_m1``,
the dual-target and direct ``T_c_0``); :func:`chain_outputs` flattens what the
uncertainty is wanted of into one vector (:data:`OUTPUT_SLICES` names its parts).

:func:`chain_jacobian` takes the Jacobian by finite differences through the whole chain:
each input is perturbed and only the stages that depend on it are re-run, so correlations
between stages (the set-up pose of marker-1 enters both ``T_K_m1`` and the dual-target
``T_c_0``) are carried exactly to first order. Finite differences rather than analytic
derivatives because the chain contains iterative fits (coaxial arcs, rigid nest fits)
whose derivatives would be long to write and easy to get wrong; tests and
benchmarks/bench_handeye.py check the result against Monte Carlo.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calib.utils import se3
from handeye.axes import JointAxis, freeze_transforms, joint_axis, mdh_last_frame
from handeye.trackerfile import TrackerData

__all__ = ["ChainContext", "ChainInputs", "N_OUTPUTS", "OUTPUT_SLICES", "chain_jacobian",
           "chain_outputs", "joint_covariance", "mean_pose", "solve_chain", "stage_axis"]

#: parts of the output vector of :func:`chain_outputs`: the dual-target and direct
#: ``T_c_0`` and their difference (body twists, mm / rad), ``T_K_m1``, the axes K and K-1
#: ([position across u, v (mm), tilt towards u, v (rad)]) and [alpha_K (rad), a_K (mm)]
OUTPUT_SLICES = {"dual": slice(0, 6), "direct": slice(6, 12), "d": slice(12, 18),
                 "TKm1": slice(18, 24), "axisK": slice(24, 28), "axisK1": slice(28, 32),
                 "mdh": slice(32, 34)}
N_OUTPUTS = 34
ALL_STAGES = frozenset({"axisK", "axisK1", "dual", "direct"})


@dataclass
class ChainInputs:
    """Inputs of the deterministic chain (what the finite differences perturb).

    T_L_m1 : {config: (4, 4)} marker-1 plate fits; T_L_m2 : (4, 4) or None; nests :
    {(config, nest): (3,) mm}; T_c_m1 : {config: (4, 4)} camera poses of marker-1 at the
    photographed set-up configurations; T_c_m2 : (4, 4) mean camera pose of marker-2 or
    None; T_m2_0 : (4, 4) the known base pose in the marker-2 frame.
    """

    T_L_m1: dict
    T_L_m2: np.ndarray | None
    nests: dict
    T_c_m1: dict
    T_c_m2: np.ndarray | None
    T_m2_0: np.ndarray

    def copy(self) -> ChainInputs:
        """A copy whose dicts can be changed without touching this one."""
        return ChainInputs(dict(self.T_L_m1), self.T_L_m2, dict(self.nests),
                           dict(self.T_c_m1), self.T_c_m2, self.T_m2_0)


@dataclass
class ChainContext:
    """What stays fixed while the inputs are perturbed: the robot description, the tracker
    job (sweeps and their commanded angles, the nests that freeze each sweep and the
    points that trace its arcs), the photographed configurations and the fit settings.

    freeze : {joint: nest names on link joint-1} (empty: not frozen); moving : {joint:
    ("marker-1",) or the nest names on link joint}; half_plate : half the marker-1 plate
    side (mm, the virtual points of ``axis_points="frame"``); set_sigma : {(joint, what):
    per-set 1-sigma (mm) of the arc points}.
    """

    robot: object
    tracker: TrackerData
    K: int
    setup: str
    sweeps: dict
    q: dict
    freeze: dict
    moving: dict
    half_plate: float
    dual_configs: tuple
    axis_points: str
    min_arc_deg: float
    set_sigma: dict = field(default_factory=dict)


def mean_pose(Ts) -> np.ndarray:
    """Mean (4, 4) of poses (n, 4, 4): chordal mean rotation, mean translation."""
    Ts = np.asarray(Ts)
    return se3.make_T(se3.chordal_mean_rotation(Ts[:, :3, :3]), Ts[:, :3, 3].mean(axis=0))


def _virtual_points(T, s, which):
    """The points of a marker pose that trace arcs: its origin, and for ``"frame"`` the
    three points ``s`` mm along its axes."""
    o = T[:3, 3]
    if which == "origin":
        return [o]
    return [o, o + s * T[:3, 0], o + s * T[:3, 1], o + s * T[:3, 2]]


def stage_axis(ctx: ChainContext, m: ChainInputs, joint: int, force: bool,
               start: JointAxis | None = None) -> tuple[dict, JointAxis]:
    """The freezing transforms {config: (4, 4)} of a sweep (empty without nests) and the
    joint's axis fitted to the frozen arcs."""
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


def solve_chain(ctx: ChainContext, m: ChainInputs, force: bool, base: dict | None = None,
                dirty=None) -> dict:
    """Run the chain: all stages, or those in ``dirty`` (a subset of :data:`ALL_STAGES`)
    on top of an earlier result ``base``. Returns a dict with the freezing transforms
    ``A_K``, ``A_K1``, the axes ``axisK``, ``axisK1``, the ``frame`` (LastFrame),
    ``TKm1``, ``TKm1_per`` (per joint-K angle) and ``TKm1_dev`` (:func:`angle_deviations`),
    ``dual``, ``dual_per`` and ``dual_dev`` (:func:`dual_deviations`), ``direct``."""
    K = ctx.K
    out = dict(base) if base else {}
    dirty = set(ALL_STAGES) if dirty is None else set(dirty)
    if "axisK" in dirty:
        out["A_K"], out["axisK"] = stage_axis(ctx, m, K, force, base and base["axisK"])
    if "axisK1" in dirty:
        out["A_K1"], out["axisK1"] = stage_axis(ctx, m, K - 1, force, base and base["axisK1"])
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
        out["TKm1"] = mean_pose(list(per.values()))
        out["TKm1_dev"] = angle_deviations(out)
    if "dual" in dirty:
        per = {}
        if m.T_L_m2 is not None:
            for c in ctx.dual_configs:
                per[c] = m.T_c_m1[c] @ se3.inv(m.T_L_m1[c]) @ m.T_L_m2 @ m.T_m2_0
        out["dual_per"] = per
        out["dual"] = mean_pose(list(per.values())) if per else None
        out["dual_dev"] = dual_deviations(out)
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


def angle_deviations(r: dict) -> np.ndarray:
    """(n, 3) deviations of the per-angle ``T_K_m1`` from their mean in the components that
    are not a convention: [position along Z_K (mm), tilt about x_K, y_K (rad)]."""
    T = r["TKm1"]
    R = T[:3, :3]
    dev = se3.pose_error(T, np.array(list(r["TKm1_per"].values())))
    return np.column_stack([dev[:, :3] @ R.T[:, 2], dev[:, 3:] @ R.T[:, :2]])


def dual_deviations(r: dict) -> np.ndarray:
    """(n, 6) deviations of the per-configuration dual-target ``T_c_0`` from their mean
    (body twists, mm / rad); (0, 6) without the dual-target route."""
    if not r["dual_per"]:
        return np.zeros((0, 6))
    return se3.pose_error(r["dual"], np.array(list(r["dual_per"].values())))


def output_layout(base: dict) -> dict:
    """:data:`OUTPUT_SLICES` plus the per-angle ``T_K_m1`` deviations (``TKm1_dev``, 3 per
    angle of the joint-K sweep) and the per-configuration dual-target deviations
    (``dual_dev``, 6 per photographed configuration) of a chain result."""
    nK, nd = len(base["TKm1_per"]), len(base["dual_per"])
    out = dict(OUTPUT_SLICES)
    out["TKm1_dev"] = slice(N_OUTPUTS, N_OUTPUTS + 3 * nK)
    out["dual_dev"] = slice(N_OUTPUTS + 3 * nK, N_OUTPUTS + 3 * nK + 6 * nd)
    n0 = N_OUTPUTS + 3 * nK + 6 * nd
    rK, rK1 = base["axisK"].fit.residuals_mm.size, base["axisK1"].fit.residuals_mm.size
    out["arcK_res"] = slice(n0, n0 + rK)
    out["arcK1_res"] = slice(n0 + rK, n0 + rK + rK1)
    out["size"] = n0 + rK + rK1
    return out


def chain_outputs(base: dict, r: dict) -> np.ndarray:
    """Output vector of the chain result ``r`` relative to ``base`` (layout
    :func:`output_layout`; NaN for a route that is not available)."""
    def err(a, b):
        return _NAN6 if a is None or b is None else se3.pose_error(a, b)

    y = [err(base["dual"], r["dual"]), err(base["direct"], r["direct"]),
         err(r["dual"], r["direct"]), err(base["TKm1"], r["TKm1"]),
         _axis_coords(r["axisK"], base["axisK"]), _axis_coords(r["axisK1"], base["axisK1"]),
         np.array([r["frame"].alpha_rad, r["frame"].a_mm]),
         r["TKm1_dev"].ravel(), r["dual_dev"].ravel(),
         r["axisK"].fit.residuals_mm.ravel(), r["axisK1"].fit.residuals_mm.ravel()]
    return np.concatenate(y)


def _perturb(T, i, h):
    xi = np.zeros(6)
    xi[i] = h
    return T @ se3.make_T(se3.exp_so3(xi[3:]), xi[:3])


def _scaled(T, h):
    """A camera pose of a marker ``1 + h`` times its printed size: ``h`` relative farther."""
    out = np.array(T, float)
    out[:3, 3] *= 1.0 + h
    return out


def _dirty_stages(ctx: ChainContext, key: tuple) -> set:
    """The stages of :func:`solve_chain` that depend on input ``key``."""
    K = ctx.K
    kind = key[0]
    dirty = set()
    if kind == "T_L_m1":
        c = key[1]
        if c in ctx.sweeps[K]:
            dirty.add("axisK")
        if c in ctx.sweeps[K - 1] and ctx.moving[K - 1] == ("marker-1",):
            dirty.add("axisK1")
        if c in ctx.dual_configs:
            dirty.add("dual")
    elif kind == "nest":
        c, n = key[1], key[2]
        if c in ctx.sweeps[K] and n in ctx.freeze[K]:
            dirty.add("axisK")
        if c in ctx.sweeps[K - 1] and (n in ctx.freeze[K - 1] or n in ctx.moving[K - 1]):
            dirty.add("axisK1")
    elif kind in ("T_L_m2", "T_c_m1"):
        dirty.add("dual")
    elif kind == "T_c_m2":
        dirty.add("direct")
    elif kind == "size":
        dirty.add("dual" if key[1] == "marker-1" else "direct")
    elif kind == "T_m2_0":
        dirty |= {"dual", "direct"}
    return dirty


def _perturbed(m: ChainInputs, key: tuple, i: int, h: float) -> ChainInputs:
    """A copy of ``m`` with component ``i`` of input ``key`` moved by ``h`` (mm for a nest
    coordinate, the relative size of a marker for ``("size", role)`` -- every camera pose of
    that marker is then that much farther --, else component i of the pose's body twist)."""
    mm = m.copy()
    kind = key[0]
    if kind == "size":
        if key[1] == "marker-1":
            mm.T_c_m1 = {c: _scaled(T, h) for c, T in mm.T_c_m1.items()}
        elif mm.T_c_m2 is not None:
            mm.T_c_m2 = _scaled(mm.T_c_m2, h)
    elif kind == "nest":
        p = np.array(mm.nests[(key[1], key[2])], float)
        p[i] += h
        mm.nests[(key[1], key[2])] = p
    elif kind in ("T_L_m1", "T_c_m1"):
        poses = getattr(mm, kind)
        poses[key[1]] = _perturb(poses[key[1]], i, h)
    else:
        setattr(mm, kind, _perturb(getattr(mm, kind), i, h))
    return mm


def chain_jacobian(ctx: ChainContext, m: ChainInputs, base: dict, inputs: list,
                   h: float = 1e-5) -> tuple[np.ndarray, list]:
    """Finite-difference Jacobian of the chain outputs w.r.t. each input block.

    inputs : list of (key, cov) with key ("T_L_m1", c) / ("T_L_m2",) / ("nest", c, n) /
    ("T_c_m1", c) / ("T_c_m2",) / ("T_m2_0",) / ("size", role) and cov its (6, 6)
    body-twist, (3, 3) point or (1, 1) relative marker-size covariance. Returns the output
    covariance (N_OUTPUTS, N_OUTPUTS) and the blocks [(key, J (N_OUTPUTS, dim), cov)] of
    the inputs that reach an output.
    """
    y0 = chain_outputs(base, base)
    Sy = np.zeros((y0.size, y0.size))
    blocks = []
    for key, cov in inputs:
        dirty = _dirty_stages(ctx, key)
        if not dirty:
            continue
        dim = {"nest": 3, "size": 1}.get(key[0], 6)
        J = np.zeros((y0.size, dim))
        for i in range(dim):
            r = solve_chain(ctx, _perturbed(m, key, i, h), True, base, dirty)
            J[:, i] = (chain_outputs(base, r) - y0) / h
        J = np.nan_to_num(J)
        Sy += J @ cov @ J.T
        blocks.append((key, J, cov))
    return Sy, blocks


def joint_jacobian(J: np.ndarray, want: str, W) -> np.ndarray:
    """Jacobian (12, dim) of [xi(T_c_0) of route ``want``, xi(T_K_m1)] from one block's
    output Jacobian ``J`` (:func:`chain_jacobian`); ``W`` (6, 6) the weight of the
    combined route."""
    Y = OUTPUT_SLICES
    if want == "combined":
        Jt = J[Y["dual"]] + W @ J[Y["d"]]
    else:
        Jt = J[Y["dual" if want == "dual-target" else "direct"]]
    return np.vstack([Jt, J[Y["TKm1"]]])


def joint_covariance(blocks: list, want: str, W) -> np.ndarray:
    """Covariance (12, 12) of [xi(T_c_0) of route ``want``, xi(T_K_m1)] from the blocks of
    :func:`chain_jacobian`; ``W`` (6, 6) the weight of the combined route."""
    cov_joint = np.zeros((12, 12))
    for _key, J, cov in blocks:
        G = joint_jacobian(J, want, W)
        cov_joint += G @ cov @ G.T
    return cov_joint
