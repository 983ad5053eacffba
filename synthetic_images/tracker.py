"""Synthetic laser-tracker measurements of the set-up (docs/TRACKER.md describes the files).

What the simulated metrologist does, with the arm of the synthetic world:

1. Picks a set-up configuration (:func:`setup_configurations`: deterministic for a world)
   where marker-1 faces the camera, and turns joint K (the last) to 9 angles and joint K-1
   to 7 angles around it, the rest of the arm staying at the set-up configuration.
2. At every configuration touches marker-1's plate with a 0.5" SMR: a scan of the face and
   of each of the four rims (``face``, ``edge+x``, ``edge-x``, ``edge+y``, ``edge-y``), and
   reads the SMR in four magnetic nests glued on link K-1 and four on link K-2 (each
   reading the average of 100 tracker samples). The nests let the hand-eye code take out
   the arm's elastic deflection while one joint turns (docs/TRACKER.md: on this arm a
   plain arc fit tilts Z8 by ~20 mrad).
3. Touches marker-2's plate once (a denser scan: it is measured once for the whole job).

Everything is measured on the *true* arm of the world (``TrueRobot.frame_poses``,
elastic deflection at each configuration included) and the true marker poses; the
tracker frame is ``world.T_L_0``.

Noise: each coordinate of a point gets Gaussian noise of 1-sigma ``MPE(d) / 2`` with
``MPE(d) = 15 um + 5 um/m * d`` (d = distance from the tracker), i.e. the maximum
permissible error is read as a 2-sigma (95 %) bound -- tracker makers quote "typical"
errors at about half the MPE. A nest reading averaged over ``n`` samples gets
``sigma / sqrt(n)`` (random part only; the systematic part of a tracker's error is nearly
the same for the ~1 mm moves of a nest during a sweep and cancels there).

The synthetic touches are generated here from the plate geometry (an implementation
independent of the fit in handeye/markerframe.py).
"""

from __future__ import annotations

import csv
import io
import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib.tables.posetable import PoseTable
from calib.utils import se3
from calib.utils.fileio import atomic_write_json, atomic_write_text, read_json

log = logging.getLogger(__name__)

__all__ = [
    "SetupPlan",
    "TrackerSettings",
    "plate_size_mm",
    "setup_configurations",
    "write_tracker_files",
]

#: offsets (deg) of the swept joints around the set-up configuration
SWEEP_K_DEG = tuple(range(-48, 49, 12))  # 9 angles over 96 deg
SWEEP_K1_DEG = tuple(range(-45, 46, 15))  # 7 angles over 90 deg

# nest positions (mm) in the frames of links K-1 and K-2 (on the link housings, away from
# the joint axes so they also trace usable arcs)
NESTS_LINK_K1 = ((50.0, 30.0, 30.0), (-40.0, 45.0, 20.0), (20.0, -50.0, 35.0),
                 (-30.0, -35.0, -40.0))
NESTS_LINK_K2 = ((25.0, 40.0, 25.0), (60.0, -40.0, 30.0), (95.0, 35.0, -30.0),
                 (50.0, 40.0, -40.0))


@dataclass(frozen=True)
class TrackerSettings:
    """How the simulated tracker job is done (defaults: docs/TRACKER.md).

    smr_radius_mm : 0.5" SMR. plate_thickness_mm : marker plate thickness (rim height).
    n_face, n_edge : points per face scan / per rim scan of marker-1 at each configuration;
    n_face_m2, n_edge_m2 : the same for marker-2 (measured once).
    nest_readings : tracker samples averaged per nest reading; nests : write the nests.
    mpe_um, mpe_um_per_m : the tracker's maximum permissible error; sigma_um : override of
    the 1-sigma per coordinate (None: MPE / 2 at the point's distance).
    """

    smr_radius_mm: float = 6.35
    plate_thickness_mm: float = 8.0
    n_face: int = 100
    n_edge: int = 25
    n_face_m2: int = 200
    n_edge_m2: int = 40
    nest_readings: int = 100
    nests: bool = True
    mpe_um: float = 15.0
    mpe_um_per_m: float = 5.0
    sigma_um: float | None = None
    sweep_k_deg: tuple = SWEEP_K_DEG
    sweep_k1_deg: tuple = SWEEP_K1_DEG

    def sigma_mm(self, P_L: np.ndarray, n_readings=1) -> np.ndarray:
        """1-sigma (mm) per coordinate of points (n, 3) in the tracker frame."""
        P_L = np.atleast_2d(P_L)
        if self.sigma_um is not None:
            s = np.full(P_L.shape[0], self.sigma_um * 1e-3)
        else:
            d_m = np.linalg.norm(P_L, axis=1) / 1000.0
            s = (self.mpe_um + self.mpe_um_per_m * d_m) * 1e-3 / 2.0
        return s / math.sqrt(n_readings)


