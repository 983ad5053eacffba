"""The independent board renderer and the unbiased X-corner fit (vision/xcorner.py)."""

import cv2
import numpy as np
import pytest

from synthetic_images import board_render as br
from synthetic_images import lens
from vision.board import Board
from vision.camera import Camera
from vision.intrinsics import local_board_maps, refine_subpix
from vision.xcorner import fit_xcorners

CAM = Camera(1280, 1024, 1596.0, 1596.0, 641.3, 509.2, (-0.08, 0.05, 0.0003, -0.0002, 0.01))
BOARD = Board.from_dict({"type": "charuco", "squares_x": 14, "squares_y": 10, "square_mm": 28,
                         "marker_mm": 20, "dictionary": "DICT_5X5_100"})


def _pose(tilt_x_deg, tilt_y_deg, roll_deg, z_mm):
    T = np.eye(4)
    T[:3, :3] = (br._rot(2, np.radians(roll_deg)) @ br._rot(1, np.radians(tilt_y_deg))
                 @ br._rot(0, np.radians(tilt_x_deg)))
    T[:3, 3] = [0.0, 0.0, z_mm] - T[:3, :3] @ [196.0, 140.0, 0.0]
    return T


def test_lens_model_matches_opencv_and_inverts():
    """The renderer's own distortion equals cv2.projectPoints (independent code), and its
    Newton inversion returns the ideal coordinates."""
    dist = (-0.08, 0.05, 0.0003, -0.0002, 0.01, 0.002, -0.001, 0.003, 1e-4, -2e-4, 3e-4, 1e-4)
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.5, 0.5, (200, 2))
    xd, yd = br.distort(xy[:, 0], xy[:, 1], dist)
    uv, _ = cv2.projectPoints(np.c_[xy, np.ones(200)], np.zeros(3), np.zeros(3), np.eye(3),
                              np.asarray(dist))
    assert np.abs(uv.reshape(-1, 2) - np.c_[xd, yd]).max() < 1e-12
    x, y = br.undistort(xd, yd, dist)
    assert np.abs(np.c_[x, y] - xy).max() < 1e-13


def test_edge_pixels_have_exact_area_coverage():
    """Partly covered pixels against brute force (400 x 400 exact rays per pixel)."""
    T = _pose(35, -20, 10, 400)
    tex = br.board_texture_cached(BOARD)
    levels = np.array([0.0, 1.0, 0.5])
    x, y = lens.ray_map(lens.camera_key(CAM))
    X, Y = br._plane_coordinates(x[300:341], y[300:341], T, 0.0)
    E = br._pixel_values(tex, X, Y, levels)
    s = (np.arange(400) + 0.5) / 400 - 0.5
    errs = []
    for r, c in [(r, c) for r in range(300, 340, 4) for c in range(200, 1000, 11)]:
        if 0.02 < E[r - 300, c] < 0.98 and abs(E[r - 300, c] - 0.5) > 0.02:
            uu, vv = np.meshgrid(c + s, r + s)
            xu, yu = br.undistort((uu - CAM.cx) / CAM.fx, (vv - CAM.cy) / CAM.fy, CAM.dist)
            XX, YY = br._plane_coordinates(xu, yu, T, 0.0)
            errs.append(E[r - 300, c] - levels[tex.value(XX, YY)].mean())
    errs = np.abs(errs)
    assert len(errs) > 10
    # one-boundary pixels (closed form) as exact as the brute force (~1/800, measured 1e-4);
    # the rare pixels holding a cell corner use 89 lattice samples (measured up to 0.031)
    assert np.quantile(errs, 0.9) < 5e-4 and errs.max() < 0.04


@pytest.mark.parametrize("pose,sigma", [((0, 0, 10, 400), 0.6), ((35, -20, 10, 450), 0.8),
                                        ((-25, 30, -15, 300), 1.2)])
def test_xcorner_fit_is_unbiased_where_cornersubpix_is_not(pose, sigma):
    """Noise-free 16-bit renders (distortion, vignetting, tilts up to 35 deg): the X-corner
    fit is within 0.003 px of the true corners (measured: RMS 2-5e-4 px, max ~1.5e-3 px);
    cv2.cornerSubPix on the same corners is off by 0.01-0.04 px RMS, at least 5x more."""
    T = _pose(*pose)
    settings = br.BoardRenderSettings(noise=False, bit_depth=16)
    img = br.render_board_image(CAM, BOARD, T, np.random.default_rng(1), settings, sigma)
    ids, truth = br.true_corners(CAM, BOARD, T)
    start = truth + np.random.default_rng(2).normal(0, 0.3, truth.shape)
    A = local_board_maps(BOARD.corners_mm()[ids, :2], truth)
    fit = fit_xcorners(img, start, A, BOARD.quiet_mm)
    assert fit.ok.mean() > 0.9
    err = np.linalg.norm(fit.uv - truth, axis=1)[fit.ok]
    assert err.max() < 3e-3 and np.sqrt((err ** 2).mean()) < 1e-3
    sp = refine_subpix(img, start, A, BOARD)
    err_sp = np.linalg.norm(sp - truth, axis=1)[fit.ok]
    assert np.sqrt((err_sp ** 2).mean()) > 5 * np.sqrt((err ** 2).mean())


