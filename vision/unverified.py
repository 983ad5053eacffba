"""``noise-unverified`` markers over the frames of one configuration (vision/gate.py steps 3
and 6, docs/vision.md "Linear response").

A frame's verdict widens its corner covariance by the radial bias that its own edge-profile
asymmetry cannot exclude (:func:`vision.gate.unverified_bias_px`). That bias comes from the
camera's response, so it is the same in every frame of a configuration: averaging frames
does not reduce it, and the frame scatter (vision/average.py step 5, vision/repeatability.py)
does not see it. Over a configuration (:func:`pool_unverified`):

1. the asymmetry evidence of the marker's unverified frames is pooled (mean asymmetry,
   standard error ``sqrt(sum se^2) / n``): the one-sided bound, and so the widening, is
   narrower than any single frame's;
2. pooled evidence above the sampling floor by more than ``asymmetry_z`` standard errors is
   conclusive: the frames are dropped as ``nonlinear`` (frames each only suggestive add up);
3. otherwise the frames are averaged with their corner noise alone (:func:`noise_cov`) and
   the pooled bias is added to the averaged pose as a common radial shift of the corners
   (:func:`with_radial_bias`), to ``cov`` and ``std`` alike and kept as ``cov_bias`` for
   the pooled repeatability.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from vision.average import AveragedPose, FrameCorners, pose_deviation
from vision.camera import Camera
from vision.gate import (
    _HELP_GAMMA,
    FLAG_UNVERIFIED,
    ROUTE_EDGE,
    GateLimits,
    asymmetry_floor,
    unverified_bias_px,
)
from vision.pose import project_ideal, solve_square

#: the widening when no asymmetry was measured: a gamma-2.2 bias (vision/gate.py)
_NO_EVIDENCE_ASYM_PX = 0.045


@dataclass(frozen=True)
class PooledUnverified:
    """The pooled linearity evidence of a marker's unverified frames: ``n`` frames, their
    mean asymmetry and its standard error (px), the sampling floor at their mean blur (px),
    the radial corner sigma to add to the averaged pose (px; 0 when ``nonlinear``), and
    ``nonlinear`` with its ``reason`` when the pooled evidence is conclusive."""

    n: int
    asymmetry_px: float
    se_px: float
    floor_px: float
    widen_px: float
    nonlinear: bool = False
    reason: str = ""

    def note(self, n_route: int) -> str:
        """The configuration's one-line note (``n_route``: frames on the edge route)."""
        return (f"{self.n} of {n_route} frames, pooled edge-profile asymmetry "
                f"{self.asymmetry_px:+.4f} +- {self.se_px:.4f} px (floor {self.floor_px:.3f}): "
                f"the averaged corners' sigma widened radially by {self.widen_px:.3f} px")


def pool_unverified(observations: list, limits: GateLimits | None = None) -> PooledUnverified | None:
    """The pooled evidence of the unverified edge-route frames among ``observations``
    (``MarkerObservation`` s of one marker in one configuration); None when there is none."""
    lim = limits or GateLimits()
    unv = [ob for ob in observations
           if ob.route == ROUTE_EDGE and ob.gate is not None and ob.gate.unverified]
    if not unv:
        return None
    a = np.array([ob.gate.asymmetry_px for ob in unv], float)
    se = np.array([ob.gate.asymmetry_se_px for ob in unv], float)
    floor = asymmetry_floor(float(np.nanmean([ob.blur_px for ob in unv])), lim)
    ok = np.isfinite(a) & np.isfinite(se)
    if not ok.any():
        return PooledUnverified(len(unv), float("nan"), float("nan"), floor,
                                lim.bias_per_asymmetry * _NO_EVIDENCE_ASYM_PX)
    asym, se_pool = float(np.mean(a[ok])), float(np.sqrt(np.sum(se[ok] ** 2)) / ok.sum())
    if asym - floor > lim.asymmetry_z * se_pool:
        return PooledUnverified(len(unv), asym, se_pool, floor, 0.0, True, (
            f"edge profiles of {ok.sum()} frames asymmetric about their mid-level by "
            f"{asym:+.4f} +- {se_pool:.4f} px together ({(asym - floor) / se_pool:.1f} standard "
            f"errors above a linear response's floor {floor:.3f} px): the output is not linear "
            f"in light; {_HELP_GAMMA}"))
    return PooledUnverified(len(unv), asym, se_pool, floor,
                            unverified_bias_px(asym, se_pool, lim))


