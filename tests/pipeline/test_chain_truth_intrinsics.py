"""The intrinsics figure of the validation (pipeline/chain_truth.py) against cameras whose
difference is known: a principal point moved by 0.5 px is, but for the ray's x^2 term, a
turn of the camera frame by 0.5 px / fx, which the rotation-free difference takes out."""

import numpy as np
import pytest

from pipeline.chain_truth import projection_difference_px, projection_difference_rotation_free
from vision.camera import Camera

TRUE = Camera(width=5120, height=5120, fx=6400.0, fy=6400.0, cx=2560.0, cy=2560.0,
              dist=(-0.05, 0.02, 0.0, 0.0, 0.0))


def _moved(du_px: float) -> Camera:
    return Camera(width=TRUE.width, height=TRUE.height, fx=TRUE.fx, fy=TRUE.fy,
                  cx=TRUE.cx + du_px, cy=TRUE.cy, dist=TRUE.dist)


def test_the_same_camera_differs_by_nothing():
    assert projection_difference_px(TRUE, TRUE) < 1e-9
    d, w = projection_difference_rotation_free(TRUE, TRUE)
    assert d < 1e-9 and w < 1e-12


def test_a_moved_principal_point_is_mostly_a_turn_of_the_frame():
    est = _moved(0.5)
    raw = projection_difference_px(est, TRUE)
    d, w = projection_difference_rotation_free(est, TRUE)
    assert raw == pytest.approx(0.5, abs=0.01)  # the shift, everywhere
    # the turn is the shift over the focal length (78 urad) to 10 %
    assert w == pytest.approx(0.5 / TRUE.fx, rel=0.10)
    # what is left is the x^2 term of the turned ray (0.5 px x 0.16 at the image edge,
    # spread by the fit): measured 0.080 px (the turn 74 urad); 0.125 is the limit
    assert d < 0.25 * raw
    assert np.isfinite(d)