@dataclass(frozen=True)
class SetupPlan:
    """The tracker configurations: ``configs`` (all, in measuring order), ``camera`` (those
    with marker-1 visible to the camera, which get images), the set-up id and the sweeps
    {joint: ids in increasing commanded angle}."""

    configs: PoseTable
    camera: PoseTable
    setup_config: str
    sweeps: dict


def plate_size_mm(markers, role: str) -> float:
    """Side (mm) of the square plate of a marker: the printed pattern plus its white quiet
    zone as the renderer draws it (one cell each side); ``size_mm + 2 * size_mm / 6`` when
    the renderer is not available."""
    m = markers.by_role(role)
    try:
        from synthetic_images.render import marker_texture

        tex = marker_texture(markers, m.id, 1)
        ny, nx = tex.cells.shape
        if nx == ny:
            return float(nx * tex.cell_mm)
    except Exception:  # the renderer is optional here
        pass
    return float(m.size_mm * 8.0 / 6.0)


def _table(ids, q, seq=None, load=0.0) -> PoseTable:
    q = np.atleast_2d(q)
    return PoseTable(tuple(ids), np.arange(len(ids)) if seq is None else seq, q,
                     load_kg=np.full(len(ids), load))


def _visible(world, q: np.ndarray) -> np.ndarray:
    try:
        from synthetic_images.visibility import visible_mask

        return visible_mask(world, q, roles=("marker-1",))
    except ImportError:
        return world.marker1_visible(_table([f"q{i}" for i in range(len(q))], q))


def _sweep_ids(k: int, joint: int, offsets) -> list[str]:
    out = []
    for d in offsets:
        if d == 0:
            out.append("trk-setup")
        else:
            out.append(f"trk-j{joint}-{'p' if d > 0 else 'm'}{abs(d):g}")
    return out


