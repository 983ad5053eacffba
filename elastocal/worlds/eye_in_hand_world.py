"""An eye-in-hand (and eye-to-hand) world with truth, for the everyday hand-eye.

Written apart from the solver (handeye.everyday): its own pose algebra (scipy's Rotation
and plain 4x4 products, nothing from calib.utils.se3), its own camera placement and its own noise.

- Eye-in-hand: a camera on the flange (``X = T_flange_cam``) looks at a board lying face up
  on a table (``Z = T_base_board``, its z axis into the table as OpenCV's board frames have
  it). Each pose puts the camera on a cap over the board's printed face,
  ``distance_mm`` away, looking at a point near the board centre, tilted up to ``tilt_deg``
  from the board normal, rolled at random; the flange follows as
  ``T_base_flange = Z T_board_cam inv(X)``.
- Eye-to-hand: the camera is fixed (``Z = T_base_cam``), the board rides on the flange
  (``X = T_flange_board``), ``T_base_flange = Z T_cam_board inv(X)``.

What the user gets is noisy: the board pose in the camera frame with the covariance a
board-pose measurement has (the board origin's position along the camera axes, lateral
sigma growing with the distance and the depth sigma larger; rotation about the camera
axes, tilt worse than roll), and the flange pose with a body-frame sigma (the robot's).
Both files carry the true sigmas per row. ``corrupt`` pose pairs get a gross error (a robot
pose off by 3-30 mm and 0.5-5 deg by default, as a wrong row or a mis-synchronised capture).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["EyeInHandSample", "EyeInHandWorld", "default_eye_in_hand_world"]


def _T(R, p):
    T = np.zeros(np.shape(R)[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def _inverse(T):
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return _T(Rt, -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3]))


def _look_at(eye, target, up_roll):
    """Camera-in-board poses (n, 4, 4): z towards target, roll ``up_roll`` (rad) about it."""
    z = target - eye
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    helper = np.where(np.abs(z[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=-1)
    roll = Rotation.from_rotvec(np.outer(up_roll, [0, 0, 1.0])).as_matrix()
    return _T(R @ roll, eye)


@dataclass(frozen=True)
class EyeInHandSample:
    """One data set. ids (n,); T_base_flange, T_cam_board : measured (n, 4, 4) mm;
    sigma_robot, sigma_camera : (n, 6) 1-sigma [mm x3, mrad x3] (robot: flange axes;
    camera: along/about the camera axes); corrupted : ids of the corrupted pairs;
    X_true, Z_true : (4, 4) mm; setup."""

    ids: list
    T_base_flange: np.ndarray
    T_cam_board: np.ndarray
    sigma_robot: np.ndarray
    sigma_camera: np.ndarray
    corrupted: list
    X_true: np.ndarray
    Z_true: np.ndarray
    setup: str

    def write(self, folder) -> dict:
        """Write camera.csv, flange.csv (docs/handeye.md format) and truth.json into
        ``folder``; returns the paths."""
        import json

        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        paths = {"camera": folder / "camera.csv", "robot": folder / "flange.csv",
                 "truth": folder / "truth.json"}
        for key, T, s in (("camera", self.T_cam_board, self.sigma_camera),
                          ("robot", self.T_base_flange, self.sigma_robot)):
            q = Rotation.from_matrix(T[:, :3, :3]).as_quat()  # x, y, z, w
            rows = ["pose,x_mm,y_mm,z_mm,qw,qx,qy,qz,sigma_x_mm,sigma_y_mm,sigma_z_mm,"
                    "sigma_rx_mrad,sigma_ry_mrad,sigma_rz_mrad"]
            for i, pid in enumerate(self.ids):
                vals = [*T[i, :3, 3], q[i, 3], *q[i, :3], *s[i]]
                rows.append(",".join([pid] + [f"{v:.10g}" for v in vals]))
            paths[key].write_text("\n".join(rows) + "\n", encoding="utf-8")
        paths["truth"].write_text(json.dumps(
            {"setup": self.setup, "X": self.X_true.tolist(), "Z": self.Z_true.tolist(),
             "corrupted": self.corrupted}, indent=1), encoding="utf-8")
        return paths


@dataclass(frozen=True)
class EyeInHandWorld:
    """Truth and noise of the world (mm, deg, mrad).

    X, Z : (4, 4) the true transforms; distance_mm : (min, max) camera-to-board distance;
    tilt_deg : largest angle of the viewing ray from the board normal;
    cam_lateral_mm, cam_depth_mm : position 1-sigma at 400 mm (scaled with distance, depth
    with its square); cam_tilt_mrad, cam_roll_mrad : rotation 1-sigma about the camera's
    x/y and z axes; robot_mm, robot_mrad : flange pose 1-sigma per axis; corrupt_mm,
    corrupt_deg : (min, max) size of a corrupted pair's robot-pose error."""

    X: np.ndarray
    Z: np.ndarray
    setup: str = "eye-in-hand"
    distance_mm: tuple = (350.0, 600.0)
    tilt_deg: float = 40.0
    cam_lateral_mm: float = 0.02
    cam_depth_mm: float = 0.08
    cam_tilt_mrad: float = 0.3
    cam_roll_mrad: float = 0.08
    robot_mm: float = 0.05
    robot_mrad: float = 0.1
    corrupt_mm: tuple = (3.0, 30.0)
    corrupt_deg: tuple = (0.5, 5.0)

    def true_poses(self, n: int, rng) -> tuple[np.ndarray, np.ndarray]:
        """True T_base_flange and T_cam_board (n, 4, 4) of n random views."""
        d = rng.uniform(*self.distance_mm, n)
        tilt = np.radians(self.tilt_deg) * np.sqrt(rng.uniform(0.05, 1.0, n))
        az = rng.uniform(0, 2 * np.pi, n)
        target = np.c_[rng.uniform(-40, 40, (n, 2)), np.zeros(n)] + [120.0, 90.0, 0.0]
        # the camera on the board's -z side (the printed face: OpenCV's board z points away)
        eye = target + d[:, None] * np.c_[np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az),
                                          -np.cos(tilt)]
        T_board_cam = _look_at(eye, target, rng.uniform(-np.pi, np.pi, n))
        T_cam_board = _inverse(T_board_cam)
        if self.setup == "eye-in-hand":
            T_base_flange = self.Z @ T_board_cam @ _inverse(self.X)
        else:
            T_base_flange = self.Z @ T_cam_board @ _inverse(self.X)
        return T_base_flange, T_cam_board

    def camera_sigma(self, T_cam_board) -> np.ndarray:
        """(n, 6) 1-sigma of the board pose along/about the camera axes (mm, mrad)."""
        d = np.linalg.norm(T_cam_board[:, :3, 3], axis=1) / 400.0
        lat, dep = self.cam_lateral_mm * d, self.cam_depth_mm * d ** 2
        return np.c_[lat, lat, dep, np.full((len(d), 2), self.cam_tilt_mrad) * d[:, None],
                     np.full(len(d), self.cam_roll_mrad)]

    def sample(self, n: int, rng, corrupt: int = 0, noise: bool = True,
               poses=None) -> EyeInHandSample:
        """n measured pose pairs (``corrupt`` of them with a gross robot-pose error);
        ``poses``: the true (T_base_flange, T_cam_board) to measure (default: n new views)."""
        A, C = (np.array(poses[0]), np.array(poses[1])) if poses is not None \
            else self.true_poses(n, rng)
        n = len(A)
        sc = self.camera_sigma(C)
        sr = np.tile([self.robot_mm] * 3 + [self.robot_mrad] * 3, (n, 1))
        if noise:
            e = rng.standard_normal((n, 6)) * sc
            dR = Rotation.from_rotvec(1e-3 * e[:, 3:]).as_matrix()
            C = _T(dR @ C[:, :3, :3], C[:, :3, 3] + e[:, :3])       # camera-frame noise
            e = rng.standard_normal((n, 6)) * sr
            A = A @ _T(Rotation.from_rotvec(1e-3 * e[:, 3:]).as_matrix(), e[:, :3])
        ids = [f"p{i:03d}" for i in range(n)]
        bad = sorted(rng.choice(n, size=corrupt, replace=False).tolist()) if corrupt else []
        for i in bad:
            u = rng.standard_normal(3)
            w = rng.standard_normal(3)
            dp = u / np.linalg.norm(u) * rng.uniform(*self.corrupt_mm)
            dw = w / np.linalg.norm(w) * np.radians(rng.uniform(*self.corrupt_deg))
            A[i] = _T(Rotation.from_rotvec(dw).as_matrix(), dp) @ A[i]
        return EyeInHandSample(ids, A, C, sr, sc, [ids[i] for i in bad], self.X, self.Z,
                               self.setup)


