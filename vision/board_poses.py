"""Board poses from a folder of images with a calibrated camera: one pose per image (pose id
= file stem) with its covariance, for the everyday hand-eye (``elastocal handeye --setup
eye-in-hand --camera-images``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from calib.utils.errors import InputError
from vision.board import Board
from vision.camera import Camera
from vision.intrinsics import frame_corners, list_images, read_grey
from vision.pose import ideal_corners, solve_planar


def board_poses_from_images(folder, camera_file, board_file, floor_px: float):
    """``(ids, T_cam_board (n, 4, 4) mm, cov (n, 6, 6), missed)`` of the board in every image
    of ``folder``: vision's corner detection and X-corner fit, the planar pose (IPPE +
    Gauss-Newton) in ideal pixels, its covariance ``s^2 (J^T J)^-1`` from the frame's own
    corner residual ``s`` (px, at least ``floor_px``). ``missed``: the images without the
    board (left out). Raises InputError when the images do not match the camera or no image
    shows the board."""
    camera, board = Camera.load(camera_file), Board.load(board_file)
    ids, T, cov, missed = [], [], [], []
    for path in list_images(folder):
        img = read_grey(path)
        if img.shape != (camera.height, camera.width):
            raise InputError(f"image is {img.shape[1]} x {img.shape[0]} px, the camera "
                             f"{camera.width} x {camera.height}", path=path)
        fc = frame_corners(path.stem, img, board)
        if fc is None:
            missed.append(Path(path).name)
            continue
        X = board.corners_mm()[fc.ids]
        sol = solve_planar(camera, X, ideal_corners(camera, fc.uv)).best
        s2 = max(float(sol.residuals_px @ sol.residuals_px) / max(2 * len(X) - 6, 1),
                 floor_px ** 2)
        ids.append(Path(path).stem)
        T.append(sol.T_c_m)
        cov.append(s2 * np.linalg.inv(sol.J.T @ sol.J))
    if not ids:
        raise InputError("no board found in any image", path=folder)
    return ids, np.array(T), np.array(cov), missed