def setup_configurations(world, settings: TrackerSettings | None = None, seed: int = 2024,
                         n_candidates: int = 3000, q_setup_rad=None) -> SetupPlan:
    """Choose the tracker set-up of a world (deterministic for a world and ``seed``).

    The set-up configuration keeps joints K-1 and K within 10 deg of the middle of their
    range (so that the sweeps stay inside the limits), marker-1 visible to the camera
    (occlusion included when synthetic_images.visibility is there) at the set-up and at as
    many sweep angles as possible, at a distance near the paper's 400 mm. ``q_setup_rad``
    (k,) imposes it instead. The dataset writer renders images for ``plan.camera``.
    """
    settings = settings or TrackerSettings()
    robot = world.robot
    k = robot.k
    lo, hi = robot.min_rad, robot.max_rad
    offK = np.radians(np.asarray(settings.sweep_k_deg, float))
    offK1 = np.radians(np.asarray(settings.sweep_k1_deg, float))
    if q_setup_rad is None:
        rng = np.random.default_rng(seed)
        q = robot.random_configurations(n_candidates, rng, margin=0.15)
        mid = (lo + hi) / 2.0
        for j in (k - 1, k - 2):
            q[:, j] = mid[j] + rng.uniform(-1, 1, n_candidates) * math.radians(10.0)
        ok = (np.all(q[:, [k - 1]] + offK[None, :] <= hi[k - 1], axis=1)
              & np.all(q[:, [k - 1]] + offK[None, :] >= lo[k - 1], axis=1)
              & np.all(q[:, [k - 2]] + offK1[None, :] <= hi[k - 2], axis=1)
              & np.all(q[:, [k - 2]] + offK1[None, :] >= lo[k - 2], axis=1))
        q = q[ok]
        vis = _visible(world, q)
        q = q[vis][:300]
        if q.shape[0] == 0:
            from calib.utils.errors import InputError

            raise InputError("no tracker set-up configuration shows marker-1 to the camera "
                             "(is the camera looking at the workspace?)")
        score = np.zeros(q.shape[0])
        for off, j in ((offK, k - 1), (offK1, k - 2)):
            Q = np.repeat(q, off.size, axis=0)
            Q[:, j] += np.tile(off, q.shape[0])
            score += _visible(world, Q).reshape(q.shape[0], off.size).sum(axis=1)
        T = world.T_c_m1(_table([f"q{i}" for i in range(len(q))], q))
        depth = T[:, 2, 3]
        score = score - 0.002 * np.abs(depth - 420.0)
        q_setup = q[int(np.argmax(score))]
    else:
        q_setup = np.asarray(q_setup_rad, float).reshape(k)
    ids, qs = [], []
    sweeps = {}
    for joint, off in ((k, offK), (k - 1, offK1)):
        sid = _sweep_ids(k, joint, settings.sweep_k_deg if joint == k else settings.sweep_k1_deg)
        order = np.argsort(off)
        sweeps[joint] = [sid[i] for i in order]
        for i in order:
            if sid[i] in ids:
                continue
            qq = q_setup.copy()
            qq[joint - 1] += off[i]
            ids.append(sid[i])
            qs.append(qq)
    qs = np.array(qs)
    # measuring order: the set-up first, then the sweep of joint K, then joint K-1
    first = ids.index("trk-setup")
    order = [first] + [i for i in range(len(ids)) if i != first]
    ids = [ids[i] for i in order]
    qs = qs[order]
    table = _table(ids, qs)
    vis = _visible(world, qs)
    if not vis[0]:
        log.warning("marker-1 is not visible to the camera at the tracker set-up configuration")
    camera = table.subset(np.flatnonzero(vis))
    return SetupPlan(table, camera, "trk-setup", sweeps)


# ----------------------------------------------------------------------------- touches


def _plate_touches(rng, plate: float, r: float, thickness: float, n_face: int, n_edge: int,
                   bow_mm: float = 0.0, pattern_mm: float | None = None):
    """SMR-centre points in the marker frame: {feature: (n, 3)}.

    A bowed plate (``bow_mm``: its centre that far above the corners of the printed
    pattern of side ``pattern_mm``, on a paraboloid) lifts the face touches by its height
    there; the marker frame stays the pattern's corners' plane (what the camera sees)."""
    h = plate / 2.0
    reach = h - 3.0
    x, y = rng.uniform(-reach, reach, n_face), rng.uniform(-reach, reach, n_face)
    half = 0.5 * (pattern_mm or plate)
    lift = bow_mm * (1.0 - (x**2 + y**2) / (2.0 * half**2))
    out = {"face": np.column_stack([x, y, r + lift])}
    for f, ax, sg in (("edge+x", 0, 1.0), ("edge-x", 0, -1.0), ("edge+y", 1, 1.0),
                      ("edge-y", 1, -1.0)):
        P = np.empty((n_edge, 3))
        P[:, ax] = sg * (h + r)
        P[:, 1 - ax] = rng.uniform(-reach, reach, n_edge)
        # the ball touches the rim below the face: centre height inside the rim
        P[:, 2] = rng.uniform(-thickness + 1.5, -1.5, n_edge)
        out[f] = P
    return out


def _transform(T, P):
    return P @ T[:3, :3].T + T[:3, 3]


