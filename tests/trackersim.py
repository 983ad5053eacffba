"""An independent laser-tracker simulation for the hand-eye tests and benchmarks.

Written apart from ``synthetic_images/tracker.py`` (nothing here imports synthetic_images,
and nothing of handeye but the files it reads): its own elastic 8-joint arm, its own plate
touches, nests, tracker and camera noise, and its own ground truth of what handeye should
find. calib is used only to write robot.toml (a file format). The one thing shared with
handeye is the file format of docs/TRACKER.md and docs/DATASET.md.

The arm (:class:`ElasticArm`): MDH geometry (nominal in robot.toml, the true one off by
0.1 deg / 0.3 mm per parameter) and elastic joints that deflect under gravity. Every link
carries a point mass; at each configuration the gravity moment of everything beyond joint
j (two fixed-point passes, so the deflection itself moves the masses) is resolved in joint
j's frame and deflects the joint through a compliance per axis: about its own axis
(joints 1..8) and, for joints 1..6, also a bearing tilt about its x and y axes. Link 8's
mass sits off the Z8 axis, so turning joint 8 changes every other joint's deflection:
link 7 moves while joint 8 turns, as on a real elastic arm. ``compliance_scale`` scales
all compliances (a seed draws it log-uniformly when asked, from nearly rigid to an arm
whose plain arcs tilt Z8 by mrad).

The tracker: 1.2-1.9 m from the points, noise from the MPE ``15 um + 5 um/m`` read as a
2-sigma bound (1-sigma RMS per coordinate MPE/2, the convention docs/TRACKER.md states),
but *anisotropic* as real trackers are: along the line of sight (interferometer / ADM)
0.6 x that, across it (angle encoders) 1.15 x, so the RMS per coordinate is still MPE/2.
``noise_scale`` multiplies both the real noise and the MPE written to tracker.json (a
3x noisier instrument, declared as such); ``declared_scale`` lets the two differ (an
instrument noisier than its data sheet). Nest readings average ``nest_readings`` samples.

The plates (docs/TRACKER.md geometry): squares of side ``plate_mm`` centred on the marker,
``thickness_mm`` thick; a face scan is a jittered raster with the SMR centre one radius
above the face; a rim touch has the SMR centre one radius outside the rim, at a height
inside the rim's thickness.

The camera: 400-450 mm in front of marker-1 at the set-up configuration; marker poses are
the true ones with the paper's repeatability over 50 frames (8.5 / 8.5 / 18 um, 0.05 mrad)
plus a vision bias of 5 um / 0.01 mrad per axis (new for every marker-1 pose, one for the
static marker-2), std columns giving the random part only.

Truth: ``T_c_0`` and ``T_K_m1`` in the F_K convention of docs/handeye.md (F_K built on the
true axes Z7, Z8 at the set-up with the nominal d_8, theta_8 offset and the commanded
q_8), averaged over the joint-8 sweep as handeye averages it -- computed here from the
true link frames, not from handeye's code.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation
from scipy.stats import chi2, norm

__all__ = ["Case", "ElasticArm", "Outcome", "SimTruth", "coverage_rows", "outcome_of",
           "run_case", "write_dataset"]

K = 8
GOALS = {"T_c_0": (0.1, 0.2), "T_K_m1": (0.05, 0.2)}  # mm, mrad (README "Measurement chain")
SWEEP_K_DEG = (-52.5, -37.5, -22.5, -7.5, 0.0, 7.5, 22.5, 37.5, 52.5)
SWEEP_K1_DEG = (-45.0, -30.0, -15.0, 0.0, 15.0, 30.0, 45.0)


# ------------------------------------------------------------------------------ helpers


def _rot(axis: str, ang: float) -> np.ndarray:
    return Rotation.from_euler(axis, ang).as_matrix()


def _hom(R=None, p=None) -> np.ndarray:
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if p is not None:
        T[:3, 3] = p
    return T


def _inv(T: np.ndarray) -> np.ndarray:
    R, p = T[:3, :3], T[:3, 3]
    return _hom(R.T, -R.T @ p)


def _mdh(alpha, a, theta, d) -> np.ndarray:
    """Rx(alpha) Dx(a) Rz(theta) Dz(d)."""
    return (_hom(_rot("x", alpha)) @ _hom(p=[a, 0, 0]) @ _hom(_rot("z", theta))
            @ _hom(p=[0, 0, d]))


def _apply(T, P) -> np.ndarray:
    return np.asarray(P) @ T[:3, :3].T + T[:3, 3]


def _twist_error(T_est, T_true) -> np.ndarray:
    """Body twist xi (6,) with T_true = T_est exp(xi) (first order: [R^T dp, log R^T R'])."""
    R = T_est[:3, :3]
    return np.concatenate([R.T @ (T_true[:3, 3] - T_est[:3, 3]),
                           Rotation.from_matrix(R.T @ T_true[:3, :3]).as_rotvec()])


def _mean_pose(Ts) -> np.ndarray:
    Ts = np.asarray(Ts)
    return _hom(Rotation.from_matrix(Ts[:, :3, :3]).mean().as_matrix(), Ts[:, :3, 3].mean(axis=0))


# ------------------------------------------------------------------------------ the arm


@dataclass(frozen=True)
class ElasticArm:
    """An 8-joint elastic arm: nominal and true MDH (rad, mm), point masses (kg) at
    ``com_mm`` in each link frame, compliances (rad per N m) about x, y, z of each joint
    frame, and ``T_K_m1`` (marker-1 on the last link)."""

    nominal: np.ndarray  # (K, 4) alpha, a, theta, d
    true: np.ndarray  # (K, 4)
    mass_kg: np.ndarray  # (K,)
    com_mm: np.ndarray  # (K, 3)
    compliance: np.ndarray  # (K, 3) rad / (N m)
    T_K_m1: np.ndarray

    @classmethod
    def make(cls, rng, compliance_scale: float = 1.0) -> ElasticArm:
        alpha = np.radians([0, -90, 90, -90, 90, -90, 90, -90])
        a = np.array([0.0, 30, 0, 40, 0, 40, 0, 50])
        d = np.array([250.0, 0, 300, 0, 280, 0, 160, 0])
        nominal = np.column_stack([alpha, a, np.zeros(K), d])
        err = np.column_stack([rng.normal(0, math.radians(0.1), K), rng.normal(0, 0.3, K),
                               rng.normal(0, math.radians(0.1), K), rng.normal(0, 0.3, K)])
        mass = np.array([6.0, 5.0, 4.0, 3.5, 3.0, 2.0, 1.5, 1.8])
        # centre of mass of link i: half way to the next joint; link 8 (plate, flange,
        # payload) well off its axis so that turning joint 8 moves the arm's load
        com = np.zeros((K, 3))
        for i in range(K - 1):
            al, aa, _, dd = nominal[i + 1]
            com[i] = 0.5 * np.array([aa, -math.sin(al) * dd, math.cos(al) * dd])
        com[K - 1] = [45.0, -20.0, 70.0]
        cz = np.array([0.8, 1.2, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0]) * 1e-4
        comp = np.column_stack([0.3 * cz, 0.3 * cz, cz]) * compliance_scale
        comp[K - 2:, :2] = 0.0  # the swept joints turn about fixed axes (see module doc)
        T_K_m1 = (_hom(p=[30.0, -25.0, 85.0]) @ _hom(_rot("y", math.radians(18.0)))
                  @ _hom(_rot("x", math.radians(-12.0))))
        return cls(nominal, nominal + err, mass, com, comp, T_K_m1)

    def frames(self, q_rad: np.ndarray, deflect: bool = True) -> np.ndarray:
        """True link frames (K + 1, 4, 4) in the base frame at commanded ``q_rad`` (K,)."""
        delta = np.zeros((K, 3))
        F = self._chain(q_rad, delta)
        if deflect:
            for _ in range(2):
                delta = self._deflection(F)
                F = self._chain(q_rad, delta)
        return F

    def _chain(self, q, delta) -> np.ndarray:
        F = [np.eye(4)]
        for j in range(K):
            al, a, th, d = self.true[j]
            T = _mdh(al, a, th + q[j] + delta[j, 2], d)
            T = T @ _hom(_rot("x", delta[j, 0]) @ _rot("y", delta[j, 1]))
            F.append(F[-1] @ T)
        return np.array(F)

    def _deflection(self, F) -> np.ndarray:
        """Joint deflections (K, 3) [tilt x, tilt y, about z] under gravity (base -z)."""
        g = np.array([0.0, 0.0, -9.81])
        P = np.array([_apply(F[i + 1], self.com_mm[i]) for i in range(K)])  # mm, base
        out = np.zeros((K, 3))
        for j in range(K):
            o, R = F[j + 1][:3, 3], F[j + 1][:3, :3]
            M = sum(np.cross((P[i] - o) * 1e-3, self.mass_kg[i] * g) for i in range(j, K))
            out[j] = self.compliance[j] * (R.T @ M)
        return out

    def robot_toml(self) -> str:
        """robot.toml of the nominal arm (calib writes the format)."""
        from calib.robot.nominal import Robot, robot_toml_text

        n = self.nominal
        lim = np.full(K, math.radians(170.0))
        return robot_toml_text(Robot(n[:, 0], n[:, 1], n[:, 2], n[:, 3], -lim, lim,
                                     name="elastocal.worlds.tracker_world elastic arm"))


# ------------------------------------------------------------------------------ the job


@dataclass(frozen=True)
class Case:
    """One simulated tracker job. noise_scale : tracker noise (and declared MPE) in units
    of the data sheet's; declared_scale : what tracker.json declares (None: noise_scale);
    compliance_scale : None draws it per seed log-uniformly in ``compliance_range``."""

    nests: bool = True
    noise_scale: float = 1.0
    declared_scale: float | None = None
    compliance_scale: float | None = None
    compliance_range: tuple = (0.03, 3.0)
    los_ratio: float = 0.6
    plate_mm: tuple = (60.0, 80.0)
    thickness_mm: float = 6.0
    smr_radius_mm: float = 6.35
    n_face: int = 100
    n_rim: int = 25
    n_face_m2: int = 200
    n_rim_m2: int = 40
    nest_readings: int = 100
    n_marker2_views: int = 40
    cam_sigma_mm: tuple = (0.0085, 0.0085, 0.018)
    cam_sigma_rad: float = 5e-5
    cam_bias_mm: float = 0.005
    cam_bias_rad: float = 1e-5

    @property
    def label(self) -> str:
        return (f"{'nests' if self.nests else 'no nests'}, {self.noise_scale:g}x noise"
                + ("" if self.declared_scale is None else f" (declared {self.declared_scale:g}x)"))


@dataclass(frozen=True)
class SimTruth:
    """What handeye should find: T_c_0, T_K_m1 (F_K convention, sweep mean), and facts
    about the job (compliance scale, how far link K-1 moved while joint K turned)."""

    T_c_0: np.ndarray
    T_K_m1: np.ndarray
    compliance_scale: float
    link_motion_mm: float
    link_motion_mrad: float
    info: dict = field(default_factory=dict)


def _config_ids() -> tuple[list, dict]:
    """Tracker configuration ids in measuring order and {joint: (id, offset rad)}."""
    def name(j, deg):
        return "setup" if deg == 0 else f"s{j}{'p' if deg > 0 else 'm'}{abs(deg):g}".replace(".", "_")

    sweeps = {K: [(name(K, d), math.radians(d)) for d in SWEEP_K_DEG],
              K - 1: [(name(K - 1, d), math.radians(d)) for d in SWEEP_K1_DEG]}
    ids = ["setup"] + [c for j in (K, K - 1) for c, _ in sweeps[j] if c != "setup"]
    return ids, sweeps


class _Tracker:
    """SMR-centre readings with the anisotropic tracker noise."""

    def __init__(self, case: Case, T_L_0, rng):
        self.case, self.T_L_0, self.rng, self.rows = case, T_L_0, rng, []

    def sigma_rms_mm(self, P) -> np.ndarray:
        d_m = np.linalg.norm(P, axis=1) / 1000.0
        return self.case.noise_scale * (15.0 + 5.0 * d_m) * 1e-3 / 2.0

    def read(self, config, target, feature, P, n_read=1):
        P = np.atleast_2d(P)
        s = self.sigma_rms_mm(P) / math.sqrt(n_read)
        los = P / np.linalg.norm(P, axis=1)[:, None]
        r = self.case.los_ratio
        s_t = math.sqrt((3.0 - r * r) / 2.0)
        e = self.rng.normal(size=P.shape) * s_t
        e_los = np.sum(e * los, axis=1)
        e += los * (self.rng.normal(size=len(P)) * r - e_los)[:, None]  # replace the los part
        for p in P + e * s[:, None]:
            self.rows.append([config, target, feature, f"{p[0]:.6f}", f"{p[1]:.6f}",
                              f"{p[2]:.6f}", str(n_read)])

    def plate(self, config, target, T_L_m, side, n_face, n_rim):
        c = self.case
        r, h = c.smr_radius_mm, side / 2.0
        m = int(math.ceil(math.sqrt(n_face)))
        g = np.linspace(-(h - 3.0), h - 3.0, m)
        X, Y = np.meshgrid(g, g)
        face = np.column_stack([X.ravel(), Y.ravel()])[:n_face]
        face = face + self.rng.uniform(-0.4, 0.4, face.shape) * (g[1] - g[0])
        face = np.clip(face, -(h - 1.0), h - 1.0)
        self.read(config, target, "face", _apply(T_L_m, np.column_stack([face, np.full(len(face), r)])))
        for feat, ax, sg in (("edge+x", 0, 1), ("edge-x", 0, -1), ("edge+y", 1, 1), ("edge-y", 1, -1)):
            P = np.zeros((n_rim, 3))
            P[:, ax] = sg * (h + r)
            P[:, 1 - ax] = np.sort(self.rng.uniform(-(h - 4.0), h - 4.0, n_rim))
            P[:, 2] = self.rng.uniform(-c.thickness_mm + 1.0, -1.0, n_rim)
            self.read(config, target, feat, _apply(T_L_m, P))


def _nest_positions(rng, arm: ElasticArm) -> dict:
    """{(link, name): (3,) mm in the link frame}: 4 nests each on links K-1 and K-2, 40-90
    mm from the link origin, off the joint axes."""
    out = {}
    for link in (K - 1, K - 2):
        for i in range(4):
            ang = rng.uniform(0, 2 * math.pi) + i * math.pi / 2
            rad = rng.uniform(40.0, 90.0)
            out[(link, f"nest-{link}{'abcd'[i]}")] = np.array(
                [rad * math.cos(ang), rad * math.sin(ang), rng.uniform(-40.0, 40.0)])
    return out


def _look_at(eye, target, up) -> np.ndarray:
    """Camera pose T_0_c (OpenCV: z forward, y down) at ``eye`` looking at ``target``."""
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    if abs(np.dot(z, up)) > 0.9:
        up = np.array([1.0, 0.0, 0.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    return _hom(np.column_stack([x, np.cross(z, x), z]), eye)


def _setup_q(rng) -> np.ndarray:
    q = rng.uniform(-math.radians(50), math.radians(50), K)
    q[1] = rng.uniform(math.radians(20), math.radians(60))  # the arm reaches out (loaded)
    q[K - 2:] = rng.uniform(-math.radians(10), math.radians(10), 2)
    return q


class _Job:
    """The true poses of one tracker job."""

    def __init__(self, case: Case, seed: int):
        rng = np.random.default_rng(seed)
        self.rng = rng
        self.scale = (case.compliance_scale if case.compliance_scale is not None else
                      float(math.exp(rng.uniform(*np.log(case.compliance_range)))))
        self.arm = ElasticArm.make(rng, self.scale)
        ids, sweeps = _config_ids()
        self.ids, self.sweeps = ids, sweeps
        q0 = _setup_q(rng)
        self.q = {}
        for j in (K, K - 1):
            for c, off in sweeps[j]:
                q = q0.copy()
                q[j - 1] += off
                self.q[c] = q
        self.F = {c: self.arm.frames(self.q[c]) for c in ids}
        # tracker 1.2-1.9 m away, its frame turned about the vertical
        yaw = rng.uniform(-math.pi, math.pi)
        p_base = _rot("z", yaw) @ np.array([1300.0, rng.uniform(-300, 300), -350.0])
        self.T_L_0 = _hom(_rot("z", rng.uniform(-math.pi, math.pi)), p_base)
        T_0_m1s = self.F["setup"][K] @ self.arm.T_K_m1
        n = T_0_m1s[:3, 2]
        eye = T_0_m1s[:3, 3] + rng.uniform(400, 450) * (
            _rot("z", rng.normal(0, 0.15)) @ _rot("x", rng.normal(0, 0.15)) @ n)
        self.T_0_c = _look_at(eye, T_0_m1s[:3, 3], np.array([0.0, 0.0, 1.0]))
        self.T_c_0 = _inv(self.T_0_c)
        # marker-2 on a stand in the camera's view, facing it within 30 deg
        T_c_m2 = _hom(_rot("y", math.pi) @ _rot("xy", rng.uniform(-0.5, 0.5, 2)),
                      [rng.uniform(-120, 120), rng.uniform(-100, 100), rng.uniform(480, 600)])
        self.T_0_m2 = self.T_0_c @ T_c_m2
        nests = _nest_positions(rng, self.arm)
        self.nests = nests if case.nests else {}
        # the noise: its own stream per case, so that the cases of one seed share the arm and
        # the set-up but not the noise
        self.noise_rng = np.random.default_rng(
            [seed, round(1000 * case.noise_scale), round(1000 * (case.declared_scale or 0.0)),
             int(case.nests)])

    def T_L_m1(self, c) -> np.ndarray:
        return self.T_L_0 @ self.F[c][K] @ self.arm.T_K_m1

    def T_c_m1(self, c) -> np.ndarray:
        return self.T_c_0 @ self.F[c][K] @ self.arm.T_K_m1

    def photographed(self) -> list:
        """Configurations where marker-1 faces the camera within 50 deg."""
        out = []
        for c in self.ids:
            z = self.T_c_m1(c)[:3, 2]
            if -z[2] > math.cos(math.radians(50.0)):
                out.append(c)
        return out

    def truth(self) -> tuple[np.ndarray, float, float]:
        """T_K_m1 in the F_K convention (sweep mean) and how far link K-1 moved during the
        joint-K sweep (max over the sweep: mm at the marker, mrad)."""
        al, a = self.arm.true[K - 1, :2]
        _, _, th_nom, d_nom = self.arm.nominal[K - 1]
        T_L_7s = self.T_L_0 @ self.F["setup"][K - 1]
        qs = self.q["setup"][K - 1]
        F_conv = T_L_7s @ _hom(_rot("x", al)) @ _hom(p=[a, 0, 0]) @ _hom(_rot("z", th_nom + qs)) \
            @ _hom(p=[0, 0, d_nom])
        per, mm, mrad = [], 0.0, 0.0
        for c, off in self.sweeps[K]:
            T_L_7c = self.T_L_0 @ self.F[c][K - 1]
            back = T_L_7s @ _inv(T_L_7c)  # where link K-1 was at the set-up
            per.append(_inv(F_conv @ _hom(_rot("z", off))) @ back @ self.T_L_m1(c))
            e = _twist_error(T_L_7s, T_L_7c)
            mrad = max(mrad, 1e3 * float(np.linalg.norm(e[3:])))
            p = self.T_L_m1(c)[:3, 3]
            mm = max(mm, float(np.linalg.norm(_apply(back, p) - p)))
        return _mean_pose(per), mm, mrad


# ------------------------------------------------------------------------------ files


def _csv(path: Path, header, rows) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)


def _configs_rows(job: _Job, ids) -> list:
    return [[c, i, 0] + [f"{math.degrees(v):.9f}" for v in job.q[c]] for i, c in enumerate(ids)]


def _tracker_json(case: Case, job: _Job) -> dict:
    dec = case.noise_scale if case.declared_scale is None else case.declared_scale
    targets = {"marker-1": {"kind": "marker", "link": K, "plate_size_mm": case.plate_mm[0]},
               "marker-2": {"kind": "marker", "link": 0, "plate_size_mm": case.plate_mm[1]}}
    for (link, name) in job.nests:
        targets[name] = {"kind": "nest", "link": link}
    return {"format": "elastocal-tracker", "version": 1, "smr_radius_mm": case.smr_radius_mm,
            "instrument": {"model": "elastocal.worlds.tracker_world", "mpe_um": 15.0 * dec,
                           "mpe_um_per_m": 5.0 * dec},
            "configs": "tracker_configs.csv", "camera_configs": "setup_configs.csv",
            "points": "touches.csv", "setup_config": "setup",
            "sweeps": [{"joint": j, "configs": [c for c, _ in job.sweeps[j]]} for j in (K, K - 1)],
            "targets": targets, "notes": "elastocal/worlds/tracker_world.py"}


def _touches(case: Case, job: _Job) -> list:
    trk = _Tracker(case, job.T_L_0, job.noise_rng)
    for c in job.ids:
        trk.plate(c, "marker-1", job.T_L_m1(c), case.plate_mm[0], case.n_face, case.n_rim)
        for (link, name), p in job.nests.items():
            trk.read(c, name, "centre", _apply(job.T_L_0 @ job.F[c][link], p[None]),
                     case.nest_readings)
    trk.plate("setup", "marker-2", job.T_L_0 @ job.T_0_m2, case.plate_mm[1], case.n_face_m2,
              case.n_rim_m2)
    return trk.rows


def _camera_rows(case: Case, job: _Job, photographed) -> list:
    """poses_cam.csv rows: marker-1 at the photographed tracker configurations, marker-2
    there and in ``n_marker2_views`` other pictures (the calibration's)."""
    rng = job.noise_rng
    sp = np.asarray(case.cam_sigma_mm)
    b2 = (rng.normal(size=3) * case.cam_bias_mm, rng.normal(size=3) * case.cam_bias_rad)
    T_c_m2 = job.T_c_0 @ job.T_0_m2
    rows = []

    def row(cfg, mid, role, T, bias):
        w = rng.normal(size=3) * case.cam_sigma_rad + bias[1]
        dp = rng.normal(size=3) * sp + bias[0]
        Tn = _hom(Rotation.from_rotvec(w).as_matrix() @ T[:3, :3], T[:3, 3] + dp)
        qx, qy, qz, qw = Rotation.from_matrix(Tn[:3, :3]).as_quat()
        rows.append([cfg, mid, role, 50, 50, 0, *(f"{v:.9f}" for v in Tn[:3, 3]),
                     *(f"{v:.12f}" for v in (qw, qx, qy, qz)), *(f"{v:.6g}" for v in sp),
                     f"{case.cam_sigma_rad:.6g}", "0.05", "ok"])

    for c in photographed:
        row(c, 1, "marker-1", job.T_c_m1(c),
            (rng.normal(size=3) * case.cam_bias_mm, rng.normal(size=3) * case.cam_bias_rad))
        row(c, 2, "marker-2", T_c_m2, b2)
    for i in range(case.n_marker2_views):
        row(f"cal{i + 1:03d}", 2, "marker-2", T_c_m2, b2)
    return rows


POSES_CAM_HEADER = ["config", "marker_id", "role", "frames_found", "frames_used",
                    "frames_rejected", "x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz",
                    "std_x_mm", "std_y_mm", "std_z_mm", "std_rot_rad", "reproj_rms_px", "flags"]


def write_dataset(case: Case, seed: int, out_dir) -> SimTruth:
    """Write robot.toml, setup.json, tracker/ and poses_cam.csv of one simulated job into
    ``out_dir``; return the truth."""
    out = Path(out_dir)
    job = _Job(case, seed)
    out.mkdir(parents=True, exist_ok=True)
    (out / "robot.toml").write_text(job.arm.robot_toml())
    (out / "setup.json").write_text(json.dumps({"T_m2_0": _inv(job.T_0_m2).tolist()}))
    t = out / "tracker"
    t.mkdir(exist_ok=True)
    (t / "tracker.json").write_text(json.dumps(_tracker_json(case, job), indent=1))
    head = ["config", "seq", "load_kg"] + [f"q{j + 1}_deg" for j in range(K)]
    photo = job.photographed()
    _csv(t / "tracker_configs.csv", head, _configs_rows(job, job.ids))
    _csv(t / "setup_configs.csv", head, _configs_rows(job, photo))
    _csv(t / "touches.csv", ["config", "target", "feature", "x_mm", "y_mm", "z_mm",
                             "n_readings"], _touches(case, job))
    _csv(out / "poses_cam.csv", POSES_CAM_HEADER, _camera_rows(case, job, photo))
    T_K_m1, mm, mrad = job.truth()
    return SimTruth(job.T_c_0, T_K_m1, job.scale, mm, mrad,
                    {"photographed": len(photo), "seed": seed})


# ------------------------------------------------------------------------------ scoring


def _score(e3: np.ndarray, C3: np.ndarray) -> tuple[float, float]:
    """(error norm, equivalent normal z of the 3-dof Mahalanobis distance)."""
    m2 = float(e3 @ np.linalg.solve(C3, e3))
    p = float(chi2.sf(m2, 3))
    return float(np.linalg.norm(e3)), float(norm.isf(max(p, 1e-300) / 2.0))


@dataclass(frozen=True)
class Outcome:
    """One run: errors against the truth (norms, mm and mrad), the reported 1-sigma norms
    (sqrt of the trace of the covariance block) and the equivalent-normal z of the error
    (3-dof Mahalanobis distance turned into the two-sided normal quantile of the same
    probability), whether handeye trusted the result, and why not."""

    case: str
    seed: int
    err: dict  # name -> (pos mm, rot mrad)
    sigma: dict  # name -> (pos mm, rot mrad)
    z: dict  # name -> (z pos, z rot)
    trusted: bool
    reasons: tuple
    goals_met: dict
    truth: SimTruth
    refused: tuple = ()  # names of the checks that refused
    factor_K: float = 1.0  # the checks' factor on the T_K_m1 sigma

    def covered(self, name: str, k: float = 3.0) -> bool:
        return max(self.z[name]) <= k

    def misses_goal(self, name: str, k: float = 3.0) -> bool:
        """The error is beyond the goal *and* beyond k reported sigma (in either part)."""
        g = GOALS[name]
        return any(self.err[name][i] > g[i] and self.z[name][i] > k for i in range(2))


def run_case(case: Case, seed: int, work_dir, options=None) -> Outcome:
    """Simulate one job into ``work_dir`` and run compute_handeye on it (forced, so that an
    untrusted result is returned with its reasons instead of raised)."""
    from handeye import HandEyeOptions, compute_handeye

    truth = write_dataset(case, seed, work_dir)
    opts = options or HandEyeOptions(classic=False, force=True)
    res = compute_handeye(work_dir, Path(work_dir) / "poses_cam.csv", opts)
    return outcome_of(case, seed, truth, res)


def outcome_of(case: Case, seed: int, truth: SimTruth, res) -> Outcome:
    """Score a HandEyeResult against the truth of its simulated job."""
    err, sig, z = {}, {}, {}
    for name, est, T_true in (("T_c_0", res.T_c_0, truth.T_c_0),
                              ("T_K_m1", res.T_K_m1, truth.T_K_m1)):
        e = _twist_error(est.T, T_true)
        C = est.cov
        ep, zp = _score(e[:3], C[:3, :3])
        er, zr = _score(e[3:], C[3:, 3:])
        err[name] = (ep, 1e3 * er)
        sig[name] = (math.sqrt(np.trace(C[:3, :3])), 1e3 * math.sqrt(np.trace(C[3:, 3:])))
        z[name] = (zp, zr)
    goals = {"T_c_0" if k == "T_c_0" else "T_K_m1": v["met"] for k, v in res.goals.items()}
    refused = tuple(c.name for c in res.checks if c.level == "refuse")
    return Outcome(case.label, seed, err, sig, z, res.trusted, tuple(res.untrusted_reasons),
                   goals, truth, refused, float(res.sigma_factors.get("T_K_m1", 1.0)))


def coverage_rows(outcomes: list) -> dict:
    """Per transform and part: trusted count, the fraction of trusted results within 3
    reported sigma, the trusted results that miss the goal by more than 3 sigma, and the
    median / max error and reported sigma."""
    out = {}
    trusted = [o for o in outcomes if o.trusted]
    for name in ("T_c_0", "T_K_m1"):
        for i, part in enumerate(("pos", "rot")):
            z = np.array([o.z[name][i] for o in trusted])
            out[(name, part)] = {
                "n": len(outcomes), "trusted": len(trusted),
                "within_3sigma": float(np.mean(z <= 3.0)) if len(z) else float("nan"),
                "bad_trusted": sum(1 for o in trusted if o.err[name][i] > GOALS[name][i]
                                   and o.z[name][i] > 3.0),
                "err_median": float(np.median([o.err[name][i] for o in outcomes])),
                "err_max": float(np.max([o.err[name][i] for o in outcomes])),
                "sigma_median": float(np.median([o.sigma[name][i] for o in outcomes])),
                "err_max_trusted": (float(np.max([o.err[name][i] for o in trusted]))
                                    if trusted else float("nan")),
            }
    return out
