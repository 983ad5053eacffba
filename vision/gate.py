"""Self-consistency gate of the edge corners, and the corner route it selects.

An edge fit (vision/corners.py) is trusted only when what it measured agrees with its own
model: straight blurred edges, pixel noise as the level fits measured it, one PSF for the
marker. Per marker and frame (:func:`edge_gate`):

- ``chi2_dof``: the largest, over the four edges, of the edge points' squared residuals
  about their fitted line divided by their variance predicted from the pixel noise (about 1
  when the model holds; contaminated windows -- a neighbouring edge, an inner bit, the
  background -- scatter the points and raise it far above);
- ``level_chi2_dof``: the largest, over the edges, of the mean squared residual of the
  window tails (the pixels that give the black and white levels, outliers included)
  about the fitted level surfaces over the pixel noise (about 1; a shadow, a cable or a
  smudge beside an edge raises it);
- ``blur_ratio``: the largest ratio (>= 1) between an edge's fitted blur and the reference
  blur: the expected PSF when the detector is told it, else the median over every edge of
  every marker refined in the frame (a marker's own four edges when it is alone). A
  window that mixes in another boundary widens the transition, so the fitted blur grows;
- ``coverage``: the smallest fraction of pixel lines along an edge that gave an edge point
  (the rest fell near a corner, the image border, or were rejected as outliers);
- ``noise_index``: how the pixel variance grows from the black to the white level
  (vision/corners.py ``noise_index``): about 1 on a linear sensor limited by shot noise,
  ``2 - g`` with a display gamma ``g``. The partial-area sum is exact only for a linear
  response; a gamma-encoded frame moves the corners inwards by about 0.6 px (gamma 2.2,
  0.4 mm of depth at 400 mm) while every other figure here looks clean (measured in
  benchmarks/bench_sensor.py). A frame linearised with camera.json's ``response``
  (vision/response.py) passes.

A marker whose values pass every limit keeps its edge corners (route ``edge``). One that
fails the noise index is dropped with the reason (``nonlinear``): the response bends every
corner method, OpenCV's too (AprilTag corners on gamma-2.2 frames: 0.5-0.9 mm of depth
off at 6 times their sigma). Otherwise the detector falls back to OpenCV's
``CORNER_REFINE_APRILTAG`` on a crop around the marker with a measured bias correction
and a larger corner sigma (route ``apriltag-fallback``), or drops the marker with the
reason when that fails too (vision/detect.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vision.corners import EdgeCorners

ROUTE_EDGE = "edge"
ROUTE_APRILTAG = "apriltag-fallback"


@dataclass(frozen=True)
class GateLimits:
    """Limits of :func:`edge_gate`. ``max_chi2_dof``: 3 is far outside the chance spread of
    an edge of 40 points (1 +- 0.22) and far below what a contaminated window gives (tens);
    ``max_level_chi2_dof`` 2 for the level tails (hundreds of pixels per edge: clean tails
    give 1.00 +- 0.03 on the renders; a dark line 14 px beside an edge, inside the tails,
    gives 2.9);
    ``max_blur_ratio`` 1.5; ``min_coverage`` 0.3 (short edges of small or steep markers
    lose lines near their acute corners: 0.5 is seen on clean 90 px markers at 55 deg;
    below 0.3 the line rests on a short piece of the edge, extrapolated to the corners);
    ``min_noise_index`` 0.5 (benchmarks/bench_sensor.py, 8-bit frames at the default
    exposure: 0.92-1.18 on every linear variant of the world's sensor -- INL, knee, PRNU,
    linearised gamma --, -0.30 to -0.02 with gamma 2.2; 2 - g predicts 0.2 for gamma 1.8;
    a linear sensor falls to 0.5 only when its read noise is several times the black
    print's shot noise -- about 25 e- against 12 000 e- of full well at a white of 20 %)."""

    max_chi2_dof: float = 3.0
    max_level_chi2_dof: float = 2.0
    max_blur_ratio: float = 1.5
    min_coverage: float = 0.3
    min_noise_index: float = 0.5


@dataclass(frozen=True)
class GateValues:
    """What the gate saw for one marker in one frame (see the module docstring) and its
    verdict; ``reason`` names the failed test ('' when ``ok``)."""

    chi2_dof: float
    blur_ratio: float
    coverage: float
    ok: bool
    reason: str = ""
    level_chi2_dof: float = float("nan")
    noise_index: float = float("nan")
    nonlinear: bool = False  # the noise index failed: the response, not the marker


def reference_blur(results: list[EdgeCorners], expected_blur_px: float | None = None) -> float:
    """The frame's blur sigma (px): ``expected_blur_px`` when given, else the median of the
    fitted blur of every edge of ``results`` (the markers refined in the frame)."""
    if expected_blur_px is not None:
        return float(expected_blur_px)
    return float(np.median(np.concatenate([r.sigma_px for r in results])))


def edge_gate(r: EdgeCorners, blur_ref_px: float, limits: GateLimits | None = None) -> GateValues:
    """Gate values and verdict of one marker's edge corners against the frame's blur."""
    lim = limits or GateLimits()
    chi2 = float(np.max(r.chi2_dof))
    ratio = np.asarray(r.sigma_px, float) / blur_ref_px
    blur_ratio = float(np.max(np.maximum(ratio, 1.0 / ratio)))
    coverage = float(np.min(r.coverage))
    level = float(np.max(r.level_chi2_dof))
    nidx = float(r.noise_index)
    reasons = []
    if not chi2 <= lim.max_chi2_dof:
        reasons.append(f"edge-point chi2/dof {chi2:.1f} > {lim.max_chi2_dof:g}")
    if not level <= lim.max_level_chi2_dof:
        reasons.append(f"level-tail chi2/dof {level:.1f} > {lim.max_level_chi2_dof:g}")
    if not blur_ratio <= lim.max_blur_ratio:
        reasons.append(f"edge blur {blur_ratio:.2f}x the frame's ({blur_ref_px:.2f} px)")
    if not coverage >= lim.min_coverage:
        reasons.append(f"edge coverage {coverage:.2f} < {lim.min_coverage:g}")
    if nidx < lim.min_noise_index:  # NaN (levels too close to tell) passes
        reasons.append(f"pixel noise index {nidx:.2f} < {lim.min_noise_index:g} (the noise does "
                       "not grow with the signal as on a linear sensor: a gamma or other "
                       "non-linear output? give camera.json its 'response')")
    return GateValues(chi2, blur_ratio, coverage, not reasons, "; ".join(reasons), level, nidx,
                      nidx < lim.min_noise_index)
