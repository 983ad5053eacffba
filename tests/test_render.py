"""The renderer against hand-computed cases and a brute-force area integral."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from calib.utils import se3
from calib.utils.errors import InputError
from synthetic_images import render as R
from synthetic_images.world import marker_set
from vision.camera import Camera, paper_camera
from vision.markers import default_markers

MS = default_markers()
FLAT = dict(blur_sigma_px=0.0, background_texture=0.0, vignetting=0.0)
W, B, G = 0.80, 0.05, 0.45  # white, black, background levels (defaults)


def _pinhole(size=2000, f=4000.0):
    return Camera(size, size, f, f, (size - 1) / 2, (size - 1) / 2)


def _fronto(cam, u_left, v_top, z=400.0, size_mm=50.0):
    """Fronto-parallel marker (printed face to the camera) whose top-left corner projects
    to (u_left, v_top)."""
    x = (u_left - cam.cx) * z / cam.fx
    y = (v_top - cam.cy) * z / cam.fy
    return se3.make_T(se3.rot_x(np.pi), [x + size_mm / 2, y + size_mm / 2, z])


def _patch(scene, cam):
    u0, v0, E = scene.patches[0]
    full = np.full((cam.height, cam.width), np.nan, np.float32)
    full[v0:v0 + E.shape[0], u0:u0 + E.shape[1]] = E
    return full


def test_box_fraction_by_hand():
    # vertical edge through the pixel: fraction = offset of the edge
    assert R._box_fraction(np.array(0.3), 1.0, 0.0) == pytest.approx(0.8)
    assert R._box_fraction(np.array(-0.5), 1.0, 0.0) == pytest.approx(0.0)
    # 45 degree edge through the centre: half; through a corner region: triangle area
    assert R._box_fraction(np.array(0.0), 1.0, 1.0) == pytest.approx(0.5)
    assert R._box_fraction(np.array(-0.5), 1.0, 1.0) == pytest.approx(0.125)
    # against Monte Carlo for random edges
    rng = np.random.default_rng(0)
    s, t = rng.uniform(-0.5, 0.5, (2, 200000))
    for a, b, d in rng.normal(size=(5, 3)):
        assert R._box_fraction(np.array(d * 0.5), a, b) == pytest.approx(
            np.mean(a * s + b * t < d * 0.5), abs=4e-3)


def test_quadrant_fractions_against_monte_carlo():
    rng = np.random.default_rng(1)
    s, t = rng.uniform(-0.5, 0.5, (2, 400000))
    m = 6
    ax, bx, ay, by = rng.normal(size=(4, m))
    dx, dy = rng.uniform(-0.4, 0.4, (2, m))
    fr = R._quadrant_fractions(dx, ax, bx, dy, ay, by)
    np.testing.assert_allclose(np.sum(fr, axis=0), 1.0, atol=1e-12)
    for i in range(m):
        left = ax[i] * s + bx[i] * t < dx[i]
        top = ay[i] * s + by[i] * t < dy[i]
        mc = [np.mean(left & top), np.mean(~left & top), np.mean(left & ~top), np.mean(~left & ~top)]
        np.testing.assert_allclose([f[i] for f in fr], mc, atol=3e-3)
    # axis-aligned lines (the fronto-parallel case): products of the offsets
    fr = R._quadrant_fractions(np.array([0.2]), np.array([1.0]), np.array([0.0]),
                               np.array([-0.4]), np.array([0.0]), np.array([1.0]))
    np.testing.assert_allclose([f[0] for f in fr], [0.7 * 0.1, 0.3 * 0.1, 0.7 * 0.9, 0.3 * 0.9])


def test_fronto_parallel_edges_are_covered_area_fractions():
    """Marker corners at (800.3, 700.6) and 500 px sides (50 mm at 400 mm, f = 4000 px): an
    edge pixel's irradiance is the covered fraction of black and white."""
    cam = _pinhole()
    s = R.RenderSettings(**FLAT)
    T = _fronto(cam, 800.3, 700.6)
    np.testing.assert_allclose(R.marker_corners_px(cam, T, 50.0),
                               [[800.3, 700.6], [1300.3, 700.6], [1300.3, 1200.6], [800.3, 1200.6]],
                               atol=1e-9)
    E = _patch(R.render_scene(cam, MS, {1: T}, s), cam)
    row, col = 1000, 1050
    # left edge at u = 800.3: pixel 800 spans [799.5, 800.5], 0.2 black
    assert E[row, 800] == pytest.approx(0.2 * B + 0.8 * W, abs=1e-6)
    assert E[row, 799] == pytest.approx(W, abs=1e-6) and E[row, 801] == pytest.approx(B, abs=1e-6)
    # right edge at 1300.3: pixel 1300 spans [1299.5, 1300.5], 0.8 black
    assert E[row, 1300] == pytest.approx(0.8 * B + 0.2 * W, abs=1e-6)
    # top edge at v = 700.6: pixel 701 spans [700.5, 701.5], 0.9 black; pixel 700 white
    assert E[701, col] == pytest.approx(0.9 * B + 0.1 * W, abs=1e-6)
    assert E[700, col] == pytest.approx(W, abs=1e-6)
    # bottom edge at 1200.6: pixel 1201 is 0.1 black, pixel 1200 all black
    assert E[1201, col] == pytest.approx(0.1 * B + 0.9 * W, abs=1e-6)
    assert E[1200, col] == pytest.approx(B, abs=1e-6)
    # a corner pixel (two edges): 0.2 x 0.9 black
    assert E[701, 800] == pytest.approx(0.18 * B + 0.82 * W, abs=1e-5)
    # cell boundaries between two black cells of the border change nothing (u = 1050.3)
    assert E[701, 1050] == pytest.approx(0.9 * B + 0.1 * W, abs=1e-5)
    # the quiet zone (one cell = 500/6 px) ends at 800.3 - 83.33 = 716.97: background beyond
    qz = 800.3 - 500 / 6
    f = qz - 716.5  # background part of pixel 717, which spans [716.5, 717.5]
    assert E[row, 717] == pytest.approx(f * G + (1 - f) * W, abs=1e-6)
    assert E[row, 715] == pytest.approx(G, abs=1e-6)


