"""Vision's linear-response rule (vision/gate.py ``linearity_verdict``): a gamma is told
from read noise by the edge profiles' asymmetry, a declared response wins, inconclusive
evidence keeps the marker flagged ``noise-unverified`` with a widened sigma, and every
refusal/flag says what helps. Worlds: analytic edge profiles (scipy's erf, pixel-box
integrated) and synthetic_images renders (elastocal/worlds/linearity_world.py)."""

from dataclasses import replace

import cv2
import numpy as np
import pytest
from scipy.special import erf

import elastocal.worlds.linearity_world as W
from calib.utils import se3
from synthetic_images.render import RenderSettings, render_roi
from vision.corners import profile_asymmetry
from vision.folder import process_config
from vision.gate import FLAG_UNVERIFIED

#: the acceptance figure of issue 19 (shot noise gave 1.57 um on the issue's renderer).
#: Measured on this world with the detector's default column step 1 (every pixel line;
#: benchmarks/bench_gate_linearity.py --seeds 3): 1.05, 1.59, 1.83 um declared linear
#: (seed 0 is this test's: margin 1.9x there, 9 % on the worst seed), 0.65-1.37 um with
#: shot noise; the single-frame RMS / sqrt(5) 1.22-1.71 um. With step 2 it is 1.81-3.49
#: um (2 DN of read noise at the black print is 3.6x its shot noise there).
RMS_DECLARED_UM = 2.0


def _profiles(n, blur_px, gamma=1.0, black=0.05, white=0.8, noise=0.0, seed=0, phase=None):
    """``n`` pixel lines across a straight edge at random sub-pixel positions: the
    pixel-box integral of a Gaussian-blurred step from ``black`` to ``white`` (light),
    encoded ``light^(1 / gamma)``, plus Gaussian noise ``noise`` (normalised units);
    ``phase``: every line's edge at this position (px) instead; returns f (n, 21)
    normalised to the encoded black/white, their sums, noise var."""
    rng = np.random.default_rng(seed)
    e = rng.uniform(-0.5, 0.5, n)[:, None]  # edge position about the window centre (px)
    if phase is not None:
        e = np.full((n, 1), float(phase))
    x = np.arange(-10, 11)[None, :] - e
    s = blur_px * np.sqrt(2.0)

    def cum(t):  # integral of the unit step blurred by the Gaussian
        return 0.5 * (t * (1 + erf(t / s)) + s / np.sqrt(np.pi) * np.exp(-(t / s) ** 2))

    step = cum(x + 0.5) - cum(x - 0.5)  # pixel-box average of the blurred step
    light = black + (white - black) * step
    lo, hi = black ** (1 / gamma), white ** (1 / gamma)
    f = (light ** (1 / gamma) - lo) / (hi - lo) + rng.normal(scale=noise, size=light.shape)
    return f, f.sum(axis=1), np.full(f.shape, noise**2)


def test_asymmetry_zero_when_linear_positive_with_a_gamma():
    """Noise-free: a linear edge gives |A| < 1e-3 px at 0.7-1.5 px blur (random phases),
    gamma 2.2 gives +0.03 to +0.07 (the renders: +0.045 at 1 px), gamma 1.4 about
    +0.02; the renders' values are within these bands."""
    for blur in (0.7, 1.0, 1.5):
        a_lin, _ = profile_asymmetry(*_profiles(400, blur))
        a_g22, _ = profile_asymmetry(*_profiles(400, blur, gamma=2.2))
        a_g14, _ = profile_asymmetry(*_profiles(400, blur, gamma=1.4))
        assert abs(a_lin) < 1e-3, (blur, a_lin)
        assert 0.03 < a_g22 < 0.075, (blur, a_g22)
        assert 0.01 < a_g14 < 0.035 and a_g14 < a_g22, (blur, a_g14)


def test_asymmetry_sampling_small_for_a_smooth_psf():
    """Every line at one sub-pixel phase (an edge square to the pixel grid), a smooth
    Gaussian PSF over the pixel box: the sampled statistic's offset is at most 1e-4 px at
    1 px of blur (measured 8e-6) and 3e-3 at 0.7 (1.3e-3); the renders' discrete blur
    leaves 0.016 and 0.032 (the gate's floor, vision/gate.py)."""
    for blur, lim in ((1.0, 1e-4), (0.7, 3e-3)):
        worst = 0.0
        for ph in np.linspace(-0.5, 0.5, 21):
            worst = max(worst, abs(profile_asymmetry(*_profiles(50, blur, phase=ph))[0]))
        assert worst < lim, (blur, worst)


def test_linear_views_square_to_the_grid_are_not_refused():
    """The worst case of the sampling floor on the renders: a marker square to the pixel
    grid at 3 sub-pixel phases, 0.7 px blur, half-scale camera, 8-bit shot noise: never
    refused (the floor holds), the noise index confirms linearity."""
    cam = W.camera(0.5)
    rng = np.random.default_rng(3)
    px_mm = 400.0 / cam.fx
    for ph in (0.0, 0.33, 0.67):
        T = se3.make_T(se3.rot_x(np.pi), [20.0 + ph * px_mm, -15.0 + ph * px_mm, 400.0])
        roi, (u0, v0) = render_roi(cam, W.MK, {1: T}, rng,
                                   RenderSettings(blur_sigma_px=0.7).with_sensor(W.SENSORS["shot"]))
        img = np.zeros((cam.height, cam.width), roi.dtype)
        img[v0:v0 + roi.shape[0], u0:u0 + roi.shape[1]] = roi
        r = W.measure(cam, T, [img])
        assert r.linearity == ("linear",), (ph, r)


