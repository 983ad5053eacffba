"""Camera intrinsics from a folder of board images (``elastocal intrinsics``).

Steps per frame (any names and order; 8/16-bit grey or colour, colour is converted to grey):

1. Detection with OpenCV on a reduced copy for large frames: ``cv2.aruco.CharucoDetector``
   (ChArUco) or ``cv2.findChessboardCornersSB`` (chessboard; where it fails, the classic
   ``cv2.findChessboardCorners``), corners scaled back. A ChArUco corner needs one of its two
   markers in view (``CHARUCO_MIN_MARKERS``; OpenCV's default wants both): the two are
   diagonally opposite across the corner, so with both required no corner within about
   1.2 marker sizes of an image corner can be found -- on issue 19.5's renders the nearest
   detected corners stayed 350-800 px from the image corners of a 5120-px frame although
   the board reached 50-130 px from them, and the distortion was extrapolated there
   (benchmarks/bench_intrinsics.py --reach-corners). Steps 2-3 check every corner.
2. ``cv2.cornerSubPix`` at full resolution (a window inside the corner's quiet square).
3. Our unbiased X-corner fit (vision/xcorner.py) from there; corners it cannot fit are
   dropped. Both corner sets are kept: the calibration is also run on the cornerSubPix
   corners to say by how much the fit changes the result (``refinement`` in camera.json).

Then :func:`vision.bundle.bundle_adjust` (OpenCV start, robust + plain bundle, covariance);
frames whose reprojection RMS is an outlier (median/MAD) are dropped with a warning and
the bundle is run again; the projection uncertainty map comes from the covariance. OpenCV's
flags (fixed aspect ratio, fixed principal point, zero tangential distortion) hold in the
start and the bundle (:class:`vision.bundle.Constraints`). The lens's misfit to the model
(vision/misfit.py: the difference to a richer model) is carried into the reported sigmas
and the map when it is significant.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calib.utils.errors import InputError
from calib.utils.fileio import atomic_write_bytes, atomic_write_json
from vision.board import Board
from vision.bundle import (
    MODELS,
    NO_CONSTRAINTS,
    BundleResult,
    Constraints,
    Observations,
    bundle_adjust,
    default_principal_point,
    flag_outlier_frames,
    projection_uncertainty,
)
from vision.camera import Camera
from vision.misfit import Misfit, assess_misfit, misfit_projection_map
from vision.xcorner import fit_xcorners

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".jpg", ".jpeg", ".bmp", ".pgm", ".ppm")
MIN_FRAMES = 4
MIN_CORNERS = 8
DETECT_MAX_SIDE = 1800  # px: frames larger than this are detected on a reduced copy
CHARUCO_MIN_MARKERS = 1  # markers beside a ChArUco corner that must be found (OpenCV: 2)


@dataclass(frozen=True)
class FrameCorners:
    """Corners of one frame: ``ids`` (k,), ``uv_subpix`` (k, 2) after cv2.cornerSubPix,
    ``uv`` (k, 2) after the X-corner fit (OpenCV pixel convention), ``n_detected``."""

    name: str
    ids: np.ndarray
    uv_subpix: np.ndarray
    uv: np.ndarray
    n_detected: int


# --------------------------------------------------------------------------- images


def list_images(images_dir) -> list[Path]:
    d = Path(images_dir)
    if not d.is_dir():
        raise InputError("image folder not found", path=d)
    files = sorted(p for p in d.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise InputError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in the folder", path=d)
    return files


def read_frame(path) -> np.ndarray:
    """Grey image (H, W) in its own type (uint8 or uint16; colour is converted to grey)."""
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None or img.size == 0:
        raise InputError("unreadable image", path=path)
    if img.dtype not in (np.uint8, np.uint16):
        raise InputError(f"unsupported pixel type {img.dtype} (8- or 16-bit expected)", path=path)
    if img.ndim == 3:
        if img.shape[2] == 4:
            img = img[:, :, :3]
        log.info("%s: colour image converted to grey", Path(path).name)
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    return img


def read_grey(path) -> np.ndarray:
    """Grey image (H, W) as float32 grey levels of its own bit depth (8 or 16 bit)."""
    return read_frame(path).astype(np.float32)


def _to_uint8(img: np.ndarray) -> np.ndarray:
    hi = float(np.percentile(img[::7, ::7], 99.9)) or 1.0
    return np.clip(img * (255.0 / hi), 0, 255).astype(np.uint8)


# --------------------------------------------------------------------------- detection


def _reduced(img8: np.ndarray):
    import cv2

    f = max(1, int(np.ceil(max(img8.shape) / DETECT_MAX_SIDE)))
    if f == 1:
        return img8, 1.0, 1.0
    h, w = img8.shape[0] // f, img8.shape[1] // f
    small = cv2.resize(img8[:h * f, :w * f], (w, h), interpolation=cv2.INTER_AREA)
    return small, float(f), float(f)


def find_chessboard(img8: np.ndarray, board: Board) -> np.ndarray | None:
    """Inner corners (n, 2) px of a chessboard, row by row, or None: ``cv2.findChessboardCornersSB``
    first, then the classic ``cv2.findChessboardCorners`` (quad-based: it finds boards the
    SB detector misses, e.g. OpenCV's own samples left04 and left05 under strong
    distortion); its corners are coarse, :func:`frame_corners` refines both the same way."""
    import cv2

    size = (board.inner_x, board.inner_y)
    ok, cc = cv2.findChessboardCornersSB(img8, size,
                                         cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE)
    if not ok:
        ok, cc = cv2.findChessboardCorners(img8, size, cv2.CALIB_CB_ADAPTIVE_THRESH
                                           | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if ok:
            log.debug("chessboard found by cv2.findChessboardCorners (the SB detector missed it)")
    if not ok or cc is None or len(cc) != board.n_corners:
        return None
    return cc.reshape(-1, 2).astype(float)


def detect_board(image: np.ndarray, board: Board) -> tuple[np.ndarray, np.ndarray]:
    """Coarse inner corners of the board: ids (k,) and pixels (k, 2) (full resolution,
    OpenCV convention); empty arrays when the board is not found."""
    import cv2

    img8 = _to_uint8(image) if image.dtype != np.uint8 else image
    small, fx, fy = _reduced(img8)
    if board.type == "charuco":
        params = cv2.aruco.CharucoParameters()
        params.minMarkers = CHARUCO_MIN_MARKERS
        det = cv2.aruco.CharucoDetector(board.cv_board(), params)
        cc, ci, _, _ = det.detectBoard(small)
        if ci is None or len(ci) == 0:
            return np.zeros(0, int), np.zeros((0, 2))
        ids, uv = ci.ravel().astype(int), cc.reshape(-1, 2).astype(float)
    else:
        cc = find_chessboard(small, board)
        if cc is None:
            return np.zeros(0, int), np.zeros((0, 2))
        uv = cc
        ids = np.arange(len(uv))
    uv = (uv + 0.5) * [fx, fy] - 0.5
    return ids, uv


def local_board_maps(obj_xy_mm: np.ndarray, uv_px: np.ndarray) -> np.ndarray:
    """Local board-to-image maps (k, 2, 2) px/mm at each corner from the frame's homography
    (column j: image displacement per mm along board axis j)."""
    import cv2

    H, _ = cv2.findHomography(obj_xy_mm, uv_px, 0)
    if H is None:
        raise ValueError("degenerate corner set")
    X = np.c_[obj_xy_mm, np.ones(len(obj_xy_mm))] @ H.T
    w = X[:, 2:]
    uv = X[:, :2] / w
    return np.stack([(H[:2, 0][None] - uv * H[2, 0]) / w, (H[:2, 1][None] - uv * H[2, 1]) / w],
                    axis=2)


def refine_subpix(image: np.ndarray, uv: np.ndarray, A: np.ndarray, board: Board) -> np.ndarray:
    """``cv2.cornerSubPix`` with a window inside every corner's quiet square."""
    import cv2

    mm_per_px = np.linalg.norm(np.linalg.inv(A), ord=2, axis=(1, 2))
    quiet_px = board.quiet_mm / np.max(mm_per_px)
    win = int(np.clip(np.floor(0.7 * quiet_px), 2, 10))
    pts = uv.astype(np.float32).reshape(-1, 1, 2).copy()
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
    img = image if image.dtype in (np.uint8, np.float32) else image.astype(np.float32)
    cv2.cornerSubPix(np.ascontiguousarray(img), pts, (win, win), (-1, -1), crit)
    return pts.reshape(-1, 2).astype(float)


