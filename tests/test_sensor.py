"""The world's sensor (synthetic_images/sensor.py) and vision against it: the response
measured from flat fields as EMVA 1288 does, the fixed pattern, saturation, and the bias
it leaves in vision's edge corners (with and without camera.json's ``response``)."""

from dataclasses import replace

import numpy as np
import pytest

from calib.utils import se3
from synthetic_images.render import (
    RenderSettings,
    marker_corners_px,
    render_frame,
    render_roi,
    scaled_camera,
)
from synthetic_images.sensor import SensorSettings, expose_roi, fixed_pattern, lab_sensor
from vision.camera import paper_camera
from vision.corners import refine_corners
from vision.detect import MarkerDetector
from vision.markers import default_markers
from vision.pose import solve_square
from vision.response import Response

CAM = paper_camera()
MK = default_markers()


def _flat_means(sensor: SensorSettings, levels, size=96) -> np.ndarray:
    """Mean DN of noise-free flat fields (the same pixels each time) at irradiances
    ``levels``."""
    return np.array([expose_roi(np.full((size, size), e, np.float32), None, sensor, 5120, 5120,
                                2000, 2000).astype(float).mean() for e in levels])


def test_response_monotone_and_its_linearity_error_as_stated():
    """EMVA 1288 style: flat fields from 5 % to 85 % of the well (below the knee), a
    straight line fitted, LE = (max - min) / 2 of the deviations over full scale. The bow
    of peak ``inl_rel`` over a range of length L gives ``inl_rel * L^2 / 2`` (0.6 %, L
    0.8: 0.192 %); asked within 5 % (the 16-bit rounding and the averaged fixed pattern
    add < 1 %)."""
    s = lab_sensor(bit_depth=16, noise=False)
    x = np.linspace(0.05, 0.85, 17)
    dn = _flat_means(s, x) / s.max_dn
    dev = dn - np.polyval(np.polyfit(x, dn, 1), x)
    le = (dev.max() - dev.min()) / 2
    assert abs(le / (s.inl_rel * 0.8**2 / 2) - 1) < 0.05, le
    fine = _flat_means(s, np.linspace(0.0, 1.5, 301), size=8)
    assert np.all(np.diff(fine) >= 0) and np.all(np.diff(fine[:200]) > 0)
    lin = _flat_means(SensorSettings(bit_depth=16, noise=False), x) / 65535
    assert np.abs(lin - x).max() < 2e-5  # the clean world's sensor is linear


def test_saturation_soft_knee_then_clip():
    """Linear (with its INL) below the knee, compressed above it, clipped at the top code;
    white prints at the default exposure (0.80 of the well) stay below the knee."""
    s = lab_sensor(bit_depth=16, noise=False)
    dn = _flat_means(s, [0.5, 0.52, 0.80, 0.95, 0.97, 1.3, 3.0], size=8)
    slope_mid = (dn[1] - dn[0]) / 0.02
    slope_knee = (dn[4] - dn[3]) / 0.02
    assert slope_knee < 0.7 * slope_mid  # exp(-0.5) = 0.61 at 0.95 of the well
    assert dn[2] < 0.83 * s.max_dn
    assert dn[5] == s.max_dn and dn[6] == s.max_dn
    noisy = expose_roi(np.full((64, 64), 2.0, np.float32), np.random.default_rng(0),
                       lab_sensor())
    assert np.all(noisy == 255)


def test_prnu_fixed_per_camera_and_of_the_stated_sigma():
    """The gain pattern is the camera's: the same pixels give the same values whichever
    region is computed (and whichever frame: two noisy frames share it), its spread is the
    stated 1-sigma, another serial gives another pattern."""
    s = lab_sensor()
    g_full, o_full = fixed_pattern(s, 640, 480)
    g, o = fixed_pattern(s, 640, 480, 100, 50, 64, 32)
    assert np.array_equal(g, g_full[50:82, 100:164]) and np.array_equal(o, o_full[50:82, 100:164])
    assert abs(g_full.std() / s.prnu_rel - 1) < 0.01  # 307 200 px: sd of the sd 0.13 %
    assert abs((o_full.std() * s.full_well_e) / s.dsnu_e - 1) < 0.01
    other, _ = fixed_pattern(replace(s, serial=7), 640, 480)
    assert abs(np.corrcoef(g_full.ravel(), other.ravel())[0, 1]) < 0.01
    # two noisy 16-bit frames of a flat field: their deviations from the mean correlate by
    # prnu^2 / (prnu^2 + temporal^2) (0.7 % against shot + read noise at half the well)
    s16 = lab_sensor(bit_depth=16)
    E = np.full((256, 256), 0.5, np.float32)
    a, b = (expose_roi(E, np.random.default_rng(k), s16, 5120, 5120, 0, 0).astype(float)
            for k in (1, 2))
    temporal = np.sqrt(0.5 * s.full_well_e + s.read_noise_e**2) / s.full_well_e / 0.5
    expect = s.prnu_rel**2 / (s.prnu_rel**2 + temporal**2)
    r = np.corrcoef((a - a.mean()).ravel(), (b - b.mean()).ravel())[0, 1]
    assert abs(r - expect) < 0.02, (r, expect)  # 65 536 px: sd of r 0.004