def _radial_unit(corners: np.ndarray) -> np.ndarray:
    """Unit (8,) of the four corners (4, 2) moving together away from their centre."""
    d = corners - corners.mean(axis=0)
    return (d / np.linalg.norm(d, axis=1)[:, None]).ravel()


def noise_cov(ob) -> np.ndarray | None:
    """The corner covariance (8, 8) px^2 of an observation without its frame's response
    widening (vision/gate.py ``widened_cov``): the corner noise alone."""
    g = ob.gate
    if ob.cov_ideal is None or g is None or not g.unverified or not g.widen_px > 0:
        return ob.cov_ideal
    u = _radial_unit(np.asarray(ob.corners_ideal, float))
    return np.asarray(ob.cov_ideal, float) - g.widen_px**2 * np.outer(u, u)


def noise_frames(frames: list[FrameCorners], observations: list) -> list[FrameCorners]:
    """``frames`` with the corner noise alone (:func:`noise_cov` of their observations)."""
    return [replace(f, cov_ideal=noise_cov(ob)) for f, ob in zip(frames, observations)]


def radial_bias_cov(camera: Camera, T_c_m: np.ndarray, size_mm: float, widen_px: float,
                    step_px: float = 0.05) -> np.ndarray:
    """The pose covariance (6, 6) [mm, rad] of a common radial shift of sigma ``widen_px``
    of a square marker's (side ``size_mm``) corners at pose ``T_c_m`` (4, 4) mm (central
    difference of the pose over +- ``step_px``)."""
    h = size_mm / 2.0
    X = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    c = project_ideal(camera, T_c_m, X)
    u = _radial_unit(c).reshape(4, 2)
    dev = []
    for s in (step_px, -step_px):
        sols = solve_square(camera, c + s * u, size_mm).solutions()
        best = min(sols, key=lambda p: np.linalg.norm(pose_deviation(p.T_c_m, T_c_m)))
        dev.append(pose_deviation(best.T_c_m, T_c_m))
    g = (dev[0] - dev[1]) / (2.0 * step_px)
    return widen_px**2 * np.outer(g, g)


def with_radial_bias(pose: AveragedPose, camera: Camera, size_mm: float,
                     widen_px: float) -> AveragedPose:
    """``pose`` with the common radial bias of sigma ``widen_px`` added to ``cov`` and
    ``std`` alike (kept as ``cov_bias``); unchanged without a pose."""
    if pose.T_c_m is None or pose.cov is None or not widen_px > 0:
        return pose
    B = radial_bias_cov(camera, pose.T_c_m, size_mm, widen_px)
    std = np.sqrt(pose.std**2 + np.diag(B))
    return replace(pose, cov=pose.cov + B, std=std, cov_bias=B)


def pool_route_frames(frames: list[FrameCorners], observations: list, route: str,
                      gate_failed: dict) -> tuple[list[FrameCorners], PooledUnverified | None]:
    """The frames ``frames`` of ``route`` (vision/folder.py ``select_route``: those of
    ``observations`` on it, in order) to average, and the pooled linearity evidence of their
    unverified ones (:func:`pool_unverified`): with conclusive evidence those frames are
    dropped (added to ``gate_failed`` {frame: reason}), else every frame keeps its corner
    noise alone and the pooled bias goes to the averaged pose (:func:`with_radial_bias`)."""
    on_route = [ob for ob in observations if ob.route == route]
    pooled = pool_unverified(on_route) if route == ROUTE_EDGE else None
    if pooled is None:
        return frames, None
    if pooled.nonlinear:
        keep = [not (ob.gate is not None and ob.gate.unverified) for ob in on_route]
        for f, k in zip(frames, keep):
            if not k:
                gate_failed[f.frame] = f"pooled over the configuration: {pooled.reason}"
        return [f for f, k in zip(frames, keep) if k], pooled
    return noise_frames(frames, on_route), pooled


__all__ = ["FLAG_UNVERIFIED", "PooledUnverified", "noise_cov", "noise_frames", "pool_route_frames",
           "pool_unverified", "radial_bias_cov", "with_radial_bias"]
