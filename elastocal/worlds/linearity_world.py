"""A small marker world for vision's linearity rule (vision/gate.py): one 50 mm ArUco
marker seen at 300-600 mm and up to 50 deg of tilt by the paper's camera (optionally
scaled), rendered by synthetic_images (its own projection and sensor model:
synthetic_images/render.py, sensor.py) through one of several sensors -- shot-noise
limited, read-noise limited (constant 2 DN), gamma 2.2 -- then measured as a user would:
``MarkerDetector`` on each frame, ``average_marker`` over the frames of a configuration
with the folder's pooling of unverified evidence (vision/unverified.py).

Used by tests/test_gate_linearity.py and benchmarks/bench_gate_linearity.py."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from calib.utils import se3
from synthetic_images.render import RenderSettings, render_roi, scaled_camera
from synthetic_images.sensor import SensorSettings
from vision.average import FrameCorners, average_marker
from vision.camera import paper_camera
from vision.detect import DetectorSettings, MarkerDetector
from vision.gate import ROUTE_EDGE
from vision.markers import default_markers
from vision.pose import solve_square
from vision.response import Response
from vision.unverified import pool_route_frames, with_radial_bias

MK = default_markers()
SIZE_MM = 50.0
#: a full well so large that shot noise vanishes: read noise alone, 2 DN (8 bit)
_FW = 1e8
SENSORS = {
    "shot": SensorSettings(),
    "read-2DN": SensorSettings(full_well_e=_FW, read_noise_e=2.0 * _FW / 255),
    "gamma-2.2": SensorSettings(gamma=2.2),
    "read-2DN+gamma-2.2": SensorSettings(full_well_e=_FW, read_noise_e=2.0 * _FW / 255, gamma=2.2),
}
#: what a user with a linear camera declares in camera.json
LINEAR_RESPONSE = Response((0.0, 255.0), (0.0, 255.0))


def camera(scale: float = 1.0):
    cam = paper_camera()
    return cam if scale == 1 else scaled_camera(cam, scale)


def poses(n: int, seed: int = 0) -> list[np.ndarray]:
    """``n`` marker poses T_c_m (4, 4) mm: depth 300-600 mm and tilt 0-50 deg (each spread
    evenly, paired at random), the tilt about a random in-plane axis, a random spin, the
    centre within 60 mm of the optical axis."""
    rng = np.random.default_rng(seed)
    out = []
    tilts = rng.permutation(np.linspace(0.0, 50.0, n))
    for k, z in enumerate(np.linspace(300.0, 600.0, n)):
        tilt = np.radians(tilts[k])
        axis = rng.uniform(0, 2 * np.pi)
        R = (se3.rot_z(axis) @ se3.rot_x(tilt) @ se3.rot_z(-axis) @ se3.rot_x(np.pi)
             @ se3.rot_z(rng.uniform(-np.pi, np.pi)))
        out.append(se3.make_T(R, [*rng.uniform(-60.0, 60.0, 2), z]))
    return out


@dataclass(frozen=True)
class ConfigResult:
    """One configuration: frames seen/kept, the averaged pose's depth error (um) and 1-sigma
    (um, of its ``std``), the linearity verdicts of its frames (``dropped``: refused, pooled
    evidence included), and the first refusal reason / note."""

    n_frames: int
    n_kept: int
    dz_um: float
    sigma_z_um: float
    linearity: tuple
    reason: str
    frame_dz_um: tuple = ()  # depth error (um) of each kept frame's own square pose
    detect_s: float = float("nan")  # the detector's mean time per frame (s)
    cov_sigma_z_um: float = float("nan")  # the depth 1-sigma (um) of the pose's ``cov``


def render(cam, T: np.ndarray, sensor: SensorSettings, n_frames: int, rng) -> list[np.ndarray]:
    """``n_frames`` frames (H, W) of marker 1 at ``T`` through ``sensor`` (the marker's
    region rendered, the rest of the frame black)."""
    st = RenderSettings().with_sensor(sensor)
    out = []
    for _ in range(n_frames):
        roi, (u0, v0) = render_roi(cam, MK, {1: T}, rng, st)
        img = np.zeros((cam.height, cam.width), roi.dtype)
        img[v0:v0 + roi.shape[0], u0:u0 + roi.shape[1]] = roi
        out.append(img)
    return out


def measure(cam, T: np.ndarray, images: list, declared: Response | None = None,
            column_step: int | None = None) -> ConfigResult:
    """Measure the frames ``images`` of marker 1 (true pose ``T``) with the camera ``cam``
    (``declared``: the response given in its camera.json; ``column_step`` the detector's,
    vision/detect.py ``DetectorSettings``; None: its default)."""
    st = DetectorSettings() if column_step is None else DetectorSettings(column_step=column_step)
    det = MarkerDetector(replace(cam, response=declared), MK, st)
    n_frames = len(images)
    frames, obs, verdicts, reason, frame_dz = [], [], [], "", []
    t0 = time.perf_counter()
    detections = [det.detect(img) for img in images]
    detect_s = (time.perf_counter() - t0) / max(len(images), 1)
    for k, fd in enumerate(detections):
        ob = fd.observations.get(1)
        if ob is None:
            verdicts.append("dropped")
            reason = reason or fd.failed.get(1, "not found")
            continue
        verdicts.append(ob.gate.linearity if ob.gate is not None else ob.route)
        reason = reason or (ob.gate.note if ob.gate is not None else "")
        frames.append(FrameCorners(f"{k:03d}", ob.corners_ideal, ob.cov_ideal))
        obs.append(ob)
        one = solve_square(cam, ob.corners_ideal, SIZE_MM, ob.cov_ideal).best
        frame_dz.append(float(one.T_c_m[2, 3] - T[2, 3]) * 1e3)
    # the folder's rule (vision/folder.py): one route, the unverified evidence pooled
    on = [k for k, ob in enumerate(obs) if ob.route == ROUTE_EDGE] or list(range(len(obs)))
    dropped: dict = {}
    route_frames, pooled = pool_route_frames([frames[k] for k in on], [obs[k] for k in on],
                                             obs[on[0]].route if obs else ROUTE_EDGE, dropped)
    kept = [k for k in on if frames[k].frame not in dropped]
    for k in on:
        if frames[k].frame in dropped:
            verdicts[int(frames[k].frame)] = "dropped"
            reason = dropped[frames[k].frame]
    if not route_frames:
        return ConfigResult(n_frames, 0, float("nan"), float("nan"), tuple(verdicts), reason,
                            detect_s=detect_s)
    p = average_marker(cam, SIZE_MM, route_frames)
    if p.T_c_m is None:
        return ConfigResult(n_frames, len(kept), float("nan"), float("nan"), tuple(verdicts), reason,
                            detect_s=detect_s)
    if pooled is not None and not pooled.nonlinear:
        p = with_radial_bias(p, cam, SIZE_MM, pooled.widen_px)
    return ConfigResult(n_frames, len(kept), float(p.T_c_m[2, 3] - T[2, 3]) * 1e3,
                        float(p.std[2]) * 1e3, tuple(verdicts), reason,
                        tuple(frame_dz[k] for k in kept), detect_s,
                        float(np.sqrt(p.cov[2, 2])) * 1e3)