def _true_mdh(T_prev_i):
    """(alpha, a, theta, d) of an MDH link transform ``Rx(alpha) Dx(a) Rz(theta) Dz(d)``."""
    alpha = math.atan2(-T_prev_i[1, 2], T_prev_i[2, 2])
    a = T_prev_i[0, 3]
    M = se3.inv(se3.make_T(se3.rot_x(alpha)) @ se3.make_T(p=[a, 0.0, 0.0])) @ T_prev_i
    return alpha, a, math.atan2(M[1, 0], M[0, 0]), M[2, 3]


def _csv_text(header, rows) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue()


@dataclass(frozen=True)
class _TrueJob:
    """The true poses of the tracker job (tracker frame L, mm), per tracker configuration:
    the joint frames ``F`` (n, k+1, 4, 4) in the base frame, deflection included, the last
    joint frame and marker-1 in L, and the static marker-2 in L."""

    F: np.ndarray
    T_L_0: np.ndarray
    T_L_8: np.ndarray
    T_L_m1: np.ndarray
    T_L_m2: np.ndarray

    @classmethod
    def of(cls, world, table: PoseTable) -> _TrueJob:
        F = world.truth.frame_poses(table)
        T_L_0 = world.T_L_0
        T_L_8 = T_L_0 @ F[:, world.robot.k]
        # the world's T_K_m1 is on the measured frame (F_K and the robot's tool, if any)
        T_L_m1 = T_L_8 @ world.robot.T_K_tool @ world.T_K_m1
        return cls(F, T_L_0, T_L_8, T_L_m1, T_L_0 @ world.T_0_m2)


def _nests(k: int):
    """(link, nest name, position (3,) mm in the link frame) of every nest."""
    for link, nests in ((k - 1, NESTS_LINK_K1), (k - 2, NESTS_LINK_K2)):
        for j, p in enumerate(nests):
            yield link, f"nest-{link}{'abcd'[j]}", p


class _Touches:
    """The rows of touches.csv: true SMR centres with the tracker's noise."""

    def __init__(self, settings: TrackerSettings, rng):
        self.settings, self.rng, self.rows = settings, rng, []

    def add(self, config, target, feature, P_L, n_read=1):
        s = self.settings.sigma_mm(P_L, n_read)
        noisy = P_L + self.rng.normal(size=P_L.shape) * s[:, None]
        for p in noisy:
            self.rows.append([config, target, feature, f"{p[0]:.6f}", f"{p[1]:.6f}",
                              f"{p[2]:.6f}", str(n_read)])

    def plate(self, config, target, T_L_m, plate: float, n_face: int, n_edge: int,
              bow_mm: float = 0.0, pattern_mm: float | None = None):
        st = self.settings
        touches = _plate_touches(self.rng, plate, st.smr_radius_mm, st.plate_thickness_mm,
                                 n_face, n_edge, bow_mm, pattern_mm)
        for f, P in touches.items():
            self.add(config, target, f, _transform(T_L_m, P))


def _touch_job(world, plan: SetupPlan, job: _TrueJob, settings: TrackerSettings, rng,
               plates: tuple[float, float]) -> tuple[list, dict]:
    """The metrologist's touches: marker-1 and the nests at every configuration, marker-2
    once, on the plates (sides ``plates``, bowed as the world's are). Returns
    (touches.csv rows, true nest positions {name: {config: (3,)}})."""
    k = world.robot.k
    touches = _Touches(settings, rng)
    nest_truth = {}
    bow = {role: (world.marker_bow_mm.get(world.markers.by_role(role).id, 0.0),
                  world.markers_told.by_role(role).size_mm) for role in ("marker-1", "marker-2")}
    for i, cid in enumerate(plan.configs.config):
        touches.plate(cid, "marker-1", job.T_L_m1[i], plates[0], settings.n_face, settings.n_edge,
                      *bow["marker-1"])
        if settings.nests:
            for link, name, p in _nests(k):
                P = _transform(job.T_L_0 @ job.F[i, link], np.asarray([p]))
                nest_truth.setdefault(name, {})[cid] = P[0]
                touches.add(cid, name, "centre", P, settings.nest_readings)
    touches.plate(plan.setup_config, "marker-2", job.T_L_m2, plates[1], settings.n_face_m2,
                  settings.n_edge_m2, *bow["marker-2"])
    return touches.rows, nest_truth


