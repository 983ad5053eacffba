"""The everyday hand-eye's camera poses as pose rows in a measuring frame (docs/handeye.md).

With the robot side given as joints (and a robot description), each camera pose is a pose
of a frame on the robot's hand in a frame that is fixed relative to the base: a *measuring
frame* row of a point table (docs/points.md, "Pose rows in a measuring frame"). ``calibrate``
then estimates the robot's kinematic errors together with both unknown frames (6D each):

- eye-in-hand: the tool frame is the camera (on the tip link), the measuring frame the
  board; the row is the camera's pose in the board frame;
- eye-to-hand: the tool frame is the board (on the tip link), the measuring frame the
  camera; the row is the board's pose in the camera frame.

Each row gets isotropic 1-sigmas from its camera covariance (the body-twist covariance of
``T_cam_board``, ``T exp([v, w])``, :mod:`handeye.everyday_io`), propagated to the row's own
position: the camera in the board frame, ``exp(-[v, w]) T_board_cam``, moves by
``-v + [p]x w`` (``p`` the camera's position in the board frame), so a rotation error of the
board pose puts its lever (the viewing distance) on the row.
"""

from __future__ import annotations

import numpy as np

from calib.tables.posetable import PoseTable
from calib.utils import se3
from handeye.everyday import SETUPS as EVERYDAY_SETUPS

SETUPS = tuple(EVERYDAY_SETUPS)


def row_sigmas(setup: str, T_cam_board: np.ndarray, cov_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Isotropic 1-sigmas (mm (n,), rad (n,)) of the measuring-frame rows of ``setup``:
    the RMS over the axes of the row's position and rotation covariance (``T_cam_board``
    (n, 4, 4) mm, ``cov_camera`` (n, 6, 6) its body-twist covariance ``[v mm, w rad]``)."""
    cov = np.asarray(cov_camera, dtype=float)
    S_rot = cov[:, 3:, 3:]
    if setup == "eye-to-hand":  # T_cam_board itself: a rotation does not change the trace
        S_pos = cov[:, :3, :3]
    else:  # the camera in the board frame: the board pose's rotation error has a lever
        p = se3.inv(np.asarray(T_cam_board, dtype=float))[:, :3, 3]
        M = np.concatenate([-np.broadcast_to(np.eye(3), (len(cov), 3, 3)), se3.hat(p)], axis=2)
        S_pos = M @ cov @ np.swapaxes(M, 1, 2)
    trace = np.einsum("nii->n", S_pos), np.einsum("nii->n", S_rot)
    return np.sqrt(trace[0] / 3.0), np.sqrt(trace[1] / 3.0)


def measuring_frame_rows(setup: str, ids, q_rad, T_cam_board, cov_camera,
                         source: str = "handeye") -> PoseTable:
    """Pose rows in a measuring frame (module docstring) of ``setup`` ("eye-in-hand" or
    "eye-to-hand"): ``ids`` (n,) the pose ids, ``q_rad`` (n, k) the joint values (rad, mm
    for prismatic joints), ``T_cam_board`` (n, 4, 4) mm the board in the camera frame with
    its covariance ``cov_camera`` (n, 6, 6); ``seq`` is the file order."""
    if setup not in SETUPS:
        raise ValueError(f"setup must be one of {SETUPS}, got {setup!r}")
    T = np.asarray(T_cam_board, dtype=float)
    n = len(T)
    sig_mm, sig_rad = row_sigmas(setup, T, cov_camera)
    measured = T if setup == "eye-to-hand" else se3.inv(T)
    return PoseTable(config=[str(i) for i in ids], seq=np.arange(1, n + 1), q_rad=q_rad, T_0_K=measured,
                     sigma_pos_mm=sig_mm, sigma_rot_rad=sig_rad, source=source, point=("",) * n,
                     measuring_frame=np.ones(n, bool))