def default_eye_in_hand_world(seed: int = 0, setup: str = "eye-in-hand", **kw) -> EyeInHandWorld:
    """A world with a random but plausible X and Z (``seed``): eye-in-hand, a camera
    60-120 mm off the flange, a board 0.7-1 m from the base; eye-to-hand, a board
    50-100 mm off the flange, a camera 1-1.5 m away looking down."""
    rng = np.random.default_rng(seed)
    rot = Rotation.from_rotvec(rng.normal(0, 0.6, 3)).as_matrix()
    if setup == "eye-in-hand":
        X = _T(rot, rng.uniform(-1, 1, 3) * [40, 40, 20] + [0, 0, 90])
        ang = rng.uniform(-math.pi, math.pi)
        # face up: the board's z axis points down into the table
        Z = _T(Rotation.from_euler("xz", [math.pi, ang]).as_matrix(),
               [800 + rng.uniform(-100, 100), rng.uniform(-200, 200), -50])
    else:
        X = _T(rot, rng.uniform(-1, 1, 3) * [30, 30, 20] + [0, 0, 70])
        Z = _T(Rotation.from_euler("xz", [math.pi, rng.uniform(-math.pi, math.pi)]).as_matrix(),
               [700 + rng.uniform(-100, 100), rng.uniform(-200, 200), 1200])
    return EyeInHandWorld(X, Z, setup, **kw)
