"""Camera poses to the base-frame pose table (DESIGN.md format).

Per configuration: ``T_0_K = inv(T_c_0) @ T_c_m1 @ inv(T_K_m1)`` and the measured frame of
the pose table ``T_0_K @ T_K_tool`` (the robot's ``[tool]``; identity when there is none).

Uncertainty per row (first order, body twist of the measured frame):
``Sigma = J_m Sigma_m J_m^T + J_he Sigma_he J_he^T`` with the camera pose's spread
``Sigma_m`` (poses_cam.csv std columns plus the vision floor), ``J_m = Ad(T_K_m1)``, and the
hand-eye joint covariance ``Sigma_he`` of ``(T_c_0, T_K_m1)`` with
``J_he = [-Ad(T_K_0), -Ad(T_K_m1)]``; then mapped to the tool frame by ``Ad(T_tool^-1)``.
``sigma_pos_mm`` / ``sigma_rot_rad`` are the RMS over the three components
(``sqrt(trace / 3)``). The hand-eye part is common to all rows (a systematic error, not
independent noise); it is included so that the weights reflect the total uncertainty.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calib.tables.posetable import PoseTable
from calib.utils import se3
from calib.utils.errors import InputError
from handeye.poses_cam import PosesCam
from handeye.result import HandEyeTransforms

__all__ = ["PoseTableResult", "pose_table"]


@dataclass(frozen=True)
class PoseTableResult:
    """The pose table (rows with a marker-1 pose, in the configurations' order), the
    configurations left out {config: reason}, and per-row 6x6 covariances."""

    table: PoseTable
    excluded: dict
    cov: np.ndarray = field(repr=False)
    sigma_included: bool = True

    def describe(self) -> str:
        t = self.table
        s = f"{t.n} configuration(s) in the pose table"
        if self.sigma_included and t.sigma_pos_mm is not None:
            s += (f"; sigma_pos_mm median {np.median(t.sigma_pos_mm) * 1e3:.1f} um, "
                  f"sigma_rot_rad median {np.median(t.sigma_rot_rad) * 1e3:.4f} mrad")
        if self.excluded:
            s += f"; {len(self.excluded)} left out: " + ", ".join(
                f"{c} ({r})" for c, r in self.excluded.items())
        return s


def pose_table(configs: PoseTable, poses_cam: PosesCam, handeye: HandEyeTransforms, robot,
               vision_floor_mm: float = 0.005, vision_floor_rad: float = 1e-5,
               include_handeye_sigma: bool = True) -> PoseTableResult:
    """Base-frame pose table of ``configs`` from camera poses and the hand-eye transforms.

    configs : configurations table (PoseTable, no poses needed); poses_cam : read_poses_cam
    handeye : HandEyeTransforms (``HandEyeResult.transforms()`` or ``load_handeye``)
    robot : calib.robot.nominal.Robot (joint count and tool)
    Configurations without a marker-1 pose are left out and listed in ``excluded`` with
    the flags of their row; InputError when none is left.
    """
    if handeye.K != robot.k:
        raise InputError(f"the hand-eye transforms are for a {handeye.K}-joint arm, the robot "
                         f"has {robot.k} joints", path=handeye.source)
    if configs.k != robot.k:
        raise InputError(f"the configurations have {configs.k} joints, the robot has {robot.k}",
                         path=configs.source)
    keep, excluded = [], {}
    for i, c in enumerate(configs.config):
        r = poses_cam.get(c, "marker-1")
        if r is None:
            excluded[c] = f"no marker-1 row in {poses_cam.path}"
        elif not r.ok:
            excluded[c] = "marker-1 not measured: " + (";".join(r.flags) or "empty pose")
        else:
            keep.append(i)
    if not keep:
        raise InputError(f"none of the {configs.n} configurations of {configs.source} has a "
                         f"marker-1 pose in {poses_cam.path}")
    sub = configs.subset(np.array(keep))
    T_c_0, T_K_m1 = handeye.T_c_0, handeye.T_K_m1
    T_0_c = se3.inv(T_c_0)
    T_m1_K = se3.inv(T_K_m1)
    rows = [poses_cam.get(c, "marker-1") for c in sub.config]
    T_c_m1 = np.array([r.T_c_m for r in rows])
    T_0_K = T_0_c @ T_c_m1 @ T_m1_K
    tool = robot.T_K_tool
    T_meas = T_0_K @ tool
    covs_m = [r.cov_body(vision_floor_mm, vision_floor_rad) for r in rows]
    have = [c for c in covs_m if c is not None]
    sigma_ok = bool(have)
    if have and len(have) < len(covs_m):
        med = np.median(np.array(have), axis=0)
        covs_m = [med if c is None else c for c in covs_m]
    A_x = se3.adjoint(T_K_m1)
    A_tool = se3.adjoint(se3.inv(tool))
    he_ok = include_handeye_sigma and np.all(np.isfinite(handeye.cov))
    n = sub.n
    cov = np.zeros((n, 6, 6))
    for i in range(n):
        C = np.zeros((6, 6))
        if sigma_ok:
            C += A_x @ covs_m[i] @ A_x.T
        if he_ok:
            G = np.hstack([-se3.adjoint(se3.inv(T_0_K[i])), -A_x])
            C += G @ handeye.cov @ G.T
        cov[i] = A_tool @ C @ A_tool.T
    sp = sr = None
    if sigma_ok or he_ok:
        sp = np.sqrt(np.trace(cov[:, :3, :3], axis1=1, axis2=2) / 3.0)
        sr = np.sqrt(np.trace(cov[:, 3:, 3:], axis1=1, axis2=2) / 3.0)
        if np.any(~np.isfinite(sp)) or np.any(sp <= 0) or np.any(sr <= 0):
            sp = sr = None
    table = PoseTable(sub.config, sub.seq, sub.q_rad, sub.load_kg, sub.time_s, T_meas, sp, sr,
                      source="handeye.pose_table")
    return PoseTableResult(table, excluded, cov, sp is not None)
