"""The intrinsics' uncertainty carries the lens's misfit to the model (vision/misfit.py).

Corners are the renderer's exact ones (synthetic_images: its own lens, with or without
the trefoil that no OpenCV model holds) plus Gaussian noise: no images, so the test is
fast and isolates the uncertainty from the corner refinement."""

import numpy as np
import pytest

from synthetic_images import board_render as br
from synthetic_images.lens import LensField, undistort_pixels, with_lens_field
from vision.board import Board
from vision.camera import Camera
from vision.intrinsics import FrameCorners, calibrate_from_corners

PLAIN = Camera(1280, 1024, 1596.0, 1598.0, 641.3, 509.2, (-0.08, 0.05, 0.0003, -0.0002, 0.0))
# trefoil: 0.04 px at the image corner (r ~ 0.5), 4x the corner noise: the lab world's ratio
TREFOIL = with_lens_field(PLAIN, LensField((4e-5, 1e-4)))
BOARD = Board.from_dict({"type": "charuco", "squares_x": 14, "squares_y": 10, "square_mm": 28.0,
                         "marker_mm": 20.0, "dictionary": "DICT_5X5_100"})
NOISE_PX = 0.01
# two calibrations with the misfit fit, ~8 s each at load 4
pytestmark = pytest.mark.slow


def _frames(true, seed=3, n=20):
    rng = np.random.default_rng(seed)
    out = []
    for i, T in enumerate(br.board_poses(true, BOARD, n, rng=rng)):
        ids, uv = br.true_corners(true, BOARD, T)
        uv = uv + rng.normal(0, NOISE_PX, uv.shape)
        out.append(FrameCorners(f"{i:03d}", ids, uv, uv, len(ids)))
    return out


def _z(res, true):
    truth = dict(zip(res.bundle.names, [true.fx, true.fy, true.cx, true.cy, *true.dist]))
    err = np.array([p - truth[k] for k, p in zip(res.bundle.names, res.bundle.params)])
    return (np.abs(err) / np.sqrt(np.diag(res.bundle.cov)),
            np.abs(err) / np.array([res.std[k] for k in res.bundle.names]))


def _projection_error(res, true):
    u, v, _ = res.uncertainty
    U, V = np.meshgrid(u, v)
    x, y = undistort_pixels(true, U, V)
    uv = res.camera.project(np.stack([x, y, np.ones_like(x)], -1))
    return np.linalg.norm(uv - np.stack([U, V], -1), axis=-1)


@pytest.fixture(scope="module")
def trefoil_result():
    return calibrate_from_corners(_frames(TREFOIL), BOARD, (1280, 1024), "brown")


def test_misfit_found_and_carried_in_the_sigmas(trefoil_result):
    """With the trefoil the noise-only sigmas are wrong (the premise: some parameter beyond
    3 of them; measured 6.9, 9.2, 7.5 on seeds 3-5) and the reported ones hold every error
    within 3 (measured at most 1.2, 1.7, 1.5)."""
    res = trefoil_result
    z_noise, z = _z(res, TREFOIL)
    assert res.misfit.significant and res.misfit.p_value < 1e-6
    assert z_noise.max() > 3, z_noise
    assert z.max() < 3, dict(zip(res.bundle.names, z))
    assert any("departs from the brown model" in n for n in res.notes)


def test_projection_map_covers_the_misfit(trefoil_result):
    """The projection error against the true lens is within 2 map sigmas at every grid
    pixel (measured at most 0.97; 6.7 with the noise-only map; 1.1 and 1.3 on seeds 4, 5),
    and the map is not vacuous: at most 4x the largest error (measured 1.1x)."""
    res = trefoil_result
    d = _projection_error(res, TREFOIL)
    s = res.uncertainty[2]
    assert (d / res.noise_uncertainty[2]).max() > 3  # the premise
    assert (d / s).max() < 2, float((d / s).max())
    assert s.max() < 4 * d.max()
    j = res.to_dict()
    m = np.array(j["projection_uncertainty_map"]["sigma_px"])
    assert m.shape == (33, 33) and np.allclose(m, s, atol=1e-5)
    assert j["projection_uncertainty"]["includes_misfit"] and j["model_misfit"]["significant"]


def test_no_misfit_no_change():
    """A lens inside the model: no misfit declared (p >= 1e-3; a false alarm costs 1 in
    1000; measured p 0.21 here), sigmas and map are the bundle's own, errors within 3 of them
    (measured 1.65 and 1.1)."""
    res = calibrate_from_corners(_frames(PLAIN, seed=4), BOARD, (1280, 1024), "brown")
    assert not res.misfit.significant and res.misfit.p_value >= 1e-3
    assert np.allclose([res.std[k] for k in res.bundle.names], np.sqrt(np.diag(res.bundle.cov)))
    assert np.array_equal(res.uncertainty[2], res.noise_uncertainty[2])
    _, z = _z(res, PLAIN)
    assert z.max() < 3
    assert (_projection_error(res, PLAIN) / res.uncertainty[2]).max() < 3
