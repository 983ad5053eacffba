"""A small marker world for vision's linearity rule (vision/gate.py): one 50 mm ArUco
marker seen at 300-600 mm and up to 50 deg of tilt by the paper's camera (optionally
scaled), rendered by synthetic_images (its own projection and sensor model:
synthetic_images/render.py, sensor.py) through one of several sensors -- shot-noise
limited, read-noise limited (constant 2 DN), gamma 2.2 -- then measured as a user would:
``MarkerDetector`` on each frame, ``average_marker`` over the frames of a configuration.

Used by tests/test_gate_linearity.py and benchmarks/bench_gate_linearity.py."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from calib.utils import se3
from synthetic_images.render import RenderSettings, render_roi, scaled_camera
from synthetic_images.sensor import SensorSettings
from vision.average import FrameCorners, average_marker
from vision.camera import paper_camera
from vision.detect import DetectorSettings, MarkerDetector
from vision.markers import default_markers
from vision.pose import solve_square
from vision.response import Response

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
    (um), the linearity verdicts of its frames, and the first refusal reason / note."""

    n_frames: int
    n_kept: int
    dz_um: float
    sigma_z_um: float
    linearity: tuple
    reason: str
    frame_dz_um: tuple = ()  # depth error (um) of each kept frame's own square pose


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
            column_step: int = 2) -> ConfigResult:
    """Measure the frames ``images`` of marker 1 (true pose ``T``) with the camera ``cam``
    (``declared``: the response given in its camera.json; ``column_step`` the detector's,
    vision/detect.py ``DetectorSettings``)."""
    det = MarkerDetector(replace(cam, response=declared), MK,
                         DetectorSettings(column_step=column_step))
    n_frames = len(images)
    frames, verdicts, reason, frame_dz = [], [], "", []
    for k, img in enumerate(images):
        fd = det.detect(img)
        ob = fd.observations.get(1)
        if ob is None:
            verdicts.append("dropped")
            reason = reason or fd.failed.get(1, "not found")
            continue
        verdicts.append(ob.gate.linearity if ob.gate is not None else ob.route)
        reason = reason or (ob.gate.note if ob.gate is not None else "")
        frames.append(FrameCorners(f"{k:03d}", ob.corners_ideal, ob.cov_ideal))
        one = solve_square(cam, ob.corners_ideal, SIZE_MM, ob.cov_ideal).best
        frame_dz.append(float(one.T_c_m[2, 3] - T[2, 3]) * 1e3)
    if not frames:
        return ConfigResult(n_frames, 0, float("nan"), float("nan"), tuple(verdicts), reason)
    p = average_marker(cam, SIZE_MM, frames)
    if p.T_c_m is None:
        return ConfigResult(n_frames, len(frames), float("nan"), float("nan"), tuple(verdicts), reason)
    return ConfigResult(n_frames, len(frames), float(p.T_c_m[2, 3] - T[2, 3]) * 1e3,
                        float(p.std[2]) * 1e3, tuple(verdicts), reason, tuple(frame_dz))