def test_asymmetry_unbiased_under_noise_and_its_standard_error_calibrated():
    """Read noise of 2 DN over a contrast of 190 DN (0.0105 normalised) on 300 lines:
    over 200 edges the mean asymmetry is 0 within 3 standard errors of the mean and the
    z-scores A / se spread as a standard normal (their sd in 0.8-1.25: 200 samples give
    +- 0.05)."""
    z, a = [], []
    for k in range(200):
        ak, se = profile_asymmetry(*_profiles(300, 1.0, noise=0.0105, seed=k))
        a.append(ak)
        z.append(ak / se)
    a, z = np.array(a), np.array(z)
    assert abs(a.mean()) < 3 * a.std() / np.sqrt(len(a)), a.mean()
    assert 0.8 < z.std() < 1.25, z.std()


@pytest.fixture(scope="module")
def half():
    """Half-scale camera, one pose at 420 mm / 30 deg, 3 frames per sensor."""
    cam = W.camera(0.5)
    T = W.poses(3, seed=2)[1]
    rng = np.random.default_rng(7)
    return cam, T, {k: W.render(cam, T, s, 3, rng) for k, s in W.SENSORS.items()}


def test_read_noise_undeclared_is_kept_flagged_and_widened(half):
    """Read-noise-limited linear frames: the noise index is about 0, the asymmetry shows
    no gamma, so without a declared response every frame is kept as ``unverified`` with
    a widened depth sigma (at least 10x the declared one: the widening is ~0.2 px radial
    against ~0.01 px of noise), the same corners, a message naming what helps; declared
    linear, the same frames are ``declared`` with the plain sigma."""
    cam, T, frames = half
    plain = W.measure(cam, T, frames["read-2DN"], W.LINEAR_RESPONSE)
    loose = W.measure(cam, T, frames["read-2DN"])
    assert plain.linearity == ("declared",) * 3 and loose.linearity == ("unverified",) * 3
    assert loose.n_kept == plain.n_kept == 3 and loose.dz_um == pytest.approx(plain.dz_um)
    assert loose.sigma_z_um > 10 * plain.sigma_z_um
    assert abs(loose.dz_um) < 3 * loose.sigma_z_um
    # the widening reaches cov and std alike (vision/unverified.py; they agree to 5 %)
    assert loose.cov_sigma_z_um == pytest.approx(loose.sigma_z_um, rel=0.05), loose
    assert FLAG_UNVERIFIED in loose.reason and '"response": {"dn": [0, 255]' in loose.reason
    shot = W.measure(cam, T, frames["shot"])
    assert shot.linearity == ("linear",) * 3  # shot noise: the noise index confirms


def test_gamma_refused_with_what_helps_even_when_read_noise_limited(half):
    """Gamma 2.2: refused on the asymmetry (+0.046 +- 0.005 px with shot noise, +0.077 +-
    0.017 with read noise, measured) or on a noise index below -0.5 (read noise: -2.4) --
    never an unflagged pose; the message says what helps. Declared linear, a gamma-2.2
    camera is still refused on the asymmetry."""
    cam, T, frames = half
    for key in ("gamma-2.2", "read-2DN+gamma-2.2"):
        r = W.measure(cam, T, frames[key])
        assert "linear" not in r.linearity and "declared" not in r.linearity, (key, r)
        if r.n_kept:  # kept only as unverified: its widened sigma covers the bias
            assert abs(r.dz_um) < 5 * r.sigma_z_um, (key, r)
        assert "gamma" in r.reason and "camera.json" in r.reason, r.reason
    # a gamma camera declared linear: the declaration does not hide the asymmetry
    r = W.measure(cam, T, frames["gamma-2.2"], W.LINEAR_RESPONSE)
    assert r.n_kept == 0 and "declared 'response'" in r.reason, r


def test_folder_row_flag_and_issue(half, tmp_path):
    """Through process_config (as `elastocal vision` runs it): the read-noise frames give
    a row flagged ``ok;noise-unverified`` and one issue per marker with the help text;
    declaring the linear response in the camera gives a plain ``ok`` row."""
    cam, T, frames = half
    for k, img in enumerate(frames["read-2DN"]):
        cv2.imwrite(str(tmp_path / f"{k:03d}.png"), img)
    res = process_config("c0", tmp_path, cam, W.MK)
    row = next(m for m in res.markers if m.marker_id == 1)
    assert row.flags[0] == "ok" and FLAG_UNVERIFIED in row.flags, row.flags
    issue = [i for i in res.issues if i.kind == FLAG_UNVERIFIED]
    assert len(issue) == 1 and "3 of 3 frames" in str(issue[0]) and "camera.json" in str(issue[0])
    p = row.pose  # the pooled bias in cov and std alike, kept for the pooled repeatability
    assert p.cov_bias is not None and np.sqrt(p.cov[2, 2]) == pytest.approx(p.std[2], rel=0.05)
    res = process_config("c0", tmp_path, replace(cam, response=W.LINEAR_RESPONSE), W.MK)
    row = next(m for m in res.markers if m.marker_id == 1)
    assert FLAG_UNVERIFIED not in row.flags and row.flags[0] == "ok", row.flags