def _tracker_json(k: int, plan: SetupPlan, settings: TrackerSettings,
                  plates: tuple[float, float]) -> dict:
    """tracker.json of the job."""
    targets = {
        "marker-1": {"kind": "marker", "link": k, "plate_size_mm": plates[0],
                     "note": "printed pattern + white quiet zone, centred on the plate"},
        "marker-2": {"kind": "marker", "link": 0, "plate_size_mm": plates[1]},
    }
    if settings.nests:
        for link, name, _ in _nests(k):
            targets[name] = {"kind": "nest", "link": link}
    return {
        "format": "elastocal-tracker", "version": 1,
        "smr_radius_mm": settings.smr_radius_mm,
        "instrument": {"model": "laser tracker (synthetic; API Radian PLUS class)",
                       "mpe_um": settings.mpe_um, "mpe_um_per_m": settings.mpe_um_per_m,
                       **({"sigma_um": settings.sigma_um} if settings.sigma_um else {}),
                       "sigma_rule": "1-sigma per coordinate = MPE(distance) / 2, divided by "
                                     "sqrt(n_readings)"},
        "configs": "tracker_configs.csv",
        "camera_configs": "setup_configs.csv",
        "points": "touches.csv",
        "setup_config": plan.setup_config,
        "sweeps": [{"joint": j, "configs": list(ids)} for j, ids in plan.sweeps.items()],
        "targets": targets,
        "created_by": "elastocal synthetic_images.tracker",
        "notes": "synthetic tracker job: marker-1 face and rim scans at every configuration, "
                 "nests on the links before the swept joints, marker-2 scanned once",
    }


def _convention(world, plan: SetupPlan, job: _TrueJob):
    """What handeye can find for T_K_m1 at each configuration, ``Dz(delta) Rz(phi) T_K_tool
    T_K_m1`` (phi, delta: the true theta_K and d_K minus the commanded / nominal ones), its
    mean over the joint-K sweep, and phi (n,), delta (n,)."""
    robot, tab, F = world.robot, plan.configs, job.F
    k = robot.k
    phi, delta = [], []
    for i in range(tab.n):
        alpha, a, theta, d = _true_mdh(se3.inv(F[i, k - 1]) @ F[i, k])
        phi.append(theta - (tab.q_rad[i, k - 1] + robot.theta_rad[k - 1]))
        delta.append(d - robot.d_mm[k - 1])
    phi, delta = np.array(phi), np.array(delta)
    conv = np.array([se3.make_T(se3.rot_z(phi[i]), [0.0, 0.0, delta[i]]) @ robot.T_K_tool
                     @ world.T_K_m1 for i in range(tab.n)])
    swK = [tab.config.index(c) for c in plan.sweeps[k]]
    conv_mean = se3.make_T(se3.chordal_mean_rotation(conv[swK, :3, :3]),
                           conv[swK, :3, 3].mean(axis=0))
    return conv, conv_mean, phi, delta


