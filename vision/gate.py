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
  ``2 - g`` with a display gamma ``g`` -- but also about 0 on a linear sensor limited by
  read noise (high gain, binning, denoising): alone it cannot tell the two apart;
- ``asymmetry_px``: the asymmetry of the edges' blurred profiles about their mid-level
  (vision/corners.py ``profile_asymmetry``, mean of the four edges, + towards white) and
  its standard error: 0 on a linear response whatever the noise, positive with a
  compressive one (gamma 2.2: +0.045 px; 1.4: +0.019 px). This is the evidence that tells
  a gamma from read noise.

The partial-area sum is exact only for a linear response; a gamma-encoded frame moves the
corners inwards by about 10-25 times the asymmetry (gamma 2.2: 0.6 px, 0.4 mm of depth at
400 mm) while the other figures look clean (benchmarks/bench_sensor.py). The response
rule (:func:`linearity_verdict`, docs/vision.md "Linear response"):

1. an asymmetry above its sampling floor (``asymmetry_floor_px``) by more than
   ``asymmetry_z`` standard errors is evidence of a non-linear response: the marker is
   dropped (``nonlinear``, no fallback: the response bends every corner method, OpenCV's
   too -- AprilTag corners on gamma-2.2 frames are 0.5-0.9 mm of depth off at 6 times
   their sigma). With a declared response this says that it does not linearise the
   frames (a gamma camera declared linear); a right one leaves 0 asymmetry;
2. without a declared response, a noise index below ``min_linear_noise_index`` (the
   noise falls from black to white: a gamma on a read-noise-limited sensor, or a
   saturated white) is evidence too: dropped as in 1;
3. without a declared response, an asymmetry between ``suggest_z`` and ``asymmetry_z``
   standard errors above the floor is suggestive: kept as in 6 (a declared response wins
   over anything short of the evidence of 1: a measured response has its own calibration,
   and on the lab world's linearised frames 2 of 366 markers fell in this band by chance,
   each widened by 1.3 px at a quarter of the resolution);
4. a ``response`` declared in camera.json wins otherwise (the frame is linearised with
   it, vision/response.py; a declared linear response ``{"dn": [0, 255], "signal": [0,
   255]}`` says "trust linearity"): the noise index is not used;
5. else a noise index at or above ``min_noise_index`` (the noise grows as shot noise
   does) confirms a linear response;
6. else the evidence is inconclusive: the marker keeps its edge corners with the quality
   flag ``noise-unverified`` and a corner covariance widened along the radial direction
   by the bias the measured asymmetry cannot exclude (:func:`unverified_bias_px`). Over a
   configuration's frames the evidence is pooled and the bias added once to the averaged
   pose (vision/unverified.py).