def test_blur_after_area_sampling_biases_corners():
    """Why corner patches are supersampled before the blur: without it the fit moves by
    ~0.01 px (a renderer artefact, not a property of the optics)."""
    T = _pose(20, 0, 10, 400)
    ids, truth = br.true_corners(CAM, BOARD, T)
    A = local_board_maps(BOARD.corners_mm()[ids, :2], truth)
    rms = {}
    for k in (1, 4):
        settings = br.BoardRenderSettings(noise=False, bit_depth=16, corner_supersampling=k)
        img = br.render_board_image(CAM, BOARD, T, np.random.default_rng(1), settings, 0.7)
        fit = fit_xcorners(img, truth, A, BOARD.quiet_mm)
        rms[k] = np.sqrt((np.linalg.norm(fit.uv - truth, axis=1)[fit.ok] ** 2).mean())
    assert rms[1] > 0.004 and rms[4] < 1e-3


def test_chessboard_detection_and_fit():
    """A plain chessboard (whole board in view): findChessboardCornersSB + the X-corner fit
    give every inner corner within 0.03 px of the truth on an 8-bit noisy render (measured
    ~0.01 px RMS); ids follow the board's row-by-row order."""
    from vision.intrinsics import frame_corners

    board = Board.from_dict({"type": "chessboard", "inner_corners_x": 9, "inner_corners_y": 6,
                             "square_mm": 25.0})
    T = np.eye(4)
    T[:3, :3] = br._rot(0, np.radians(20)) @ br._rot(2, np.radians(5))
    T[:3, 3] = [0.0, 0.0, 450.0] - T[:3, :3] @ [100.0, 62.5, 0.0]
    img = br.render_board_image(CAM, board, T, np.random.default_rng(3), blur_sigma_px=0.9)
    fc = frame_corners("c", img.astype(np.float32), board)
    ids, truth = br.true_corners(CAM, board, T)
    assert fc is not None and len(fc.ids) == board.n_corners == len(ids)
    t = dict(zip(ids, truth))
    err = np.linalg.norm(fc.uv - np.array([t[i] for i in fc.ids]), axis=1)
    if np.median(err) > 1.0:  # the 180-degree-symmetric board may be numbered from the far end
        err = np.linalg.norm(fc.uv - np.array([t[board.n_corners - 1 - i] for i in fc.ids]), axis=1)
    assert err.max() < 0.03


def test_interpolated_rays_against_newton():
    """Rays without the full-frame ray map: the whole-frame pass interpolates an exact 4-px
    lattice (measured 2.4e-4 px off at worst on this camera, float32 2.9e-4: detection
    only); corner patches take Newton at their pixel corners and interpolate the 4x grid
    between them (measured 1.1e-5 px, here near all four image corners and the centre)."""
    u, v = np.arange(CAM.width + 1) - 0.5, np.arange(CAM.height + 1) - 0.5
    xe, ye = br.undistort(*np.meshgrid((u - CAM.cx) / CAM.fx, (v - CAM.cy) / CAM.fy), CAM.dist)
    x, y = br._lattice_rays(CAM, u, v)
    assert max(np.abs(x - xe).max() * CAM.fx, np.abs(y - ye).max() * CAM.fy) < 5e-4
    worst = 0.0
    for u0, v0 in [(0, 0), (1240, 980), (600, 500), (-7, 1000), (1250, -5)]:
        xs, ys = br._subdivided_rays(CAM, u0, v0, 40, 40, 4)
        uu, vv = u0 - 0.5 + np.arange(161) / 4, v0 - 0.5 + np.arange(161) / 4
        xe, ye = br.undistort(*np.meshgrid((uu - CAM.cx) / CAM.fx, (vv - CAM.cy) / CAM.fy),
                              CAM.dist)
        worst = max(worst, np.abs(xs - xe).max() * CAM.fx, np.abs(ys - ye).max() * CAM.fy)
    assert worst < 2.5e-5  # 2x the measured 1.1e-5 px


def test_whole_frame_blocks_match_per_pixel_area_sampling():
    """The whole-frame pass (8 x 8 blocks, uniform ones filled at once) against area
    sampling of every pixel from exact rays: 99.99 % of pixels within 1e-3 of full scale
    (measured 2.6e-4, the lattice's 3e-4 px); the rest are pixels holding a cell corner,
    where one of the 89 lattice samples may flip (1/89 = 0.011; measured 58 of 1.3 M
    pixels above 1e-3, at most 0.0083)."""
    T = np.eye(4)
    T[:3, :3] = br._rot(2, 0.2) @ br._rot(1, 0.5) @ br._rot(0, -0.3)
    T[:3, 3] = [0.0, 0.0, 400.0] - T[:3, :3] @ [196.0, 140.0, 0.0]
    s = br.BoardRenderSettings(vignetting=0.0)
    E = br._irradiance(CAM, BOARD, T, s)
    u, v = np.arange(CAM.width + 1) - 0.5, np.arange(CAM.height + 1) - 0.5
    x, y = br.undistort(*np.meshgrid((u - CAM.cx) / CAM.fx, (v - CAM.cy) / CAM.fy), CAM.dist)
    X, Y = br._plane_coordinates(x, y, T, 0.0)
    d = np.abs(E - br._pixel_values(br.board_texture_cached(BOARD), X, Y, br._levels(s)))
    assert np.quantile(d, 0.9999) < 1e-3
    assert (d > 1e-3).mean() < 1e-4 and d.max() < 0.025