def _tracker_truth(world, plan: SetupPlan, job: _TrueJob, nest_truth: dict,
                   sigma_rule: str) -> dict:
    """truth/tracker_truth.json (never read by handeye)."""
    k, tab = world.robot.k, plan.configs
    conv, conv_mean, phi, delta = _convention(world, plan, job)
    s = tab.config.index(plan.setup_config)
    T_c_m1_cam = _seen_T_c_m1(world, plan.camera)
    return {
        "note": "ground truth of the synthetic tracker job; never read by handeye",
        "T_L_0": job.T_L_0,
        "T_L_m2": job.T_L_m2,
        "T_L_m1": {c: job.T_L_m1[i] for i, c in enumerate(tab.config)},
        "T_L_K_setup": job.T_L_8[s],
        "T_L_K1_setup": job.T_L_0 @ job.F[s, k - 1],
        "T_K_m1": world.T_K_m1,
        "T_K_m1_convention": conv_mean,
        "T_K_m1_convention_per_config": {c: conv[i] for i, c in enumerate(tab.config)},
        "theta_K_minus_command_rad": {c: float(phi[i]) for i, c in enumerate(tab.config)},
        "d_K_minus_nominal_mm": float(delta[s]),
        "convention_note": "handeye defines F_K from the fitted axes with the nominal d_K and "
                           "theta_K offset and the commanded q_K; that frame is F_K(true) "
                           "Rz(-phi) Dz(-delta), so the T_K_m1 it can find is "
                           "Dz(delta) Rz(phi) T_K_tool T_K_m1 (T_K_m1_convention: mean over "
                           "the joint-K sweep)",
        "T_c_m1_camera_configs": {c: T_c_m1_cam[i] for i, c in enumerate(plan.camera.config)},
        "nests_L": nest_truth,
        "sigma_rule": sigma_rule,
    }


def write_tracker_files(world, out_dir, rng=None, settings: TrackerSettings | None = None,
                        plan: SetupPlan | None = None, render_missing: bool = True) -> dict:
    """Write ``out_dir/tracker/`` (docs/TRACKER.md) and ``out_dir/truth/tracker_truth.json``.

    world : synthetic_images.world.World; out_dir : the dataset folder; rng : noise source
    plan : the tracker configurations (default :func:`setup_configurations` of the world)
    render_missing : when ``out_dir/images`` exists but lacks a folder for a configuration
        of ``plan.camera``, render it (same camera, settings and frame count as the
        dataset's other folders) with synthetic_images.render

    Returns a summary dict (tracker folder, the plan, images rendered here).
    """
    rng = np.random.default_rng(rng)
    settings = settings or TrackerSettings()
    plan = plan or setup_configurations(world, settings)
    out_dir = Path(out_dir)
    tdir = out_dir / "tracker"
    job = _TrueJob.of(world, plan.configs)
    # the plates are machined to the nominal size; a print's scale error is in the pattern
    # the camera sees, not in the rims the tracker touches
    told = world.markers_told
    plates = (plate_size_mm(told, "marker-1"), plate_size_mm(told, "marker-2"))
    rows, nest_truth = _touch_job(world, plan, job, settings, rng, plates)
    meta = _tracker_json(world.robot.k, plan, settings, plates)
    atomic_write_json(tdir / "tracker.json", meta)
    atomic_write_text(tdir / "tracker_configs.csv", plan.configs.to_csv_text(with_poses=False))
    atomic_write_text(tdir / "setup_configs.csv", plan.camera.to_csv_text(with_poses=False))
    atomic_write_text(tdir / "touches.csv", _csv_text(
        ["config", "target", "feature", "x_mm", "y_mm", "z_mm", "n_readings"], rows))
    atomic_write_json(out_dir / "truth" / "tracker_truth.json", _tracker_truth(
        world, plan, job, nest_truth, meta["instrument"]["sigma_rule"]))
    rendered = []
    if render_missing and (out_dir / "images").is_dir():
        rendered = _render_missing(world, out_dir, plan.camera, rng)
    return {"tracker_dir": tdir, "plan": plan, "rendered": rendered,
            "n_points": len(rows)}


def _seen_T_c_m1(world, table) -> np.ndarray:
    """Marker-1 in the camera frame as the dataset writer renders it (after measurement-side
    hidden effects)."""
    T = world.T_0_8(table)
    ctx = world.truth.context(table)
    for h in world.truth.hidden:
        T = h.map_measured(ctx, T)
    return world.T_c_0 @ T @ world.T_K_m1


