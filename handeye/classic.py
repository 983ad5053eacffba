"""Classic hand-eye solvers (OpenCV AX=XB and AX=ZB) for comparison with the tracker route.

The camera is fixed and marker-1 rides on the last link (eye-to-hand). With ``T_0_K`` the
flange poses the solver is given (nominal forward kinematics of the commanded angles, in
practice) and ``T_c_m1`` the camera's marker poses:

- AX=XB, ``cv2.calibrateHandEye``: fed ``T_K_0`` as "gripper2base" and ``T_c_m1`` as
  "target2cam", its "cam2gripper" is ``T_0_c``.
- AX=ZB, ``cv2.calibrateRobotWorldHandEye``: fed ``T_m1_c`` as "world2cam" and ``T_K_0`` as
  "base2gripper", its "base2world" is ``T_c_0`` and "gripper2cam" is ``T_m1_K``.

Both assume that ``T_0_K`` is the arm's real pose. On an elastic arm the nominal kinematics
are tens of millimetres off, and the solvers fold that error into ``T_c_0`` and ``T_K_m1``
-- which is why the paper (and this package) measures them with a tracker instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.utils import se3
from calib.utils.errors import InputError

__all__ = ["ClassicResult", "classic_hand_eye", "HAND_EYE_METHODS", "ROBOT_WORLD_METHODS"]

HAND_EYE_METHODS = ("TSAI", "PARK", "HORAUD", "ANDREFF", "DANIILIDIS")
ROBOT_WORLD_METHODS = ("SHAH", "LI")


@dataclass(frozen=True)
class ClassicResult:
    """One solver's answer: ``T_c_0``, ``T_K_m1``, and the RMS position / rotation residual
    of ``T_c_0 @ T_0_K @ T_K_m1`` against the measured ``T_c_m1`` (mm, rad)."""

    name: str
    T_c_0: np.ndarray
    T_K_m1: np.ndarray
    residual_pos_rms_mm: float
    residual_rot_rms_rad: float
    n: int


def _residuals(T_c_0, T_0_K, T_K_m1, T_c_m1):
    pred = T_c_0 @ T_0_K @ T_K_m1
    e = se3.pose_error(pred, T_c_m1)
    return (float(np.sqrt(np.mean(np.sum(e[:, :3] ** 2, axis=1)))),
            float(np.sqrt(np.mean(np.sum(e[:, 3:] ** 2, axis=1)))))


def _mean_pose(T):
    return se3.make_T(se3.chordal_mean_rotation(T[:, :3, :3]), T[:, :3, 3].mean(axis=0))


def classic_hand_eye(T_0_K, T_c_m1, methods=None) -> list[ClassicResult]:
    """Run the OpenCV solvers on flange poses ``T_0_K`` (n, 4, 4) and camera marker poses
    ``T_c_m1`` (n, 4, 4), n >= 3 (mm). ``methods`` picks among
    ``AX=XB/TSAI ... AX=ZB/LI`` (default all)."""
    import cv2

    T_0_K = np.asarray(T_0_K, float).reshape(-1, 4, 4)
    T_c_m1 = np.asarray(T_c_m1, float).reshape(-1, 4, 4)
    n = T_0_K.shape[0]
    if n < 3 or T_c_m1.shape[0] != n:
        raise InputError(f"classic hand-eye needs at least 3 paired poses, got {n}")
    T_K_0 = se3.inv(T_0_K)
    T_m1_c = se3.inv(T_c_m1)
    names = ([f"AX=XB/{m}" for m in HAND_EYE_METHODS]
             + [f"AX=ZB/{m}" for m in ROBOT_WORLD_METHODS])
    if methods is not None:
        unknown = sorted(set(methods) - set(names))
        if unknown:
            raise InputError(f"unknown classic method(s) {unknown} (known: {', '.join(names)})")
        names = [m for m in names if m in methods]
    out = []
    for name in names:
        kind, m = name.split("/")
        try:
            if kind == "AX=XB":
                R, t = cv2.calibrateHandEye(
                    list(T_K_0[:, :3, :3]), list(T_K_0[:, :3, 3:]),
                    list(T_c_m1[:, :3, :3]), list(T_c_m1[:, :3, 3:]),
                    method=getattr(cv2, f"CALIB_HAND_EYE_{m}"))
                T_0_c = se3.make_T(R, np.ravel(t))
                T_c_0 = se3.inv(T_0_c)
                T_K_m1 = _mean_pose(T_K_0 @ T_0_c @ T_c_m1)
            else:
                R_bw, t_bw, R_gc, t_gc = cv2.calibrateRobotWorldHandEye(
                    list(T_m1_c[:, :3, :3]), list(T_m1_c[:, :3, 3:]),
                    list(T_K_0[:, :3, :3]), list(T_K_0[:, :3, 3:]),
                    method=getattr(cv2, f"CALIB_ROBOT_WORLD_HAND_EYE_{m}"))
                T_c_0 = se3.make_T(R_bw, np.ravel(t_bw))
                T_K_m1 = se3.inv(se3.make_T(R_gc, np.ravel(t_gc)))
        except cv2.error as e:  # a solver that fails on degenerate motion
            out.append(ClassicResult(name, np.full((4, 4), np.nan), np.full((4, 4), np.nan),
                                     np.nan, np.nan, n))
            _ = e
            continue
        # OpenCV returns a rotation that may be slightly non-orthonormal: project it
        for T in (T_c_0, T_K_m1):
            U, _, Vt = np.linalg.svd(T[:3, :3])
            T[:3, :3] = U @ Vt
        pos, rot = _residuals(T_c_0, T_0_K, T_K_m1, T_c_m1)
        out.append(ClassicResult(name, T_c_0, T_K_m1, pos, rot, n))
    return out