def test_total_black_area_matches_the_bit_pattern():
    """Fronto-parallel, no distortion: sum of (W - E) over the patch = black area (W - B) +
    background area (W - G), with the areas from the bit pattern and the plate size."""
    cam = _pinhole()
    s = R.RenderSettings(**FLAT)
    T = _fronto(cam, 810.37, 690.81)
    E = R.render_scene(cam, MS, {1: T}, s).patches[0][2].astype(float)
    cells = MS.bits(1)
    cell_px = 500.0 / cells.shape[0]
    plate_px = (cells.shape[0] + 2) * cell_px  # one quiet-zone cell on each side
    want = (cells == 0).sum() * cell_px**2 * (W - B) + (E.size - plate_px**2) * (W - G)
    assert np.sum(W - E) == pytest.approx(want, rel=1e-5)


def _brute_force(cam, T, tex, u0, v0, w, h, n=64, rng=None):
    """Reference irradiance of pixels [u0, u0+w) x [v0, v0+h): n x n stratified jittered
    samples per pixel, each undistorted exactly (cv2.undistortPoints), intersected with the
    marker plane as a ray (not a homography), looked up in the bit pattern."""
    rng = np.random.default_rng(rng)
    us = u0 - 0.5 + (np.arange(w * n) + rng.uniform(0, 1, w * n)) / n
    vs = v0 - 0.5 + (np.arange(h * n) + rng.uniform(0, 1, h * n)) / n
    U, V = np.meshgrid(us, vs)
    pts = np.stack([U.ravel(), V.ravel()], -1).reshape(-1, 1, 2)
    xn = cv2.undistortPoints(pts, cam.K, np.asarray(cam.dist), criteria=(
        cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15)).reshape(-1, 2)
    rays = np.column_stack([xn, np.ones(len(xn))])
    Rm, t = T[:3, :3], T[:3, 3]
    nrm = Rm[:, 2]
    lam = (nrm @ t) / (rays @ nrm)
    P = (rays * lam[:, None] - t) @ Rm  # marker-frame points
    cx = (P[:, 0] - tex.x0_mm) / tex.cell_mm
    cy = (tex.y0_mm - P[:, 1]) / tex.cell_mm
    ny, nx = tex.cells.shape
    inside = (cx >= 0) & (cx < nx) & (cy >= 0) & (cy < ny)
    val = np.full(len(cx), G)
    ix = np.clip(cx.astype(int), 0, nx - 1)
    iy = np.clip(cy.astype(int), 0, ny - 1)
    val[inside] = np.where(tex.cells[iy[inside], ix[inside]] == 1, W, B)
    return val.reshape(h, n, w, n).mean(axis=(1, 3))