def _render_missing(world, out_dir: Path, camera_table: PoseTable, rng) -> list[str]:
    """Render image folders of set-up configurations the dataset writer did not render."""
    missing = [i for i, c in enumerate(camera_table.config)
               if not (out_dir / "images" / c).is_dir()]
    if not missing:
        return []
    try:
        from synthetic_images.render import RenderSettings, expose, render_scene, write_png
        from vision.camera import Camera
    except ImportError as e:
        log.warning("tracker set-up images not rendered (%s)", e)
        return []
    existing = sorted(p for p in (out_dir / "images").iterdir() if p.is_dir())
    frames = len(list(existing[0].glob("*.png"))) if existing else 5
    frames = max(frames, 1)
    cam = (Camera.load(out_dir / "camera.json") if (out_dir / "camera.json").is_file()
           else world.camera)
    settings = RenderSettings()
    tj = out_dir / "truth" / "truth.json"
    if tj.is_file():
        rs = read_json(tj).get("render_settings")
        if rs:
            settings = RenderSettings.from_dict(rs)
    sub = camera_table.subset(np.array(missing))
    T_c_m1 = _seen_T_c_m1(world, sub)
    m1 = world.markers.by_role("marker-1").id
    m2 = world.markers.by_role("marker-2").id
    try:
        from synthetic_images.visibility import visibility

        rep = visibility(world, sub)
        occ1 = rep.occluded[:, rep.column("marker-1")]
        occ2 = rep.occluded[:, rep.column("marker-2")]
    except ImportError:
        occ1 = occ2 = np.zeros(sub.n, bool)
    width = max(3, len(str(frames - 1)))
    done = []
    for i, c in enumerate(sub.config):
        poses = {}
        if not occ1[i]:
            poses[m1] = T_c_m1[i]
        if not occ2[i]:
            poses[m2] = world.T_c_m2()
        folder = out_dir / "images" / c
        folder.mkdir(parents=True, exist_ok=True)
        scene = render_scene(cam, world.markers, poses, settings)
        for f in range(frames):
            write_png(folder / f"{f:0{width}d}.png", expose(cam, scene, rng, settings), settings)
        done.append(c)
    log.info("rendered %d tracker set-up configuration(s): %s", len(done), ", ".join(done))
    return done


# ----------------------------------------------------------------------------- camera side

#: the paper's single-frame camera repeatability at 400 mm (X_c, Y_c, Z_c) over sqrt(50)
#: frames, and an assumed 0.05 mrad per rotation component for the 50-frame average
PAPER_CAMERA_SIGMA_MM = tuple(s / math.sqrt(50.0) for s in (0.06, 0.06, 0.13))
CAMERA_SIGMA_ROT_RAD = 5e-5