def frame_corners(name: str, image: np.ndarray, board: Board) -> FrameCorners | None:
    """Detection, cornerSubPix and the X-corner fit of one frame (None: board not found).
    ``image`` (H, W) grey levels, any type; an 8-bit one is used as it is (no full-frame
    conversion: only the corners' windows are read)."""
    ids, uv0 = detect_board(image, board)
    if len(ids) < MIN_CORNERS:
        return None
    obj = board.corners_mm()[ids, :2]
    try:
        A = local_board_maps(obj, uv0)
        uv_sp = refine_subpix(image, uv0, A, board)
        A = local_board_maps(obj, uv_sp)
    except (ValueError, np.linalg.LinAlgError):
        return None
    fit = fit_xcorners(image, uv_sp, A, board.quiet_mm)
    keep = fit.ok
    if keep.sum() < MIN_CORNERS:
        return None
    return FrameCorners(name, ids[keep], uv_sp[keep], fit.uv[keep], len(ids))


# --------------------------------------------------------------------------- result


@dataclass(frozen=True)
class FrameReport:
    name: str
    n_corners: int
    rms_px: float | None
    status: str  # "used", "outlier", "no board"


@dataclass(frozen=True)
class IntrinsicsResult:
    """Calibrated camera and its quality. ``camera`` (vision Camera), ``std`` {name: 1-sigma}
    (px for fx..cy, unitless for distortion; the lens's misfit to the model included, see
    vision/misfit.py), ``cov`` (p, p) the same covariance, ``bundle``
    (:class:`vision.bundle.BundleResult`, whose ``cov`` is the noise-only one), ``frames``
    (per input frame), ``uncertainty`` (u, v, worst-direction px map, misfit included),
    ``refinement`` (the same calibration on the cornerSubPix corners, and the corner
    shift), ``board``, ``constraints`` (OpenCV's flags), ``misfit``
    (:class:`vision.misfit.Misfit` or None when not assessed), ``noise_uncertainty`` (the
    noise-only map)."""

    camera: Camera
    model: str
    std: dict
    bundle: BundleResult
    frames: tuple
    uncertainty: tuple
    refinement: dict
    board: Board
    notes: tuple = field(default_factory=tuple)
    constraints: Constraints = NO_CONSTRAINTS
    cov: np.ndarray | None = None
    misfit: Misfit | None = None
    noise_uncertainty: tuple | None = None

    @property
    def reprojection_rms_px(self) -> float:
        return self.bundle.rms_px

    def uncertainty_summary(self) -> dict:
        u, v, s = self.uncertainty
        out = {"max_px": float(s.max()), "centre_px": float(s[len(v) // 2, len(u) // 2]),
               "corners_px": [float(s[0, 0]), float(s[0, -1]), float(s[-1, -1]), float(s[-1, 0])],
               "grid": len(u), "direction": "worst",
               "includes_misfit": bool(self.misfit is not None and self.misfit.significant)}
        if self.noise_uncertainty is not None:
            out["noise_only_max_px"] = float(self.noise_uncertainty[2].max())
        return out

    def uncertainty_map(self) -> dict:
        """The projection 1-sigma map (px, worst direction) on its grid, for camera.json."""
        u, v, s = self.uncertainty
        return {"u_px": [round(float(x), 3) for x in u], "v_px": [round(float(x), 3) for x in v],
                "sigma_px": [[round(float(x), 5) for x in row] for row in s],
                "indexing": "sigma_px[i][j] at (u_px[j], v_px[i]); the ray through the pixel "
                            "held fixed in the camera frame"}

    def to_dict(self) -> dict:
        d = self.camera.to_dict()
        d.update({
            "distortion_model": self.model,
            "std": {k: float(v) for k, v in self.std.items()},
            "reprojection_rms_px": self.bundle.rms_px,
            "residual_sigma_px": self.bundle.sigma_px,
            "n_points": self.bundle.n_points, "point_outliers": self.bundle.point_outliers,
            "frames_used": [f.name for f in self.frames if f.status == "used"],
            "frames_flagged": {f.name: f.status for f in self.frames if f.status != "used"},
            "frame_rms_px": {f.name: f.rms_px for f in self.frames if f.rms_px is not None},
            "projection_uncertainty": self.uncertainty_summary(),
            "projection_uncertainty_map": self.uncertainty_map(),
            "model_misfit": None if self.misfit is None else self.misfit.to_dict(self.bundle.names),
            "corner_refinement": self.refinement,
            "board": self.board.to_dict(),
            "flags": self.constraints.to_dict(),
            "fixed_parameters": list(self.constraints.fixed_names(self.model)),
        })
        return d

    def save(self, path) -> None:
        atomic_write_json(path, self.to_dict())

    def plot(self, path) -> None:
        """PNG: the projection uncertainty map and the per-frame reprojection RMS."""
        plot_result(self, path)


def _camera_from(bundle: BundleResult, width: int, height: int) -> Camera:
    fx, fy, cx, cy = bundle.params[:4]
    n = {0: 5, 5: 5, 8: 8, 12: 12}[MODELS[bundle.model]]
    return Camera(int(width), int(height), float(fx), float(fy), float(cx), float(cy),
                  tuple(float(x) for x in bundle.dist[:n]))


def _observations(frames, board: Board, use_subpix: bool = False) -> Observations:
    P = board.corners_mm()
    return Observations(tuple(f.name for f in frames), tuple(P[f.ids] for f in frames),
                        tuple(f.uv_subpix if use_subpix else f.uv for f in frames))


def make_constraints(image_size: tuple, fix_aspect_ratio=None, fix_principal_point=None,
                     zero_tangent_dist: bool = False) -> Constraints:
    """OpenCV's flags as :class:`vision.bundle.Constraints`. ``fix_aspect_ratio``: None/False
    (free), True (fx / fy = 1, as OpenCV's sample) or the ratio fx / fy; ``fix_principal_point``:
    None/False, True (the image centre, as OpenCV) or (cx, cy) px; ``zero_tangent_dist``:
    p1 = p2 = 0."""
    a = None
    if fix_aspect_ratio is not None and fix_aspect_ratio is not False:
        a = 1.0 if fix_aspect_ratio is True else float(fix_aspect_ratio)
        if not (np.isfinite(a) and 0.2 < a < 5.0):
            raise InputError(f"--fix-aspect-ratio must be a ratio fx/fy in (0.2, 5), got {a}")
    pp = None
    if fix_principal_point is not None and fix_principal_point is not False:
        pp = (default_principal_point(image_size) if fix_principal_point is True
              else tuple(float(v) for v in fix_principal_point))
        w, h = image_size
        if len(pp) != 2 or not all(np.isfinite(pp)) or not (0 <= pp[0] <= w - 1 and 0 <= pp[1] <= h - 1):
            raise InputError(f"--fix-principal-point {pp} is not inside the {w}x{h} image")
    return Constraints(a, pp, bool(zero_tangent_dist))


def calibrate_from_corners(frames: list[FrameCorners], board: Board, image_size: tuple,
                           model: str = "brown", missing=(), fix_aspect_ratio=None,
                           fix_principal_point=None, zero_tangent_dist: bool = False,
                           misfit: bool = True) -> IntrinsicsResult:
    """Calibration from refined corners (see :func:`calibrate_intrinsics`). ``misfit``:
    assess the lens's misfit to the model and carry it in the sigmas and the map
    (vision/misfit.py; False: the noise-only covariance, as before)."""
    if model not in MODELS:
        raise InputError(f"unknown --model {model!r} (one of {', '.join(MODELS)})")
    cons = make_constraints(image_size, fix_aspect_ratio, fix_principal_point, zero_tangent_dist)
    if cons.zero_tangential and MODELS[model] < 4:
        cons = Constraints(cons.aspect_ratio, cons.principal_point, False)  # pinhole: none
    if len(frames) < MIN_FRAMES:
        raise InputError(f"only {len(frames)} frame(s) with a detected board (need {MIN_FRAMES})")
    frames = list(frames)
    bundle = bundle_adjust(_observations(frames, board), image_size, model, constraints=cons)
    rms = bundle.frame_rms_px()
    flagged = flag_outlier_frames(rms)
    notes = []
    if flagged.any():
        names = [f.name for f, b in zip(frames, flagged) if b]
        notes.append(f"outlier frames dropped: {', '.join(names)}")
        log.warning("intrinsics: outlier frame(s) dropped (reprojection RMS %s px vs median "
                    "%.3f px): %s", ", ".join(f"{r:.3f}" for r in rms[flagged]),
                    float(np.median(rms)), ", ".join(names))
        kept = [f for f, b in zip(frames, flagged) if not b]
        if len(kept) < MIN_FRAMES:
            raise InputError(f"only {len(kept)} frame(s) left after dropping outliers")
        bundle = bundle_adjust(_observations(kept, board), image_size, model, constraints=cons)
    kept = [f for f, b in zip(frames, flagged) if not b]
    rms[~flagged] = bundle.frame_rms_px()  # kept frames: RMS in the final bundle
    reports = [FrameReport(f.name, len(f.ids), float(r), "outlier" if b else "used")
               for f, r, b in zip(frames, rms, flagged)]
    reports += [FrameReport(n, 0, None, "no board") for n in missing]
    sub = bundle_adjust(_observations(kept, board, use_subpix=True), image_size, model,
                        constraints=cons)
    shift = np.concatenate([np.linalg.norm(f.uv - f.uv_subpix, axis=1) for f in kept])
    refinement = {"method": "x-corner fit (vision/xcorner.py) after cv2.cornerSubPix",
                  "reprojection_rms_px": bundle.rms_px, "subpix_reprojection_rms_px": sub.rms_px,
                  "median_shift_px": float(np.median(shift)), "max_shift_px": float(shift.max()),
                  "subpix_params": dict(zip(sub.names, map(float, sub.params)))}
    cam = _camera_from(bundle, *image_size)
    noise_map = projection_uncertainty(bundle, *image_size)
    cov, unc, mf = bundle.cov, noise_map, None
    if misfit:
        try:
            mf = assess_misfit(_observations(kept, board), bundle, cons)
        except (ValueError, np.linalg.LinAlgError) as e:  # too few points for the richer fit
            log.warning("intrinsics: the model misfit could not be assessed (%s)", e)
            notes.append("model misfit not assessed: sigmas are noise-only")
        if mf is not None and mf.significant:
            cov = mf.cov
            unc = (noise_map[0], noise_map[1], misfit_projection_map(bundle, mf, *noise_map[:2]))
            notes.append(f"the lens departs from the {model} model (a richer model lowers the "
                         f"reprojection RMS from {mf.rms_px:.4f} to {mf.rich_rms_px:.4f} px, p = "
                         f"{mf.p_value:.1g}): sigmas and the projection map include the misfit")
    std = dict(zip(bundle.names, np.sqrt(np.clip(np.diag(cov), 0, None))))
    return IntrinsicsResult(cam, model, std, bundle, tuple(sorted(reports, key=lambda r: r.name)),
                            unc, refinement, board, tuple(notes), cons, cov, mf, noise_map)


def calibrate_frames(images, board: Board, model: str = "brown", **flags) -> IntrinsicsResult:
    """Calibrate from ``images``: an iterable of ``(name, image)`` with grey (H, W) arrays of
    one size (frames are processed one at a time; nothing is kept but their corners).
    ``flags``: ``fix_aspect_ratio``, ``fix_principal_point``, ``zero_tangent_dist`` of
    :func:`calibrate_intrinsics`."""
    frames, missing, size, first = [], [], None, None
    for name, img in images:
        if size is None:
            size, first = (img.shape[1], img.shape[0]), name
        elif (img.shape[1], img.shape[0]) != size:
            raise InputError(f"image size {img.shape[1]}x{img.shape[0]} differs from "
                             f"{first}'s {size[0]}x{size[1]} (mixed image sizes)", path=name)
        fc = frame_corners(str(name), img, board)
        if fc is None:
            missing.append(str(name))
        else:
            frames.append(fc)
    if size is None:
        raise InputError("no images")
    if missing:
        log.warning("intrinsics: no board found in %d frame(s): %s", len(missing), ", ".join(missing))
    return calibrate_from_corners(frames, board, size, model, missing, **flags)


def calibrate_intrinsics(images_dir, board, model: str = "brown", fix_aspect_ratio=None,
                         fix_principal_point=None, zero_tangent_dist: bool = False
                         ) -> IntrinsicsResult:
    """Calibrate a camera from a folder of board images. ``board``: a :class:`Board` or a
    board.json path. OpenCV's flags: ``fix_aspect_ratio`` True (fx = fy) or a ratio fx / fy
    (``CALIB_FIX_ASPECT_RATIO``), ``fix_principal_point`` True (the image centre) or (cx, cy)
    px (``CALIB_FIX_PRINCIPAL_POINT``), ``zero_tangent_dist`` (``CALIB_ZERO_TANGENT_DIST``).
    Returns an :class:`IntrinsicsResult` (``.camera``, ``.std``, ``.save(path)``,
    ``.plot(path)``)."""
    if not isinstance(board, Board):
        board = Board.load(board)
    if model not in MODELS:
        raise InputError(f"unknown --model {model!r} (one of {', '.join(MODELS)})")
    files = list_images(images_dir)
    return calibrate_frames(((p.name, read_frame(p)) for p in files), board, model,
                            fix_aspect_ratio=fix_aspect_ratio,
                            fix_principal_point=fix_principal_point,
                            zero_tangent_dist=zero_tangent_dist)


# --------------------------------------------------------------------------- plot


def plot_result(result: IntrinsicsResult, path) -> None:
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    u, v, s = result.uncertainty
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 5))
    im = a1.imshow(s, extent=(u[0], u[-1], v[-1], v[0]), cmap="viridis")
    cs = a1.contour(u, v, s, colors="w", linewidths=0.6)
    a1.clabel(cs, fmt="%.3f", fontsize=7)
    fig.colorbar(im, ax=a1, label="projection 1-sigma, worst direction (px)")
    with_misfit = result.misfit is not None and result.misfit.significant
    a1.set_title(f"projection uncertainty ({result.model}"
                 f"{', model misfit included' if with_misfit else ''})")
    a1.set_xlabel("u (px)")
    a1.set_ylabel("v (px)")
    fr = [f for f in result.frames if f.rms_px is not None]
    colours = ["tab:red" if f.status == "outlier" else "tab:blue" for f in fr]
    a2.bar(range(len(fr)), [f.rms_px for f in fr], color=colours)
    a2.set_xticks(range(len(fr)), [f.name for f in fr], rotation=90, fontsize=7)
    a2.set_ylabel("reprojection RMS (px)")
    a2.set_title("per frame (red: outlier, dropped)")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