A marker whose values pass every limit keeps its edge corners (route ``edge``). Otherwise
the detector falls back to OpenCV's ``CORNER_REFINE_APRILTAG`` on a crop around the
marker with a measured bias correction and a larger corner sigma (route
``apriltag-fallback``), or drops the marker with the reason when that fails too
(vision/detect.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vision.corners import EdgeCorners

ROUTE_EDGE = "edge"
ROUTE_APRILTAG = "apriltag-fallback"


LINEARITY = ("declared", "linear", "nonlinear", "unverified")
#: the quality flag of a marker kept on inconclusive linearity evidence (steps 3, 6)
FLAG_UNVERIFIED = "noise-unverified"
#: what helps, in the messages of steps 1-3 and 6
_HELP_LINEAR = ("if the camera's output is linear (gamma off, no LUT), say so in camera.json: "
                "\"response\": {\"dn\": [0, 255], \"signal\": [0, 255]} (the code range of the "
                "images), or give the measured response (docs/vision.md)")
_HELP_GAMMA = ("switch the camera's gamma / LUT off (linear output) and take the frames again, "
               "or measure its response (flat fields at several exposure times) and give it "
               "to camera.json as \"response\" (docs/vision.md)")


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
    print's shot noise -- about 25 e- against 12 000 e- of full well at a white of 20 %;
    a read-noise-limited one gives 0.0); ``min_linear_noise_index`` -0.5: below it the
    noise falls with the signal, evidence of a compressive response (no linear sensor below
    its knee does that: 0.00 +- 0.02 when read-noise limited; gamma 2.2 on a
    read-noise-limited sensor gives -2.4, on a shot-noise-limited one -0.3);
    ``asymmetry_floor_px`` and ``asymmetry_z`` 3: evidence of a non-linear response is
    an edge-profile asymmetry above the sampling floor of a linear sensor at the marker's
    fitted blur by more than 3 standard errors. The floor: the asymmetry is a non-linear
    statistic of the pixel samples, so an edge square to the pixel grid (every line at
    one phase) carries a phase-dependent offset; its largest |marker mean| over 10 phases
    of both edge directions on noise-free renders of a view square to the grid, times
    1.2 (fitted blur 0.39, 0.53, 0.65, 0.76, 1.04, 1.53 px: 0.137, 0.073, 0.045, 0.032,
    0.016, 0.007 px; benchmarks/bench_sensor.py ``--linearity``), interpolated in log,
    held beyond the top, none below 0.39 px (no refusal on the asymmetry there). The
    renderer blurs the area-sampled pixels with a discrete kernel, whose profile has
    kinks: a smooth PSF over the pixel box leaves far less (1e-5 px at 1 px of blur,
    tests/test_gate_linearity.py), so the floor is conservative. One frame's standard
    error is about 0.004 px for a 50 mm marker at 400 mm on the paper's camera; gamma 2.2
    gives +0.045 at 1 px of blur (refused), gamma 1.4 +0.019 (below the floor there: the
    noise index decides); ``suggest_z`` 2: between 2 and 3 standard errors above the
    floor the evidence is suggestive: the marker is kept as unverified and widened, even
    with a declared response (a gamma camera declared linear, half-scale frames of 600 mm
    views: 2 of 30 frames fall there);
    ``bias_per_asymmetry`` 25: the inward corner shift per px of asymmetry, the largest
    ratio measured on tilted views for gammas 1.1-2.2 and a 1 % bowed ADC at blur 0.7-1.5 px
    (10.5-24.8, largest for gamma 1.1 at 0.7 px; benchmarks/bench_sensor.py
    ``--linearity``)."""

    max_chi2_dof: float = 3.0
    max_level_chi2_dof: float = 2.0
    max_blur_ratio: float = 1.5
    min_coverage: float = 0.3
    min_noise_index: float = 0.5
    min_linear_noise_index: float = -0.5
    asymmetry_floor_px: tuple = ((0.39, 0.164), (0.53, 0.088), (0.65, 0.054), (0.76, 0.0385),
                                 (1.04, 0.019), (1.53, 0.0086))
    asymmetry_z: float = 3.0
    suggest_z: float = 2.0
    bias_per_asymmetry: float = 25.0


@dataclass(frozen=True)
class GateValues:
    """What the gate saw for one marker in one frame (see the module docstring) and its
    verdict; ``reason`` names the failed test ('' when ``ok``). ``linearity``: one of
    ``LINEARITY`` (the response rule's step); ``widen_px`` the radial corner sigma added
    to an ``unverified`` marker (0 otherwise) and ``note`` why, with what helps."""

    chi2_dof: float
    blur_ratio: float
    coverage: float
    ok: bool
    reason: str = ""
    level_chi2_dof: float = float("nan")
    noise_index: float = float("nan")
    nonlinear: bool = False  # evidence of a non-linear response: the response, not the marker
    asymmetry_px: float = float("nan")
    asymmetry_se_px: float = float("nan")
    linearity: str = "linear"
    widen_px: float = 0.0
    note: str = ""

    @property
    def unverified(self) -> bool:
        return self.linearity == "unverified"


def marker_asymmetry(r: EdgeCorners) -> tuple[float, float]:
    """The marker's edge-profile asymmetry (px, mean over its four edges) and its standard
    error (px); NaN when the edge fit did not give it."""
    a, se = r.asymmetry_px, r.asymmetry_se_px
    if a is None or se is None or not np.all(np.isfinite(a)):
        return float("nan"), float("nan")
    return float(np.mean(a)), float(np.sqrt(np.sum(np.square(se))) / len(se))


def asymmetry_floor(blur_px: float, lim: GateLimits) -> float:
    """The sampling floor (px) of a linear sensor's edge asymmetry at the fitted blur
    ``blur_px`` (:class:`GateLimits` ``asymmetry_floor_px``); inf below the table."""
    b, a = np.array(lim.asymmetry_floor_px, float).T
    if not blur_px >= b[0]:
        return float("inf")
    return float(np.exp(np.interp(blur_px, b, np.log(a))))


def unverified_bias_px(asym_px: float, se_px: float, lim: GateLimits) -> float:
    """The inward corner bias (px) a response consistent with the measured asymmetry could
    still cause: ``bias_per_asymmetry`` times its one-sided 97.7 % bound
    ``max(asym, 0) + 2 se`` (the response's bias and the asymmetry scale together)."""
    if not np.isfinite(asym_px):
        return float("nan")
    return lim.bias_per_asymmetry * (max(asym_px, 0.0) + 2.0 * se_px)


def linearity_verdict(r: EdgeCorners, lim: GateLimits,
                      response_declared: bool) -> tuple[str, str, float]:
    """The response rule (module docstring): (linearity, message, widen_px). ``message``
    is the refusal reason (``nonlinear``) or the flag's note (``unverified``), each with
    what helps; ``widen_px`` the radial corner sigma to add (``unverified`` only)."""
    asym, se = marker_asymmetry(r)
    nidx = float(r.noise_index)
    floor = asymmetry_floor(float(np.mean(r.sigma_px)), lim)
    if np.isfinite(asym) and asym - floor > lim.asymmetry_z * se:
        bias = lim.bias_per_asymmetry * asym
        what = ("the declared 'response' of camera.json does not linearise these frames"
                if response_declared else "the output is not linear in light")
        return "nonlinear", (
            f"edge profiles asymmetric about their mid-level by {asym:+.3f} +- {se:.3f} px "
            f"(a linear response gives 0, at most {floor:.3f} at this blur; gamma 2.2 about "
            f"+0.045): {what}, which moves the corners inwards by up to {bias:.2f} px; "
            f"{_HELP_GAMMA}"), 0.0
    if not response_declared and nidx < lim.min_linear_noise_index:
        return "nonlinear", (
            f"pixel noise index {nidx:.2f} < {lim.min_linear_noise_index:g}: the noise falls from "
            f"the black to the white level, which no linear sensor does (its variance is read "
            f"noise plus shot noise); a gamma or LUT compresses the white, or the white print "
            f"saturates; lower the exposure if the white is near the top code, else "
            f"{_HELP_GAMMA}"), 0.0
    # suggestive, not conclusive: flagged and widened, unless camera.json declares the
    # response (a declared response wins over anything short of evidence)
    if not response_declared and np.isfinite(asym) and asym - floor > lim.suggest_z * se:
        widen = unverified_bias_px(asym, se, lim)
        return "unverified", (
            f"{FLAG_UNVERIFIED}: the edge profiles' asymmetry {asym:+.3f} +- {se:.3f} px lies "
            f"{(asym - floor) / se:.1f} standard errors above a linear response's floor "
            f"({floor:.3f} px): a non-linear response is likely but not proven; kept with the "
            f"corner sigma widened by {widen:.2f} px; {_HELP_GAMMA}"), float(widen)
    if response_declared:  # trusted: the noise index is not used
        return "declared", "", 0.0
    if not nidx < lim.min_noise_index:  # NaN (levels too close to tell) passes
        return "linear", "", 0.0
    widen = unverified_bias_px(asym, se, lim)
    if not np.isfinite(widen):
        widen = lim.bias_per_asymmetry * 0.045  # no asymmetry: allow for a gamma-2.2 bias
    return "unverified", (
        f"{FLAG_UNVERIFIED}: the pixel noise does not grow with the signal (noise index "
        f"{nidx:.2f} < {lim.min_noise_index:g}: read-noise limited, or a gamma) and the edge "
        f"profiles ({asym:+.3f} +- {se:.3f} px) cannot rule out a response bias; kept with "
        f"the corner sigma widened by {widen:.2f} px; {_HELP_LINEAR}"), float(widen)


def unverified_summary(observations: list, route: str) -> str:
    """One line for a marker's frames (``MarkerObservation`` s) on ``route`` whose
    linearity stayed unverified: how many, the largest widening and the note of the
    first ('' when none)."""
    gates = [ob.gate for ob in observations if ob.route == route and ob.gate is not None]
    unv = [g for g in gates if g.unverified]
    if not unv:
        return ""
    worst = max(g.widen_px for g in unv)
    return f"{len(unv)} of {len(gates)} frames, corner sigma widened by up to {worst:.2f} px; {unv[0].note}"


def widened_cov(r: EdgeCorners, widen_px: float) -> np.ndarray:
    """The corner covariance (8, 8) px^2 plus a common radial shift of sigma
    ``widen_px`` (the four corners moving together towards or away from their centre, as a
    response bias moves them)."""
    c = np.asarray(r.corners_ideal, float)
    d = c - c.mean(axis=0)
    u = (d / np.linalg.norm(d, axis=1)[:, None]).ravel()
    return np.asarray(r.cov_ideal, float) + widen_px**2 * np.outer(u, u)


def reference_blur(results: list[EdgeCorners], expected_blur_px: float | None = None) -> float:
    """The frame's blur sigma (px): ``expected_blur_px`` when given, else the median of the
    fitted blur of every edge of ``results`` (the markers refined in the frame)."""
    if expected_blur_px is not None:
        return float(expected_blur_px)
    return float(np.median(np.concatenate([r.sigma_px for r in results])))


def edge_gate(r: EdgeCorners, blur_ref_px: float, limits: GateLimits | None = None,
              response_declared: bool = False) -> GateValues:
    """Gate values and verdict of one marker's edge corners against the frame's blur;
    ``response_declared``: camera.json gives the response (the frame was linearised with
    it), which the linearity rule then trusts."""
    lim = limits or GateLimits()
    chi2 = float(np.max(r.chi2_dof))
    ratio = np.asarray(r.sigma_px, float) / blur_ref_px
    blur_ratio = float(np.max(np.maximum(ratio, 1.0 / ratio)))
    coverage = float(np.min(r.coverage))
    level = float(np.max(r.level_chi2_dof))
    reasons = []
    if not chi2 <= lim.max_chi2_dof:
        reasons.append(f"edge-point chi2/dof {chi2:.1f} > {lim.max_chi2_dof:g}")
    if not level <= lim.max_level_chi2_dof:
        reasons.append(f"level-tail chi2/dof {level:.1f} > {lim.max_level_chi2_dof:g}")
    if not blur_ratio <= lim.max_blur_ratio:
        reasons.append(f"edge blur {blur_ratio:.2f}x the frame's ({blur_ref_px:.2f} px)")
    if not coverage >= lim.min_coverage:
        reasons.append(f"edge coverage {coverage:.2f} < {lim.min_coverage:g}")
    linearity, message, widen = linearity_verdict(r, lim, response_declared)
    if linearity == "nonlinear":
        reasons.append(message)
    asym, se = marker_asymmetry(r)
    return GateValues(chi2, blur_ratio, coverage, not reasons, "; ".join(reasons), level,
                      float(r.noise_index), linearity == "nonlinear", asym, se, linearity,
                      widen, message if linearity == "unverified" else "")
