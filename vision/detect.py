"""Coarse-to-fine marker detection on full frames.

1. ``cv2.aruco.ArucoDetector`` (OpenCV 5 API) finds the markers on a reduced copy of the
   frame, reduced by an integer factor f (default: the largest that keeps it at least
   640 px wide, 8 for 5120 x 5120): a stride of f/2 (a view), then ``cv2.resize(...,
   INTER_AREA)`` by 2. The full frame is never filtered. A known marker missing there is
   searched once more at half the reduction.
2. Each marker whose id is in markers.json is refined at full resolution inside thin bands
   along its edges only (vision/corners.py): corners free of the inward bias of sub-pixel
   corner refinement, with their covariance. Ids not in markers.json are reported, not used.
   When the coarse corners are rough against the marker's narrowest border width (a
   steep view foreshortens it), the marker is detected again on a crop at a finer
   reduction first, for better starting corners.
3. The self-consistency gate (vision/gate.py) checks every marker's edge fit against the
   frame (edge-point chi-square, blur, coverage). A marker that fails it, or whose edge
   fit fails, falls back to ``CORNER_REFINE_APRILTAG`` on a crop with the measured bias
   correction (:func:`apriltag_corrected`) and its larger corner sigma
   (``APRILTAG_SIGMA_PX``), route ``apriltag-fallback``; when that fails too it is
   dropped (``failed``, with both reasons). A marker whose edge profiles show a
   non-linear response (the gate's linearity rule: a gamma-encoded frame) is dropped
   without a fallback: no corner method is right there; one whose linearity the evidence
   cannot settle keeps its edge corners with a widened covariance (``gate.linearity``
   ``unverified``, row flag ``noise-unverified``). With a ``response`` in camera.json
   (vision/response.py) the edge fit sees the linearised frame and the rule trusts it.

``refine`` selects the refinement: ``"edges"`` (default, unbiased), ``"subpix"`` (OpenCV's
``CORNER_REFINE_SUBPIX`` run on a full-resolution crop around the marker: the plain
cv2.aruco result, kept as a baseline), ``"apriltag"`` (``CORNER_REFINE_APRILTAG`` on the
crop, slow) or ``"none"`` (coarse corners scaled up).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calib.utils.errors import InputError
from vision.camera import Camera
from vision.corners import RefinementError, local_widths, refine_corners
from vision.gate import (
    ROUTE_APRILTAG,
    ROUTE_EDGE,
    GateLimits,
    GateValues,
    edge_gate,
    reference_blur,
    widened_cov,
)
from vision.markers import MarkerSet

REFINE_METHODS = ("edges", "subpix", "apriltag", "none")
FALLBACKS = ("apriltag", "none")

#: ``CORNER_REFINE_APRILTAG`` corners minus the truth after the -0.5 px convention shift,
#: fitted as ``offset + outward * (unit vector from the marker centre)`` over views at
#: 300-716 mm, 0-68 deg and blur 0.6-1.5 px on the independent renderer
#: (synthetic_images/board_render.py; ``benchmarks/bench_vision_envelope.py --apriltag-bias``
#: prints the fit): residual RMS 0.044 px per coordinate, noise included
APRILTAG_OFFSET_PX = (-0.012, -0.066)
APRILTAG_OUTWARD_PX = 0.066
#: corner sigma (px, each coordinate) given to fallback corners: their error reaches 0.13 px RMS
#: (0.29 px at most) on 59 px markers seen at 60 deg, 0.04-0.08 px on larger ones; with a
#: margin for optics unlike the renderer's Gaussian PSF
APRILTAG_SIGMA_PX = 0.15


@dataclass(frozen=True)
class DetectorSettings:
    """``downscale``: integer reduction for the coarse pass (None = automatic);
    ``refine``: one of ``REFINE_METHODS``; ``column_step``: use every n-th pixel line along
    the edges in the edge fit (1 = all, the default; larger is faster and noisier, not
    biased: 2 saves about a fifth of the edge fit's time -- 5 of 24 ms per marker on the
    paper's camera, far less than reading the frame -- for a 1.4x larger
    single-frame spread, which a read-noise-limited camera cannot afford: 2.4 um of depth
    RMS over 5 frames at 300-600 mm against 1.7 um with every line,
    benchmarks/bench_gate_linearity.py, docs/vision.md "Linear response");
    ``crop_margin_px``: margin of the full-resolution crop for the subpix/apriltag baselines;
    ``fallback``: what a marker that fails the gate gets (``apriltag``: the corrected
    ``CORNER_REFINE_APRILTAG`` corners; ``none``: it is dropped); ``expected_blur_px``: the
    lens's blur sigma for the gate (None: the frame's median edge blur); ``gate``: its
    limits (vision/gate.py); ``allow_colour``: convert colour frames to grey instead of
    flagging them (folder processing, :func:`vision.folder.read_frame`)."""

    downscale: int | None = None
    refine: str = "edges"
    column_step: int = 1
    crop_margin_px: int = 40
    fallback: str = "apriltag"
    expected_blur_px: float | None = None
    gate: GateLimits = GateLimits()
    allow_colour: bool = False

    def __post_init__(self):
        if self.refine not in REFINE_METHODS:
            raise InputError(f"unknown corner refinement '{self.refine}' (expected one of "
                             f"{', '.join(REFINE_METHODS)})")
        if self.fallback not in FALLBACKS:
            raise InputError(f"unknown fallback '{self.fallback}' (expected one of "
                             f"{', '.join(FALLBACKS)})")
        if self.downscale is not None and int(self.downscale) < 1:
            raise InputError("downscale must be a positive integer")


@dataclass(frozen=True)
class MarkerObservation:
    """One marker in one frame. ``corners_px`` (4, 2) distorted pixels (OpenCV convention,
    TL TR BR BL), ``corners_ideal`` (4, 2) undistorted pixels, ``cov_ideal`` (8, 8) px^2 or
    None (methods without an error model), ``coarse_px`` (4, 2) the coarse corners,
    ``blur_px`` mean fitted edge blur (sigma) or NaN; ``route`` where the corners came from
    (``edge``, ``apriltag-fallback``, or the ``method`` of a baseline); ``gate`` the gate's
    values of the edge fit (None when there was no edge fit); ``fallback_reason`` why the
    edge corners were not used ('' on the edge route)."""

    marker_id: int
    corners_px: np.ndarray
    corners_ideal: np.ndarray
    cov_ideal: np.ndarray | None
    coarse_px: np.ndarray
    blur_px: float = float("nan")
    method: str = "edges"
    point_ids: tuple | None = None  # charuco: ids of the chessboard corners in corners_px
    route: str = ROUTE_EDGE
    gate: GateValues | None = None
    fallback_reason: str = ""


@dataclass(frozen=True)
class FrameDetections:
    """Markers of one frame: ``observations`` by id (known ids only), ``unknown_ids``
    (detected ids that are not in markers.json), ``failed`` id -> reason (a known marker was
    seen but its refinement failed), ``duplicate_ids`` (a known id seen twice: not used)."""

    observations: dict = field(default_factory=dict)
    unknown_ids: tuple = ()
    failed: dict = field(default_factory=dict)
    duplicate_ids: tuple = ()


def auto_downscale(width: int, height: int, min_size_px: int = 640) -> int:
    """Largest integer factor keeping the reduced image at least ``min_size_px`` on its
    shorter side (1 for small images)."""
    return max(1, int(min(width, height) // min_size_px))


def apriltag_corrected(corners_px: np.ndarray) -> np.ndarray:
    """OpenCV's ``CORNER_REFINE_APRILTAG`` corners (4, 2) in OpenCV's pixel convention:
    -0.5 px (its corners come in the pixel-corner convention), then the measured bias
    (``APRILTAG_OFFSET_PX``, and ``APRILTAG_OUTWARD_PX`` away from the marker centre)
    removed."""
    c = np.asarray(corners_px, float).reshape(4, 2) - 0.5 - np.asarray(APRILTAG_OFFSET_PX)
    d = c - c.mean(axis=0)
    return c - APRILTAG_OUTWARD_PX * d / np.linalg.norm(d, axis=1)[:, None]


def to_uint8(image: np.ndarray) -> np.ndarray:
    """8-bit copy of a grey image for the detector (16-bit: scaled by its maximum)."""
    if image.dtype == np.uint8:
        return image
    img = image.astype(np.float32)
    top = float(img.max()) if img.size else 1.0
    return np.clip(img * (255.0 / max(top, 1e-12)), 0, 255).astype(np.uint8)


class MarkerDetector:
    """Detector for the markers of ``markers`` in frames of ``camera``.

    The detector keeps OpenCV objects: build one per process (it is cheap) rather than
    pickling it.
    """

    def __init__(self, camera: Camera, markers: MarkerSet, settings: DetectorSettings | None = None):
        import cv2

        self.camera = camera
        self.markers = markers
        self.settings = settings or DetectorSettings()
        self._dictionary = markers.cv_dictionary()
        self._boards = {}
        if markers.family == "charuco":
            for m in markers.markers:
                board = markers.charuco_board(m)
                self._boards[m.id] = (board, cv2.aruco.CharucoDetector(board),
                                      {int(i) for i in np.asarray(board.getIds()).ravel()})
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
        # a marker a few reduced pixels from the border is still a marker: the refinement at
        # full resolution decides whether its edges are usable (default 3 px lost markers
        # ~25 full-resolution px inside the frame)
        params.minDistanceToBorder = 0
        self._coarse = cv2.aruco.ArucoDetector(self._dictionary, params)
        self.downscale = (int(self.settings.downscale) if self.settings.downscale
                          else auto_downscale(camera.width, camera.height))
        self._cells = {m.id: self._dictionary.markerSize + 2 for m in markers.markers}

    def _coarse_at(self, img8: np.ndarray, f: int) -> tuple[list[np.ndarray], list[int]]:
        import cv2

        # pre-stride by p (a view, no copy), then INTER_AREA by f / p: ~10x faster than
        # INTER_AREA by f on 26 Mpx, and the blurred marker edges survive the stride
        p = f // 2 if f >= 4 and f % 2 == 0 else 1
        if f > 1:
            view = img8[::p, ::p] if p > 1 else img8
            vh, vw = view.shape[:2]
            a = f // p
            small = cv2.resize(view, (vw // a, vh // a), interpolation=cv2.INTER_AREA)
            sx, sy = vw / (vw // a), vh / (vh // a)
        else:
            small, sx, sy = img8, 1.0, 1.0
        corners, ids, _ = self._coarse.detectMarkers(small)
        if ids is None:
            return [], []
        out = []
        for c in corners:
            c = np.asarray(c, float).reshape(4, 2)
            # small pixel centre -> view pixel -> full-resolution pixel (centres at integers)
            u = ((c[:, 0] + 0.5) * sx - 0.5) * p
            v = ((c[:, 1] + 0.5) * sy - 0.5) * p
            out.append(np.column_stack([u, v]))
        return out, [int(i) for i in np.asarray(ids).ravel()]

    def coarse(self, image: np.ndarray) -> tuple[list[np.ndarray], list[int]]:
        """Coarse corners (list of (4, 2), full-resolution distorted px) and ids.

        When a known marker is missing at the reduction ``downscale`` (small or steeply
        tilted in the reduced image), the frame is searched once more at half that
        reduction and the markers found only there are added."""
        img8 = to_uint8(image)
        corners, ids = self._coarse_at(img8, self.downscale)
        known = {m.id for m in self.markers.markers}
        if self.downscale > 1 and not known <= set(ids):
            c2, i2 = self._coarse_at(img8, max(1, self.downscale // 2))
            for c, i in zip(c2, i2):
                if i not in ids:
                    corners.append(c)
                    ids.append(i)
        return corners, ids

    def detect(self, image: np.ndarray) -> FrameDetections:
        """Detect and refine the markers of one grey frame (H, W) of the camera's size."""
        if image.ndim != 2:
            raise InputError(f"expected a grey image, got shape {image.shape}")
        if self._boards:
            return self._detect_charuco(image)
        coarse, ids = self.coarse(image)
        known = {m.id for m in self.markers.markers}
        unknown = sorted({i for i in ids if i not in known})
        counts = {i: ids.count(i) for i in set(ids)}
        dup = sorted(i for i in known if counts.get(i, 0) > 1)
        todo = [(c, i) for c, i in zip(coarse, ids) if i in known and i not in dup]
        if self.settings.refine == "edges":
            obs, failed = self._refine_edges(image, todo)
        else:
            obs, failed = {}, {}
            for c, i in todo:
                try:
                    obs[i] = self._refine(image, c, i)
                except RefinementError as e:
                    failed[i] = str(e)
        return FrameDetections(obs, tuple(unknown), failed, tuple(dup))

    def _refine_edges(self, image: np.ndarray, todo: list) -> tuple[dict, dict]:
        """Edge corners of the markers ``todo`` [(coarse (4, 2), id)], the gate against the
        frame's blur, and the fallback of those that fail; returns (observations, failed).
        With a ``response`` in camera.json the edge fit sees the linearised frame
        (vision/response.py); the coarse pass and the fallback see the frame as it is."""
        fits, why = {}, {}
        linear = image
        if todo and self.camera.response is not None:  # the edge fit needs a linear signal
            linear = self.camera.response.linearise(image)
        for c, i in todo:
            start, f = self._start_corners(image, c, i)
            side = np.mean(np.linalg.norm(start - np.roll(start, -1, axis=0), axis=1))
            try:
                fits[i] = (c, refine_corners(linear, self.camera, start,
                                             cell_px=side / self._cells[i],
                                             first_half_width_px=max(6.0, 1.5 * f),
                                             column_step=self.settings.column_step))
            except RefinementError as e:
                why[i] = (c, f"edge fit: {e}", None)
        if fits:
            blur = reference_blur([r for _, r in fits.values()], self.settings.expected_blur_px)
        obs, failed = {}, {}
        declared = self.camera.response is not None
        for i, (c, r) in fits.items():
            g = edge_gate(r, blur, self.settings.gate, declared)
            if g.ok:  # inconclusive linearity: kept, its covariance widened (vision/gate.py)
                cov = widened_cov(r, g.widen_px) if g.unverified else r.cov_ideal
                obs[i] = MarkerObservation(i, r.corners_px, r.corners_ideal, cov, c,
                                           float(np.mean(r.sigma_px)), "edges", gate=g)
            elif g.nonlinear:  # no corner method is right on this frame: no fallback
                failed[i] = f"gate: {g.reason}; not refined by any other method"
            else:
                why[i] = (c, f"gate: {g.reason}", g)
        for i, (c, reason, g) in why.items():
            try:
                obs[i] = self._fallback(image, c, i, reason, g)
            except RefinementError as e:
                failed[i] = f"{reason}; {e}"
        return obs, failed

    def _start_corners(self, image: np.ndarray, coarse: np.ndarray, marker_id: int):
        """Starting corners for the edge fit and the reduction they come from: the coarse
        corners (about ``downscale`` px off), or -- when that is rough against the narrowest
        border width across an edge (below 6 reduced px) -- the marker found again on a crop
        at a reduction of a sixth of that width."""
        f = self.downscale
        try:
            width = float(local_widths(coarse, self._cells[marker_id]).min())
        except Exception:  # degenerate coarse quadrilateral: the edge fit will say why
            return coarse, f
        if f == 1 or width >= 6 * f:
            return coarse, f
        f2 = max(1, int(width // 6))
        try:
            return self._crop_detect(image, coarse, marker_id, "none", f2), f2
        except RefinementError:
            return coarse, f

    def _fallback(self, image, coarse, marker_id, reason, gate) -> MarkerObservation:
        """The corrected ``CORNER_REFINE_APRILTAG`` corners of a marker whose edge corners
        are not trusted (raises :class:`RefinementError` when there are none)."""
        if self.settings.fallback == "none":
            raise RefinementError("no fallback (dropped)")
        px = apriltag_corrected(self._crop_detect(image, coarse, marker_id, "apriltag"))
        ideal = self.camera.undistort_pixels(px) if self.camera.has_distortion else px
        return MarkerObservation(marker_id, px, ideal, np.eye(8) * APRILTAG_SIGMA_PX**2, coarse,
                                 float("nan"), ROUTE_APRILTAG, route=ROUTE_APRILTAG, gate=gate,
                                 fallback_reason=reason)

    def _refine(self, image: np.ndarray, coarse: np.ndarray, marker_id: int) -> MarkerObservation:
        method = self.settings.refine
        cam = self.camera
        if method == "none":
            px = coarse
        else:
            px = self._opencv_refine(image, coarse, marker_id, method)
        ideal = cam.undistort_pixels(px) if cam.has_distortion else px
        return MarkerObservation(marker_id, px, ideal, None, coarse, float("nan"), method,
                                 route=method)

    def _opencv_refine(self, image, coarse, marker_id, method) -> np.ndarray:
        """Plain OpenCV corners (``subpix`` or ``apriltag`` refinement, OpenCV's pixel
        convention as it returns them) of the marker found again in a full-resolution crop."""
        return self._crop_detect(image, coarse, marker_id, method)

    def _crop_detect(self, image, coarse, marker_id, method: str, reduce: int = 1) -> np.ndarray:
        """Corners (4, 2) full-resolution px of ``marker_id`` detected again in a crop about
        ``coarse`` reduced ``reduce`` times (``INTER_AREA``), with OpenCV's corner refinement
        ``method`` (``subpix``, ``apriltag`` or ``none``)."""
        import cv2

        m = self.settings.crop_margin_px + 4 * self.downscale
        H, W = image.shape
        x0 = max(int(np.floor(coarse[:, 0].min())) - m, 0)
        y0 = max(int(np.floor(coarse[:, 1].min())) - m, 0)
        x1 = min(int(np.ceil(coarse[:, 0].max())) + m + 1, W)
        y1 = min(int(np.ceil(coarse[:, 1].max())) + m + 1, H)
        crop = to_uint8(np.ascontiguousarray(image[y0:y1, x0:x1]))
        sx = sy = 1.0
        if reduce > 1:
            h, w = crop.shape
            crop = cv2.resize(crop, (w // reduce, h // reduce), interpolation=cv2.INTER_AREA)
            sx, sy = w / crop.shape[1], h / crop.shape[0]
        params = cv2.aruco.DetectorParameters()
        params.minDistanceToBorder = 0
        params.cornerRefinementMethod = {"subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
                                         "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
                                         "none": cv2.aruco.CORNER_REFINE_NONE}[method]
        det = cv2.aruco.ArucoDetector(self._dictionary, params)
        corners, ids, _ = det.detectMarkers(crop)
        if ids is not None:
            for c, i in zip(corners, np.asarray(ids).ravel()):
                if int(i) == marker_id:
                    c = np.asarray(c, float).reshape(4, 2)
                    return np.column_stack([(c[:, 0] + 0.5) * sx - 0.5 + x0,
                                            (c[:, 1] + 0.5) * sy - 0.5 + y0])
        raise RefinementError(f"{method}: marker {marker_id} not found again in its crop")

    # ------------------------------------------------------------------ charuco boards

    def _charuco_coarse(self, img8: np.ndarray, f: int):
        import cv2

        p = f // 2 if f >= 4 and f % 2 == 0 else 1
        view = img8[::p, ::p] if p > 1 else img8
        a = max(f // p, 1)
        vh, vw = view.shape[:2]
        small = cv2.resize(view, (vw // a, vh // a), interpolation=cv2.INTER_AREA) if a > 1 else view
        sx, sy = vw / small.shape[1], vh / small.shape[0]
        found, seen_ids = {}, set()
        for bid, (_, det, _) in self._boards.items():
            cc, ci, mc, mi = det.detectBoard(small)
            if mi is not None:
                seen_ids |= {int(i) for i in np.asarray(mi).ravel()}
            if ci is None or len(ci) < 4:
                continue
            c = np.asarray(cc, float).reshape(-1, 2)
            u = ((c[:, 0] + 0.5) * sx - 0.5) * p
            v = ((c[:, 1] + 0.5) * sy - 0.5) * p
            found[bid] = (np.column_stack([u, v]), np.asarray(ci).ravel().astype(int))
        return found, seen_ids

    def _detect_charuco(self, image: np.ndarray) -> FrameDetections:
        """ChArUco boards: coarse board detection on the reduced image (``CharucoDetector``),
        then ``cv2.cornerSubPix`` on a small full-resolution crop around each chessboard
        corner (a saddle point is symmetric, so its sub-pixel estimate carries no inward
        bias); the corner sigma comes from a homography fit of the corners."""
        import cv2

        img8 = to_uint8(image)
        found, seen = self._charuco_coarse(img8, self.downscale)
        if self.downscale > 1 and len(found) < len(self._boards):
            f2, s2 = self._charuco_coarse(img8, max(1, self.downscale // 2))
            seen |= s2
            for k, v in f2.items():
                found.setdefault(k, v)
        all_board_ids = set().union(*(b[2] for b in self._boards.values()))
        unknown = tuple(sorted(seen - all_board_ids))
        obs, failed = {}, {}
        H, W = image.shape
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
        for bid, (uv, ids) in found.items():
            board = self._boards[bid][0]
            P = np.asarray(board.getChessboardCorners(), float).reshape(-1, 3)[ids, :2]
            # square size in pixels from the coarse corners -> search window
            Hm, _ = cv2.findHomography(P, uv)
            if Hm is None:
                failed[bid] = "charuco: degenerate corner set"
                continue
            sq = board.getSquareLength()
            q = cv2.perspectiveTransform(P[:1].reshape(1, 1, 2) + [[[sq, 0.0]]], Hm).ravel()
            sq_px = float(np.linalg.norm(q - uv[0]))
            # the window must stay inside the white margin around the board's ArUco markers
            margin_px = 0.5 * sq_px * (1.0 - board.getMarkerLength() / sq)
            win = int(np.clip(0.8 * margin_px, 2, 12))
            ref = []
            keep = []
            for j, (u, v) in enumerate(uv):
                x0, y0 = int(round(u)) - win - 4, int(round(v)) - win - 4
                x1, y1 = x0 + 2 * win + 9, y0 + 2 * win + 9
                if x0 < 0 or y0 < 0 or x1 > W or y1 > H:
                    continue
                crop = np.ascontiguousarray(image[y0:y1, x0:x1], dtype=np.float32)
                pt = np.array([[[u - x0, v - y0]]], np.float32)
                cv2.cornerSubPix(crop, pt, (win, win), (-1, -1), crit)
                ref.append(pt.ravel().astype(float) + [x0, y0])
                keep.append(j)
            if len(keep) < 4:
                failed[bid] = "charuco: fewer than 4 corners inside the image"
                continue
            px = np.array(ref)
            pid = ids[keep]
            ideal = self.camera.undistort_pixels(px) if self.camera.has_distortion else px
            n = len(pid)
            cov = None
            if n >= 6:
                Xb = np.asarray(board.getChessboardCorners(), float).reshape(-1, 3)[pid, :2]
                Hh, _ = cv2.findHomography(Xb, ideal)
                r = cv2.perspectiveTransform(Xb.reshape(-1, 1, 2), Hh).reshape(-1, 2) - ideal
                s2 = max(float((r * r).sum()) / (2 * n - 8), 1e-8)
                cov = np.eye(2 * n) * s2
            obs[bid] = MarkerObservation(bid, px, ideal, cov, uv[keep], float("nan"),
                                         "charuco-subpix", tuple(int(i) for i in pid),
                                         route="charuco-subpix")
        return FrameDetections(obs, unknown, failed, ())