@pytest.mark.parametrize("tilt_deg, where", [(35.0, "edge"), (50.0, "corner")])
def test_tilted_distorted_marker_matches_brute_force(tilt_deg, where):
    cam = R.scaled_camera(paper_camera(dist=(-0.08, 0.03, 0.001, -0.0005, 0.0)), 0.5)
    s = R.RenderSettings(**FLAT)
    T = se3.make_T(se3.rot_x(np.pi + np.radians(tilt_deg)) @ se3.rot_z(0.4), [60.0, -50.0, 420.0])
    tex = R.marker_texture(MS, 1)
    E = _patch(R.render_scene(cam, MS, {1: T}, s), cam)
    c = R.marker_corners_px(cam, T, 50.0)
    if where == "corner":
        u, v = np.round(c[1]).astype(int)  # around the top-right corner of the black square
    else:
        u, v = np.round((c[0] + c[1]) / 2).astype(int)
    u0, v0, n = u - 6, v - 6, 12
    ref = _brute_force(cam, T, tex, u0, v0, n, n, rng=1)
    got = E[v0:v0 + n, u0:u0 + n]
    assert np.nanmax(np.abs(got - ref)) < 4e-3
    assert np.mean(np.abs(got - ref)) < 2e-4  # the brute force's own error at n = 64
    assert np.ptp(got) > 0.5  # the window does contain an edge


def test_blur_keeps_the_edge_position():
    cam = _pinhole()
    T = _fronto(cam, 800.3, 700.6)
    row = 1000
    for psf, sigma in (("gaussian", 1.5), ("disc", 1.2)):
        E = _patch(R.render_scene(cam, MS, {1: T}, R.RenderSettings(**{**FLAT, "blur_sigma_px": sigma,
                                                                          "psf": psf})), cam)
        prof = E[row, 780:830].astype(float)
        mid = (W + B) / 2
        i = int(np.flatnonzero(prof < mid)[0])
        u_cross = 780 + i - 1 + (prof[i - 1] - mid) / (prof[i - 1] - prof[i])
        assert u_cross == pytest.approx(800.3, abs=0.02)
        # symmetric PSF: the edge spread function is odd about the edge
        assert prof[:5].mean() == pytest.approx(W, abs=1e-4)
        assert np.sum(prof - B) == pytest.approx((800.3 - 779.5) * (W - B), abs=2e-3)


def test_noise_statistics_and_independence():
    cam = _pinhole(600)
    s = R.RenderSettings(**FLAT, full_well_e=10000.0, read_noise_e=10.0)
    T = se3.make_T(se3.rot_x(np.pi), [1e5, 0.0, 400.0])  # outside the image: background only
    frames = [R.render_frame(cam, MS, {1: T}, np.random.default_rng(i), s).astype(float)
              for i in range(2)]
    bg = frames[0][:200, :200]
    e = G * 10000.0
    sigma_dn = 255.0 / 10000.0 * np.sqrt(e + 100.0)
    assert bg.mean() == pytest.approx(G * 255, abs=0.05)
    assert bg.var() == pytest.approx(sigma_dn**2 + 1 / 12, rel=0.05)  # + quantisation
    d0 = frames[0] - frames[0].mean()
    d1 = frames[1] - frames[1].mean()
    assert abs(np.mean(d0 * d1)) / np.sqrt(np.mean(d0**2) * np.mean(d1**2)) < 0.01
    again = R.render_frame(cam, MS, {1: T}, np.random.default_rng(0), s)
    np.testing.assert_array_equal(again, frames[0])
    clean = R.render_frame(cam, MS, {1: T}, None, s)
    assert np.all(clean == round(G * 255))


def test_dark_frame_is_clipped_not_folded():
    cam = _pinhole(300)
    s = R.RenderSettings(**{**FLAT, "background_level": 0.0}, read_noise_e=200.0)
    T = se3.make_T(se3.rot_x(np.pi), [1e5, 0.0, 400.0])
    img = R.render_frame(cam, MS, {1: T}, np.random.default_rng(2), s)
    sigma = 200.0 * 255 / 12000
    from scipy.stats import norm

    assert np.mean(img == 0) == pytest.approx(norm.cdf(0.5 / sigma), abs=0.01)  # not |x|


def test_sixteen_bits_and_vignetting():
    cam = _pinhole(400)
    s16 = R.RenderSettings(**{**FLAT, "vignetting": 0.3}, bit_depth=16, noise=False)
    T = se3.make_T(se3.rot_x(np.pi), [1e5, 0.0, 400.0])  # outside the image
    img = R.render_frame(cam, MS, {1: T}, None, s16)
    assert img.dtype == np.uint16
    assert img[200, 200] == pytest.approx(G * 65535, abs=200)
    assert img[0, 0] / img[200, 200] == pytest.approx(0.7, abs=0.002)


def test_scaled_camera_keeps_the_view():
    cam = paper_camera()
    small = R.scaled_camera(cam, 0.125)
    assert (small.width, small.fx) == (640, pytest.approx(798.0))
    P = np.array([[30.0, -40.0, 500.0]])
    np.testing.assert_allclose((small.project(P) + 0.5) * 8, cam.project(P) + 0.5, atol=1e-9)
    with pytest.raises(InputError):
        R.scaled_camera(cam, 0.001)