@pytest.fixture(scope="module")
def read_noise_world():
    """The issue's set: 6 configurations x 5 frames at 300-600 mm, tilt 0-50 deg, a linear
    sensor with a constant 2 DN of noise, the full-resolution camera."""
    cam = W.camera(1.0)
    poses = W.poses(6, seed=0)
    rng = np.random.default_rng(1000)
    return cam, poses, [W.render(cam, T, W.SENSORS["read-2DN"], 5, rng) for T in poses]


@pytest.mark.slow
def test_read_noise_limited_declared_linear_every_marker_measured(read_noise_world):
    """Declared linear, the detector's default settings: all 30 frames measured, none
    flagged; the depth RMS of the averaged poses (and the single-frame RMS over sqrt(5))
    at most RMS_DECLARED_UM (benchmarks/bench_gate_linearity.py, see
    the constant) and every pose within 4 sigma. (Without the declaration the frames
    are kept, flagged and widened: test_read_noise_undeclared_is_kept_flagged_and_widened
    at half scale; on this set the benchmark gives 30/30 unverified, median depth sigma
    135 um.)"""
    cam, poses, images = read_noise_world
    plain = [W.measure(cam, T, ims, W.LINEAR_RESPONSE)
             for T, ims in zip(poses, images)]
    assert sum(r.n_kept for r in plain) == 30
    assert all(v == "declared" for r in plain for v in r.linearity)
    dz = np.array([r.dz_um for r in plain])
    sig = np.array([r.sigma_z_um for r in plain])
    assert np.sqrt(np.mean(dz**2)) <= RMS_DECLARED_UM, dz
    one = np.array([d for r in plain for d in r.frame_dz_um])
    assert np.sqrt(np.mean(one**2) / 5) <= RMS_DECLARED_UM, one
    assert np.all(np.abs(dz) < 4 * sig), (dz, sig)


@pytest.mark.slow
def test_gamma_never_an_ok_pose_off_by_5_sigma():
    """Gamma 2.2 (shot noise, and read noise), 3 configurations x 5 frames at half scale
    (300, 450, 600 mm): no frame passes as linear; a frame kept as unverified gives a pose
    within 5 sigma (measured: every frame refused; the benchmark: 0 of 30 kept at full
    resolution, also when declared linear)."""
    cam = W.camera(0.5)
    poses = W.poses(3, seed=1)
    rng = np.random.default_rng(2000)
    for key in ("gamma-2.2", "read-2DN+gamma-2.2"):
        for T in poses:
            r = W.measure(cam, T, W.render(cam, T, W.SENSORS[key], 5, rng))
            assert not {"linear", "declared"} & set(r.linearity), (key, r.linearity)
            assert r.n_kept == 0 or abs(r.dz_um) < 5 * r.sigma_z_um, (key, r)


def _obs(asym_px, se_px, blur_px=1.0):
    """A stand-in for a MarkerObservation kept as unverified (what pool_unverified reads)."""
    from types import SimpleNamespace

    from vision.gate import ROUTE_EDGE, GateValues
    g = GateValues(1.0, 1.0, 1.0, True, asymmetry_px=asym_px, asymmetry_se_px=se_px,
                   linearity="unverified", widen_px=1.0)
    return SimpleNamespace(route=ROUTE_EDGE, gate=g, blur_px=blur_px)


def test_pooled_evidence_narrows_the_widening_and_adds_up_to_a_refusal():
    """Five frames with no asymmetry (0 +- 0.004 px, read noise at 400 mm): the pooled
    widening is 25 x 2 x 0.004 / sqrt(5) = 0.089 px, sqrt(5) narrower than one frame's;
    five frames each 2.5 standard errors above the floor (suggestive only) are together
    5.6 above it: refused as nonlinear with what helps."""
    from vision.gate import GateLimits, asymmetry_floor, unverified_bias_px
    from vision.unverified import pool_unverified

    lim = GateLimits()
    one = unverified_bias_px(0.0, 0.004, lim)
    p = pool_unverified([_obs(0.0, 0.004)] * 5, lim)
    assert not p.nonlinear and p.widen_px == pytest.approx(one / np.sqrt(5), rel=1e-9)
    floor = asymmetry_floor(1.0, lim)
    p = pool_unverified([_obs(floor + 2.5 * 0.004, 0.004)] * 5, lim)
    assert p.nonlinear and p.widen_px == 0 and "gamma" in p.reason and "camera.json" in p.reason
    assert pool_unverified([_obs(floor + 2.5 * 0.004, 0.004)], lim).nonlinear is False