def simulate_poses_cam(world, tables, rng=None, sigma_pos_mm=PAPER_CAMERA_SIGMA_MM,
                       sigma_rot_rad=CAMERA_SIGMA_ROT_RAD, bias_mm=(0.0, 0.0, 0.0),
                       bias_sigma_mm: float = 0.005, bias_sigma_rad: float = 1e-5,
                       frames: int = 50, occlusion: bool = True) -> list[dict]:
    """Rows of a poses_cam.csv that stand in for ``elastocal vision`` (no images): the true
    camera-frame poses of marker-1 and marker-2 with Gaussian noise of ``sigma_pos_mm``
    (camera axes) and ``sigma_rot_rad`` (each camera-axis rotation), plus an optional
    constant camera-frame ``bias_mm``; markers not visible get an empty pose and a flag.

    The vision's residual bias (which frame averaging does not remove) is drawn as
    ``bias_sigma_mm`` / ``bias_sigma_rad`` per camera axis: once per configuration for
    marker-1 (a new pose each time) and once for the static marker-2 (the same pixels in
    every picture) -- the model that handeye's ``vision_floor`` assumes. The std columns
    report the random part only, as a vision pipeline would.

    tables : list of PoseTables (configurations); returns dicts for
    ``handeye.poses_cam.write_poses_cam``.
    """
    rng = np.random.default_rng(rng)
    b2_p = rng.normal(size=3) * bias_sigma_mm
    b2_w = rng.normal(size=3) * bias_sigma_rad
    m1 = world.markers.by_role("marker-1")
    m2 = world.markers.by_role("marker-2")
    sp = np.asarray(sigma_pos_mm, float)
    rows = []
    for t in tables:
        T1 = _seen_T_c_m1(world, t)
        vis1 = np.ones(t.n, bool)
        vis2 = np.ones(t.n, bool)
        try:
            from synthetic_images.visibility import visibility

            rep = visibility(world, t)
            vis1 = rep.visible[:, rep.column("marker-1")]
            vis2 = rep.visible[:, rep.column("marker-2")] if occlusion else vis2
        except ImportError:
            vis1 = world.marker1_visible(t)
        for i, c in enumerate(t.config):
            for m, T, ok in ((m1, T1[i], vis1[i]), (m2, world.T_c_m2(), vis2[i])):
                row = {"config": c, "marker_id": m.id, "role": m.role, "frames_found": frames}
                if ok:
                    if m is m1:
                        bp = rng.normal(size=3) * bias_sigma_mm
                        bw = rng.normal(size=3) * bias_sigma_rad
                    else:
                        bp, bw = b2_p, b2_w
                    w = rng.normal(size=3) * sigma_rot_rad + bw
                    dp = rng.normal(size=3) * sp + np.asarray(bias_mm, float) + bp
                    Tn = se3.make_T(se3.exp_so3(w) @ T[:3, :3], T[:3, 3] + dp)
                    row.update({"T_c_m": Tn, "frames_used": frames, "std_x_mm": sp[0],
                                "std_y_mm": sp[1], "std_z_mm": sp[2],
                                "std_rot_rad": sigma_rot_rad, "reproj_rms_px": 0.05,
                                "flags": "ok"})
                else:
                    row.update({"frames_used": 0, "frames_found": 0, "flags": "no-marker"})
                rows.append(row)
    return rows


def write_handeye_dataset(world, out_dir, configs: PoseTable, rng=None,
                          settings: TrackerSettings | None = None, plan: SetupPlan | None = None,
                          camera_kw: dict | None = None) -> dict:
    """A dataset folder without images for hand-eye tests and benchmarks: robot.toml,
    camera.json, markers.json, setup.json, configs.csv, dataset.json, tracker/, truth/ and a
    simulated ``poses_cam.csv`` (:func:`simulate_poses_cam`) for the calibration and the
    photographed tracker configurations."""
    from calib.robot.nominal import robot_toml_text
    from calib.tables.posetable import write_pose_table
    from handeye.poses_cam import write_poses_cam

    rng = np.random.default_rng(rng)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out_dir / "robot.toml", robot_toml_text(world.robot))
    world.camera.save(out_dir / "camera.json")  # poses_cam.csv is simulated: no intrinsics
    world.markers_told.save(out_dir / "markers.json")
    atomic_write_json(out_dir / "setup.json", world.setup_json())
    write_pose_table(out_dir / "configs.csv", configs, with_poses=False)
    atomic_write_json(out_dir / "dataset.json", {
        "format": "elastocal-dataset", "version": 1, "robot": "robot.toml",
        "camera": "camera.json", "markers": "markers.json", "setup": "setup.json",
        "configs": "configs.csv", "tracker": "tracker", "synthetic": True,
        "created_by": "synthetic_images.tracker.write_handeye_dataset (no images)"})
    info = write_tracker_files(world, out_dir, rng, settings, plan, render_missing=False)
    plan = info["plan"]
    write_pose_table(out_dir / "truth" / "poses_true.csv", configs.with_poses(world.T_0_8(configs)))
    atomic_write_json(out_dir / "truth" / "truth.json", {"world": world.to_dict(),
                                                         "truth": world.truth.to_dict()})
    rows = simulate_poses_cam(world, [configs, plan.camera], rng, **(camera_kw or {}))
    write_poses_cam(out_dir / "poses_cam.csv", rows)
    info["poses_cam"] = out_dir / "poses_cam.csv"
    return info
