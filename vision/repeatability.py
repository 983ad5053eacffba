"""Pooled repeatability: one frame-to-frame scatter per marker, from all configurations.

Why: a configuration's spread (vision/average.py step 5) is the scatter of its own 3-5
frames. With vibration well above the corner noise that scatter *is* the error, but a
variance from N = 3 frames has 2 degrees of freedom: it is off by a factor of 2 or more in
a third of the configurations, and a weighted fit that trusts those sigmas (the hand-eye
consistency check, the identification's row weights) sees 1.5-5x the scatter they
explain. The vibration of one marker is one property of the set-up, so its frame-to-frame
covariance is estimated once from every configuration (sum of the per-configuration
scatter matrices over the sum of their degrees of freedom: 2 x 60 configurations give
about 120) and each row's sigma becomes ``sqrt(pooled / N)``, never below its corner-noise
prediction.

A configuration that vibrates more than the pool explains keeps its own scatter: its
per-axis variance is tested against the pooled one (``(N - 1) s^2 / c ~ chi2(N - 1)``, one
test per axis at ``p = 1e-3``) and, when above, the larger of the two is kept (flag
``spread-own``). Rows of 2 frames add one degree of freedom each to the pool; rows of one
frame (set-up poses, say) have no scatter of their own and their corner-noise sigma does
not see the vibration: they get the pool's too. Markers
with fewer than :data:`MIN_POOL_DOF` degrees of freedom in the pool keep their own
spreads.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.stats import chi2

from vision.average import AveragedPose, pose_deviation

__all__ = ["MIN_POOL_DOF", "PooledScatter", "pool_marker_spreads", "pooled_scatter"]

#: degrees of freedom below which a marker's pool is not used (10: the pooled sigma is then
#: known to about +/- 22 %)
MIN_POOL_DOF = 10
#: per-axis test level of "this configuration vibrates more than the pool"
HETEROGENEITY_P = 1e-3


@dataclass(frozen=True)
class PooledScatter:
    """Frame-to-frame covariance (6, 6) of one marker's pose [x, y, z mm, rx, ry, rz rad]
    (camera frame) pooled over ``n_configs`` configurations with ``dof`` degrees of
    freedom; ``std_per_frame`` (6,) its diagonal's square root (the repeatability of one
    frame)."""

    cov_per_frame: np.ndarray
    dof: int
    n_configs: int

    @property
    def std_per_frame(self) -> np.ndarray:
        return np.sqrt(np.diag(self.cov_per_frame))


def _frame_deviations(pose: AveragedPose) -> np.ndarray | None:
    """Per-frame deviations (N, 6) about their mean, or None for fewer than 2 frames."""
    Tf = pose.frame_poses
    if pose.T_c_m is None or Tf is None or len(Tf) < 2:
        return None
    dev = np.array([pose_deviation(T, pose.T_c_m) for T in Tf])
    return dev - dev.mean(axis=0)


def pooled_scatter(poses: list[AveragedPose]) -> PooledScatter | None:
    """The pooled frame-to-frame covariance of one marker's ``poses`` (one per
    configuration), or None when the pool has fewer than :data:`MIN_POOL_DOF` degrees of
    freedom."""
    devs = [d for d in (_frame_deviations(p) for p in poses) if d is not None]
    dof = sum(len(d) - 1 for d in devs)
    if dof < MIN_POOL_DOF:
        return None
    scatter = sum(d.T @ d for d in devs)
    return PooledScatter(scatter / dof, dof, len(devs))


def _pool_only(pose: AveragedPose, pool: PooledScatter) -> AveragedPose:
    """A row of one frame: no scatter of its own, so the pool's (``pool / 1``)."""
    n = len(pose.frames_used)
    if pose.T_c_m is None or n == 0 or pose.predicted_std is None:
        return pose
    cov, std = _with_bias(pose, pool.cov_per_frame / n)
    flags = tuple(dict.fromkeys(list(pose.flags) + ["spread-pooled"]))
    return replace(pose, std=std, cov=cov, flags=flags)


def _with_bias(pose: AveragedPose, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The covariance (6, 6) and 1-sigma (6,) of ``pose`` from the frame scatter ``cov``
    (never below the corner-noise prediction) plus its common bias ``cov_bias`` if any."""
    var = np.maximum(np.diag(cov), pose.predicted_std**2)
    if pose.cov_bias is None:
        return cov, np.sqrt(var)
    return cov + pose.cov_bias, np.sqrt(var + np.diag(pose.cov_bias))


def _pooled_pose(pose: AveragedPose, pool: PooledScatter) -> AveragedPose:
    """``pose`` with its spread from the pool (or its own where it vibrates more)."""
    dev = _frame_deviations(pose)
    if dev is None:
        return _pool_only(pose, pool)
    n = len(dev)
    own_var = np.sum(dev**2, axis=0) / (n - 1)
    pooled_var = np.diag(pool.cov_per_frame)
    limit = chi2.ppf(1.0 - HETEROGENEITY_P, n - 1) / (n - 1)
    own_larger = own_var > limit * np.maximum(pooled_var, 1e-300)
    cov = pool.cov_per_frame / n
    flags = list(pose.flags)
    if np.any(own_larger):
        own_cov = dev.T @ dev / (n - 1) / n
        cov = np.where(np.outer(own_larger, own_larger), own_cov, cov)
        flags.append("spread-own")
    else:
        flags.append("spread-pooled")
    cov, std = _with_bias(pose, cov)
    return replace(pose, std=std, cov=cov, flags=tuple(dict.fromkeys(flags)))


def pool_marker_spreads(poses: list[AveragedPose]) -> tuple[list[AveragedPose],
                                                              PooledScatter | None]:
    """Each pose of one marker with its spread from the pooled scatter (module docstring);
    unchanged when there is no usable pool. Returns the poses and the pool."""
    pool = pooled_scatter(poses)
    if pool is None:
        return list(poses), None
    return [_pooled_pose(p, pool) for p in poses], pool