def _pose(tilt_deg=30.0, dist=400.0, spin=0.35):
    return se3.make_T(se3.rot_z(spin) @ se3.rot_x(np.pi + np.radians(tilt_deg)), [25.0, -20.0, dist])


def _depth_error_um(sensor: SensorSettings, linearise=None) -> float:
    T = _pose()
    gt = marker_corners_px(CAM, T, 50.0)
    roi, (u0, v0) = render_roi(CAM, MK, {1: T}, None, RenderSettings().with_sensor(sensor))
    img = np.zeros((CAM.height, CAM.width), roi.dtype)
    img[v0:v0 + roi.shape[0], u0:u0 + roi.shape[1]] = roi
    if linearise is not None:
        img = linearise(img)
    r = refine_corners(img, CAM, gt + np.random.default_rng(0).normal(scale=1.5, size=gt.shape))
    return float(solve_square(CAM, r.corners_ideal, 50.0, r.cov_ideal).best.T_c_m[2, 3]
                 - T[2, 3]) * 1e3


def sensor_response(sensor: SensorSettings, n: int = 129) -> Response:
    """What a flat-field sweep of ``sensor`` measures (noise-free mean DN at n levels)."""
    x = np.linspace(0.0, 1.0, n)
    dn = _flat_means(sensor, x, size=32)
    keep = np.concatenate([[True], np.diff(dn) > 0])  # the clipped top holds one value
    return Response(tuple(dn[keep]), tuple(x[keep]))


def test_vision_bias_at_the_lab_sensor_and_with_its_response():
    """The lab sensor's INL (0.6 %) moves the edge corners inwards: measured +10.6 um of
    depth at 400 mm, 30 deg (noise-free 16-bit render, so only the systematic part);
    asked in 7-14 um. Linearised with the measured response (camera.json 'response'):
    measured +0.2 um, asked below 1 um (the linear sensor gives 0.0)."""
    s = lab_sensor(bit_depth=16, noise=False)
    dz = _depth_error_um(s)
    assert 7.0 < dz < 14.0, dz
    dz_lin = _depth_error_um(s, sensor_response(s).linearise)
    assert abs(dz_lin) < 1.0, dz_lin


@pytest.fixture(scope="module")
def gamma_frame():
    """A quarter-scale frame of marker-1 at 420 mm through the lab sensor with gamma 2.2."""
    cam = scaled_camera(CAM, 0.25)
    T = _pose(25.0, 420.0)
    s = lab_sensor(gamma=2.2)
    img = render_frame(cam, MK, {1: T}, np.random.default_rng(3),
                       RenderSettings().with_sensor(s))
    return cam, T, s, img


def test_gamma_without_its_response_is_not_an_ok_edge_pose(gamma_frame):
    """Gamma 2.2 moves the edge corners by ~0.6 px (0.4 mm of depth at 400 mm on the full
    camera; benchmarks/bench_sensor.py) while the other gate figures look clean: the noise
    index (about -0.05 measured, 1 on a linear sensor) refuses the edge route, and the
    marker is dropped (AprilTag corners are as biased: no fallback); with the response in
    camera.json the frame takes the edge route at a clean depth."""
    cam, T, s, img = gamma_frame
    fd = MarkerDetector(cam, MK).detect(img)
    assert 1 not in fd.observations and "noise index" in fd.failed[1]
    cam_r = replace(cam, response=sensor_response(s))
    ob = MarkerDetector(cam_r, MK).detect(img).observations[1]
    assert ob.route == "edge" and ob.gate.noise_index > 0.8
    dz = solve_square(cam, ob.corners_ideal, 50.0, ob.cov_ideal).best.T_c_m[2, 3] - T[2, 3]
    assert abs(dz) < 0.05, dz  # quarter scale: 4x the full camera's px, noise of one frame


def test_camera_json_response_round_trip_and_bad_input():
    from calib.utils.errors import InputError
    from vision.camera import Camera

    d = {**CAM.to_dict(), "response": {"dn": [2.0, 130.0, 255.0], "signal": [0.0, 0.5, 1.0]}}
    cam = Camera.from_dict(d)
    assert cam.to_dict()["response"] == d["response"] and cam.scaled(0.5).response == cam.response
    lin = cam.response.linearise(np.array([[2, 130, 255, 66]], np.uint8))
    assert np.allclose(lin, [[2.0, 128.5, 255.0, 2.0 + 64 / 128 * 126.5]], atol=1e-4)
    for bad in ({"dn": [2.0, 1.0], "signal": [0.0, 1.0]}, {"dn": [1.0, 2.0]}, [1, 2]):
        with pytest.raises(InputError, match="response"):
            Camera.from_dict({**CAM.to_dict(), "response": bad})
