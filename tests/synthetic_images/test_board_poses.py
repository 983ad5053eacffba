"""The calibration set's pose plan (synthetic_images/board_render.py ``board_poses``): the
image corners are covered by corners that a detector can find."""

import numpy as np
import pytest

from synthetic_images import board_render as br
from vision.board import Board
from vision.camera import Camera
from vision.intrinsics import detect_board

BOARD = Board.from_dict({"type": "charuco", "squares_x": 14, "squares_y": 10, "square_mm": 28.0,
                         "marker_mm": 20.0, "dictionary": "DICT_5X5_100"})
SMALL = Camera(1280, 1024, 1596.0, 1598.0, 641.3, 509.2, (-0.08, 0.05, 0.0003, -0.0002, 0.0))
PAPER = Camera(5120, 5120, 6384.0, 6386.0, 2562.7, 2554.9, (-0.075, 0.045, 0.0002, -0.00015, 0.0))


def _image_corners(cam):
    return np.array([[0, 0], [cam.width - 1, 0], [0, cam.height - 1],
                     [cam.width - 1, cam.height - 1]], float)


def _identifiable_corners_px(cam, T):
    """Pixels (k, 2) of the inner corners whose two neighbouring markers are wholly in the
    image (what a ChArUco detector needs to name a corner), by this test's own board
    geometry: marker squares of side marker_mm centred in the white squares."""
    s, m = BOARD.square_mm, (BOARD.square_mm - BOARD.marker_mm) / 2
    out = []
    for j in range(1, BOARD.squares_y):
        for i in range(1, BOARD.squares_x):
            pts = [(c * s + dx, r * s + dy, 0.0) for r in (j - 1, j) for c in (i - 1, i)
                   if (r + c) % 2 == 1 for dx in (m, s - m) for dy in (m, s - m)]
            uv = br.project_points(cam, np.array(pts) @ T[:3, :3].T + T[:3, 3])
            if np.all((uv > 0) & (uv < [cam.width - 1, cam.height - 1])):
                out.append(br.project_points(cam, T[:3, :3] @ [i * s, j * s, 0.0] + T[:3, 3])[0])
    return np.array(out).reshape(-1, 2)


def _worst_corner_gap_px(cam, poses, corners_of):
    """Max over the four image corners of the distance to the nearest corner in any frame."""
    uv = np.vstack([corners_of(cam, T) for T in poses])
    return max(np.linalg.norm(uv - c, axis=1).min() for c in _image_corners(cam))


@pytest.mark.parametrize("cam,limit_px", [(SMALL, 150.0), (PAPER, 560.0)])
def test_every_image_corner_has_an_identifiable_corner_near_it(cam, limit_px):
    """Over 5 seeds of 20 frames, every image corner has an identifiable board corner
    within ``limit_px``. Measured over 20 seeds: at most 141 px (1280 px camera) and 536 px
    (5120 px) with the corner frames; the plan without them (board centre aimed 15 % inside
    the image corners) left 156-209 px and 576-940 px, every seed above these limits."""
    for seed in range(5):
        poses = br.board_poses(cam, BOARD, 20, (250.0, 600.0), np.random.default_rng(seed))
        assert _worst_corner_gap_px(cam, poses, _identifiable_corners_px) < limit_px, seed


def test_poses_keep_the_depth_range_and_the_view():
    """Board centres at 250-600 mm, at least 30 % of the inner corners in view."""
    for seed in range(3):
        for T in br.board_poses(PAPER, BOARD, 20, (250.0, 600.0), np.random.default_rng(seed)):
            centre = T[:3, :3] @ [196.0, 140.0, 0.0] + T[:3, 3]
            assert 250.0 <= centre[2] <= 600.0
            assert br._visible_corners(PAPER, BOARD, T, 8.0).mean() >= 0.3


def test_corner_frames_are_detected_into_the_image_corners():
    """Rendered corner frames: OpenCV's CharucoDetector finds corners within 150 px of every
    image corner (the identifiable-corner geometry above is what detection delivers)."""
    poses = br.board_poses(SMALL, BOARD, 20, (250.0, 600.0), np.random.default_rng(0))[:8]
    rng = np.random.default_rng(1)
    found = []
    for T in poses:
        ids, uv = detect_board(br.render_board_image(SMALL, BOARD, T, rng, blur_sigma_px=0.8), BOARD)
        found.append(uv)
    uv = np.vstack(found)
    gaps = [np.linalg.norm(uv - c, axis=1).min() for c in _image_corners(SMALL)]
    assert max(gaps) < 150.0, gaps