def test_settings_validation_and_roundtrip():
    s = R.RenderSettings(blur_sigma_px=0.7, bit_depth=16)
    assert R.RenderSettings.from_dict(s.to_dict()) == s
    for bad in ({"bit_depth": 12}, {"blur_sigma_px": -1}, {"psf": "box"}, {"white_level": 2}):
        with pytest.raises(InputError):
            R.RenderSettings(**bad)
    with pytest.raises(InputError, match="unknown"):
        R.RenderSettings.from_dict({"blurr": 1})


def test_render_roi_and_detection_of_every_family():
    cam = R.scaled_camera(paper_camera(), 0.5)
    T = se3.make_T(se3.rot_x(np.radians(205)) @ se3.rot_y(0.3), [20.0, -30.0, 400.0])
    for fam in ("aruco", "apriltag", "charuco"):
        ms = marker_set(fam)
        img, (u0, v0) = R.render_roi(cam, ms, {1: T}, np.random.default_rng(0), R.RenderSettings())
        assert img.dtype == np.uint8 and u0 > 0 and v0 > 0
        corners, ids, _ = cv2.aruco.ArucoDetector(ms.cv_dictionary()).detectMarkers(img)
        assert ids is not None
        if fam == "charuco":
            board = ms.charuco_board(ms.by_id(1))
            assert set(ids.ravel()) == set(board.getIds().ravel())
            cc, ci, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(img)
            true = R.charuco_corners_px(cam, ms, ms.by_id(1), T) - [u0, v0]
            assert len(ci) == 9
            assert np.abs(cc.reshape(-1, 2) - true[ci.ravel()]).max() < 0.15
        else:
            assert list(ids.ravel()) == [1]
            true = R.marker_corners_px(cam, T, 50.0) - [u0, v0]
            assert np.abs(corners[0].reshape(4, 2) - true).max() < 2.0
    with pytest.raises(InputError, match="no marker"):
        R.render_roi(cam, MS, {1: se3.make_T(np.eye(3), [0, 0, 400.0])}, None)  # back side


def test_jitter_moves_the_marker_by_its_sigma():
    s = R.RenderSettings(jitter_pos_mm=0.01, jitter_rot_rad=2e-5)
    T = se3.make_T(se3.rot_x(np.pi), [0.0, 0.0, 400.0])
    rng = np.random.default_rng(3)
    d = np.array([R.jitter_pose(T, rng, s)[:3, 3] - T[:3, 3] for _ in range(2000)])
    assert np.std(d, axis=0) == pytest.approx([0.01] * 3, rel=0.08)
    np.testing.assert_array_equal(R.jitter_pose(T, rng, R.RenderSettings()), T)


def test_png_roundtrip(tmp_path):
    img = (np.random.default_rng(0).integers(0, 255, (64, 80))).astype(np.uint8)
    for level in (0, 1):
        p = R.write_png(tmp_path / f"a{level}.png", img, R.RenderSettings(png_compression=level))
        np.testing.assert_array_equal(cv2.imread(str(p), cv2.IMREAD_UNCHANGED), img)
    np.testing.assert_array_equal(cv2.imdecode(np.frombuffer(R.encode_png(img), np.uint8), -1), img)


@pytest.mark.fullres
def test_full_resolution_frame():
    """One 5120 x 5120 frame of the paper's camera: both markers found by a plain detector
    on a 4x reduced copy, at the ground-truth corners."""
    cam = paper_camera()
    T1 = se3.make_T(se3.rot_x(np.radians(210)) @ se3.rot_y(0.2), [60.0, -40.0, 420.0])
    T2 = se3.make_T(se3.rot_x(np.radians(180)), [-200.0, 150.0, 610.0])
    img = R.render_frame(cam, MS, {1: T1, 2: T2}, np.random.default_rng(5), R.RenderSettings())
    assert img.shape == (5120, 5120) and img.dtype == np.uint8
    small = cv2.resize(img, None, fx=0.25, fy=0.25, interpolation=cv2.INTER_AREA)
    corners, ids, _ = cv2.aruco.ArucoDetector(MS.cv_dictionary()).detectMarkers(small)
    found = {int(i): c.reshape(4, 2) for i, c in zip(ids.ravel(), corners)}
    assert set(found) == {1, 2}
    for mid, T in ((1, T1), (2, T2)):
        true = R.marker_corners_px(cam, T, 50.0)
        assert np.abs((found[mid] + 0.5) * 4 - 0.5 - true).max() < 6.0
