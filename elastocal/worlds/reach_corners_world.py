"""Board views that reach the image corners (issue 19.5's independent ChArUco renders).

The issue's 20 frames at 5120 x 5120 bring the boards' inner corners within 52-126 px of
the four image corners. :func:`reach_corner_poses` plans such a set for any board and
camera: 8 *corner frames* (each image corner twice), each with an inner corner aimed at
:data:`REACH_PX` (x the camera's scale) from the image corner, the board running past it,
then the default plan's other frames (synthetic_images/board_render.py, our independent
renderer, whose poses and truth these frames use). The aimed corner is the outermost one
whose inward diagonal square holds a marker, so one marker beside it is in view; its other
marker, across the corner, is cut by the image border (what a detector that needs both
markers cannot use: vision/intrinsics.py ``CHARUCO_MIN_MARKERS``).

Used by benchmarks/bench_intrinsics.py ``--reach-corners`` and
tests/vision/test_intrinsics_reach_corners.py.
"""

from __future__ import annotations

import numpy as np

from synthetic_images import board_render as br

__all__ = ["REACH_PX", "IMAGE_CORNERS", "reach_corner_id", "reach_corner_poses"]

#: distance (px on the 5120-px sensor) of the aimed inner corner from its image corner
REACH_PX = (50.0, 130.0)
#: image corners (fractions u, v) in the order the corner frames visit them
IMAGE_CORNERS = br._IMAGE_CORNERS
N_CORNER_FRAMES = 8


def reach_corner_id(board, corner: tuple) -> tuple[int, np.ndarray]:
    """The inner corner (id, board-frame position (3,) mm) to aim at the image corner
    ``corner`` (fractions (0|1, 0|1); board x along u, y along v): the outermost one whose
    inward diagonal square holds a marker (ChArUco)."""
    nx, ny = board.squares_x, board.squares_y
    ends = (1 if corner[0] == 0 else nx - 1, 1 if corner[1] == 0 else ny - 1)
    step = (1 if corner[0] == 0 else -1, 1 if corner[1] == 0 else -1)
    best = None
    for di in (0, 1):
        for dj in (0, 1):
            i, j = ends[0] + step[0] * di, ends[1] + step[1] * dj
            c, r = (i if step[0] > 0 else i - 1), (j if step[1] > 0 else j - 1)
            if (r + c) % 2 == 1 and (best is None or di + dj < best[0]):
                best = (di + dj, (i - 1) + (j - 1) * (nx - 1))
    k = best[1]
    return k, board.corners_mm()[k]


def reach_corner_poses(camera, board, n_frames: int, rng) -> list[np.ndarray]:
    """Board poses ``T_c_b`` (4x4, mm): ``min(n_frames, 8)`` corner frames (the aimed inner
    corner ``REACH_PX`` x scale from its image corner, equal insets along u and v; the board
    centre 300-600 mm away, tilts up to 30 deg, roll up to 10 deg), then the default plan's
    frames 8, 9, ... (:func:`synthetic_images.board_render.board_poses`, 250-600 mm)."""
    rng = np.random.default_rng(rng)
    lo, hi = np.array(REACH_PX) * camera.width / 5120 / np.sqrt(2)
    ctr = np.array([board.squares_x, board.squares_y, 0.0]) * board.square_mm / 2
    ctr[:2] -= br._origin_shift(board)
    poses = []
    for k in range(min(n_frames, N_CORNER_FRAMES)):
        corner = IMAGE_CORNERS[k % 4]
        inward = np.array([1.0 if corner[0] == 0 else -1.0, 1.0 if corner[1] == 0 else -1.0])
        q = np.array(corner) * [camera.width - 1, camera.height - 1] + rng.uniform(lo, hi, 2) * inward
        a = np.radians(rng.uniform([-10, -30, -30], [10, 30, 30]))
        R = br._rot(2, a[0]) @ br._rot(1, a[1]) @ br._rot(0, a[2])
        P = reach_corner_id(board, corner)[1]
        poses.append(br._aimed_pose(camera, R, P, q, rng.uniform(300.0, 600.0), ctr))
    if n_frames > N_CORNER_FRAMES:
        poses += br.board_poses(camera, board, n_frames, (250.0, 600.0), rng)[N_CORNER_FRAMES:]
    return poses
