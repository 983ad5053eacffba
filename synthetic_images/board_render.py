"""Independent renderer of calibration boards (ChArUco, chessboard) for intrinsics tests.

It shares no projection or board geometry with ``vision/`` (the code it validates): the
lens (synthetic_images/lens.py, shared with the marker renderer: OpenCV's model written
apart, plus the lab lens's beyond-model field), the board layout and the area sampling
are written here.
``vision.camera.Camera`` and ``vision.board.Board`` are read as *formats* only (numbers:
fx, fy, cx, cy, the OpenCV-ordered coefficients; squares, sizes, dictionary); OpenCV gives
the ArUco bit patterns only (``Dictionary.generateImageMarker``).

Rendering by inverse mapping (OpenCV pixel convention: pixel (u, v) covers
``[u-0.5, u+0.5] x [v-0.5, v+0.5]``):

1. Every pixel *corner* gets its ray: distorted normalised coordinates are undistorted by
   Newton's method on the lens of lens.py (OpenCV's rational + tangential + thin-prism
   model and the camera's beyond-model field; analytic 2 x 2 Jacobian, to 1e-14) on a
   lattice of every 4th pixel corner (cached per process), and bilinearly between (the
   map is smooth: ~1e-4 px, for the whole-frame pass that only has to be good enough to
   find the board); the corner patches (step 4) take Newton at each of their pixel
   corners and interpolate only their 4x finer grid (~1e-5 px).
2. The ray meets the board plane (the plane homography), giving board coordinates (mm).
   The board is a tensor grid of rectangular cells in board coordinates (squares, marker
   margins, marker bits), each of one grey level; a white border of half a square
   surrounds the squares, the background lies beyond.
3. An 8 x 8 block of the frame whose four corners fall in one cell is uniform, and so is a
   pixel (cells are convex). A pixel whose corners lie in two neighbouring cells of one
   row (or column) is crossed by exactly one cell boundary: its covered fraction is exact
   in closed form (the pixel's preimage is a
   parallelogram to ~1e-6 px, and the fraction of it on one side of a line is the CDF of
   the sum of two uniform variables). Only pixels that hold a cell corner (or several
   boundaries) are supersampled, on an 89-point Fibonacci lattice (no alignment with
   straight edges; coverage error below 1/89, in a few pixels per corner).
4. Vignetting, Gaussian PSF (``cv2.GaussianBlur``, symmetric kernel), then the sensor
   (synthetic_images/sensor.py, the marker frames' one: fixed pattern, saturation knee,
   shot noise as Gaussian approximation of Poisson and read noise, response, pedestal),
   quantised to 8 or 16 bits. The blur of an
   area-sampled image is not the blur of the optical image for a PSF of about a pixel
   (the sampled image keeps sub-pixel structure that a discrete blur does not remove), so
   the squares about the inner chessboard corners -- what a calibration measures -- are
   rendered 4x finer, blurred, then binned (steps 1-3 again on that grid; see
   ``_blurred_irradiance``).

Board frame (as OpenCV's and vision/board.py's documentation): origin at the top-left
corner of the squares, x right, y down on the print, z into the board. Non-legacy ChArUco
layout: square (row r, column c) black when r + c is even; markers fill the white squares
row by row.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from calib.utils.errors import InputError
from calib.utils.fileio import atomic_write_json
from synthetic_images.lens import LensField, distort, lens_field, project_points, undistort
from synthetic_images.lens import camera_key as _camera_key
from synthetic_images.sensor import SensorSettings, expose_roi

__all__ = [
    "BoardRenderSettings",
    "BoardTexture",
    "BoardView",
    "board_poses",
    "distort",
    "marker_corners_true",
    "marker_texture",
    "marker_view_pose",
    "project_points",
    "render_board_image",
    "render_board_views",
    "render_marker_frame",
    "render_planar_roi",
    "undistort",
]

_FIB_N, _FIB_K = 89, 55  # Fibonacci lattice (F11, F10) for pixels holding a cell corner
_BG, _WHITE, _BLACK = 2, 1, 0  # texture values


@dataclass(frozen=True)
class BoardRenderSettings:
    """Optics and sensor. Levels are fractions of full well.

    blur_sigma_px : (min, max) of the per-frame Gaussian PSF sigma (px), drawn uniformly.
    white_level, black_level, background_level : irradiance of print and scene.
    vignetting : relative loss at the image corner, ``1 - v (rho / rho_corner)^2``.
    full_well_e, read_noise_e : electrons at full scale; read noise (e-, 1-sigma).
    bit_depth : 8 or 16; noise : False gives the rounded expected image.
    corner_supersampling, corner_patch_px : the pixels within ``corner_patch_px`` (square
        half-width) of every inner corner are rendered on a grid this many times finer,
        blurred there and binned (1 or 0 turns it off; see ``_blurred_irradiance``).
    sensor : the whole sensor (synthetic_images/sensor.py: response, saturation knee,
        fixed pattern, noise); default the linear sensor of full_well_e, read_noise_e,
        bit_depth and noise. When given, those four are taken from it (giving them too,
        different from the sensor's, is an error).
    """

    blur_sigma_px: tuple = (0.6, 1.2)
    white_level: float = 0.80
    black_level: float = 0.06
    background_level: float = 0.35
    vignetting: float = 0.2
    full_well_e: float = 12000.0
    read_noise_e: float = 8.0
    bit_depth: int = 8
    noise: bool = True
    corner_supersampling: int = 4
    corner_patch_px: int = 30
    sensor: SensorSettings | None = None

    def __post_init__(self):
        lo, hi = self.blur_sigma_px
        if not (0 <= lo <= hi) or self.bit_depth not in (8, 16) or not 0 <= self.vignetting < 1:
            raise InputError("board render settings: need 0 <= blur min <= max, bit_depth 8 or "
                             "16, vignetting in [0, 1)")
        legacy = ("full_well_e", "read_noise_e", "bit_depth", "noise")
        if self.sensor is None:
            object.__setattr__(self, "sensor", SensorSettings(
                **{k: getattr(self, k) for k in legacy}))
            return
        for k in legacy:
            mine, theirs = getattr(self, k), getattr(self.sensor, k)
            if mine != theirs and mine != type(self).__dataclass_fields__[k].default:
                raise InputError(f"board render settings: {k}={mine} contradicts the sensor's "
                                 f"{theirs}")
            object.__setattr__(self, k, theirs)

    def to_dict(self) -> dict:
        """JSON-ready fields (the sensor as its own dict)."""
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["sensor"] = self.sensor.to_dict()
        return d


# --------------------------------------------------------------------------- board texture


@dataclass(frozen=True)
class BoardTexture:
    """The board as a tensor grid of cells: ``edges_x`` (nx+1,) and ``edges_y`` (ny+1,) cell
    boundaries (mm, first and last at -/+ infinity: the background), ``values`` (ny, nx)
    texture value per cell (0 black, 1 white, 2 background)."""

    edges_x: np.ndarray
    edges_y: np.ndarray
    values: np.ndarray

    def cell(self, X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cell indices (ix, iy) of board points (mm)."""
        # edges in the points' precision (no float64 copy of a float32 frame)
        ix = np.searchsorted(self.edges_x.astype(X.dtype), X, side="right") - 1
        iy = np.searchsorted(self.edges_y.astype(Y.dtype), Y, side="right") - 1
        return (np.clip(ix, 0, len(self.edges_x) - 2), np.clip(iy, 0, len(self.edges_y) - 2))

    def value(self, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        ix, iy = self.cell(X, Y)
        return self.values[iy, ix]


def _axis_edges(n_squares: int, square: float, inner: list[float], border: float) -> np.ndarray:
    """Cell boundaries along one axis: background | border | per square (its inner
    boundaries) | border | background."""
    e = [-np.inf, -border]
    for c in range(n_squares):
        e.append(c * square)
        e.extend(c * square + t for t in inner)
    e.extend([n_squares * square, n_squares * square + border, np.inf])
    return np.asarray(e)


def board_texture(board) -> BoardTexture:
    """Cells of a ChArUco board or chessboard (``vision.board.Board`` numbers)."""
    import cv2

    s = float(board.square_mm)
    sx, sy = int(board.squares_x), int(board.squares_y)
    if board.type == "charuco":
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, board.dictionary))
        nb = d.markerSize + 2
        m = (s - board.marker_mm) / 2.0
        inner = [m + k * board.marker_mm / nb for k in range(nb + 1)]
    else:
        nb, inner = 0, []
    per = len(inner) + 1  # cells per square along an axis
    ex = _axis_edges(sx, s, inner, s / 2)
    ey = _axis_edges(sy, s, inner, s / 2)
    values = np.full((len(ey) - 1, len(ex) - 1), _WHITE, np.uint8)
    values[[0, -1], :] = _BG
    values[:, [0, -1]] = _BG
    ids = iter(board.marker_ids if board.marker_ids is not None else range(sx * sy // 2))
    for r in range(sy):
        for c in range(sx):
            rows = slice(2 + r * per, 2 + (r + 1) * per)
            cols = slice(2 + c * per, 2 + (c + 1) * per)
            if (r + c) % 2 == 0:
                values[rows, cols] = _BLACK
            elif nb:
                bits = d.generateImageMarker(int(next(ids)), nb) > 127
                values[rows, cols][1:-1, 1:-1] = bits.astype(np.uint8)
    return BoardTexture(ex, ey, values)


def board_corners_mm(board) -> np.ndarray:
    """Inner chessboard corners (n, 3) in the board frame, row by row (OpenCV's ids)."""
    s = float(board.square_mm)
    j, i = np.mgrid[1:board.squares_y, 1:board.squares_x]
    off = 0.0 if board.type == "charuco" else s
    return np.column_stack([i.ravel() * s - off, j.ravel() * s - off, np.zeros(i.size)])


def _origin_shift(board) -> float:
    """Board-frame offset of the squares' top-left corner (chessboard frames start at the
    first inner corner)."""
    return 0.0 if board.type == "charuco" else float(board.square_mm)


# --------------------------------------------------------------------------- coverage


def _uniform_sum_cdf(z, a, b):
    """P(a s + b t < z) for s, t independent uniform on [-1/2, 1/2]."""
    A = np.maximum(np.abs(a), np.abs(b))
    B = np.minimum(np.abs(a), np.abs(b))
    zz = np.abs(z)
    lo, hi = (A - B) / 2, (A + B) / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        mid = 0.5 + zz / np.where(A > 0, A, 1.0)
        tail = 1.0 - (hi - zz) ** 2 / (2 * A * np.where(B > 0, B, 1.0))
    F = np.where(zz <= lo, mid, np.where(zz >= hi, 1.0, tail))
    return np.where(z >= 0, F, 1.0 - F)


def _fibonacci_lattice() -> tuple[np.ndarray, np.ndarray]:
    i = np.arange(_FIB_N)
    return (i + 0.5) / _FIB_N, ((i * _FIB_K) % _FIB_N + 0.5) / _FIB_N


def _pixel_values(tex: BoardTexture, X: np.ndarray, Y: np.ndarray, levels: np.ndarray) -> np.ndarray:
    """Mean irradiance of each pixel from board coordinates of its corners X, Y (h+1, w+1),
    or of a stack of such grids (..., h+1, w+1)."""
    ix, iy = tex.cell(X, Y)
    c = [(..., slice(None, -1), slice(None, -1)), (..., slice(None, -1), slice(1, None)),
         (..., slice(1, None), slice(None, -1)), (..., slice(1, None), slice(1, None))]
    E = levels[tex.values[iy[c[0]], ix[c[0]]]].astype(np.float32)
    uniform = np.ones(E.shape, bool)
    for k in (1, 2, 3):
        uniform &= (ix[c[k]] == ix[c[0]]) & (iy[c[k]] == iy[c[0]])
    idx = np.nonzero(~uniform)  # the few pixels crossed by cell boundaries
    if idx[0].size == 0:
        return E
    lead, r, q = idx[:-2], idx[-2], idx[-1]
    at = [(*lead, a, b) for a, b in ((r, q), (r, q + 1), (r + 1, q), (r + 1, q + 1))]
    IX = [ix[a] for a in at]  # corners 00, 01 (right), 10 (down), 11
    IY = [iy[a] for a in at]
    XC = [X[a] for a in at]
    YC = [Y[a] for a in at]
    same_x = (IX[0] == IX[1]) & (IX[0] == IX[2]) & (IX[0] == IX[3])
    same_y = (IY[0] == IY[1]) & (IY[0] == IY[2]) & (IY[0] == IY[3])
    lo_x = np.minimum(np.minimum(IX[0], IX[1]), np.minimum(IX[2], IX[3]))
    hi_x = np.maximum(np.maximum(IX[0], IX[1]), np.maximum(IX[2], IX[3]))
    lo_y = np.minimum(np.minimum(IY[0], IY[1]), np.minimum(IY[2], IY[3]))
    hi_y = np.maximum(np.maximum(IY[0], IY[1]), np.maximum(IY[2], IY[3]))
    vals = np.empty(r.size)
    done = np.zeros(r.size, bool)
    for along_x, mask, Z, lo, hi, edges in ((True, same_y & (hi_x == lo_x + 1), XC, lo_x, hi_x,
                                             tex.edges_x),
                                            (False, same_x & (hi_y == lo_y + 1), YC, lo_y, hi_y,
                                             tex.edges_y)):
        k = np.nonzero(mask)[0]
        z = [Zc[k] for Zc in Z]
        a = 0.5 * (z[1] - z[0] + z[3] - z[2])  # d coordinate / d u over the pixel
        b = 0.5 * (z[2] - z[0] + z[3] - z[1])  # d coordinate / d v
        centre = 0.25 * (z[0] + z[1] + z[2] + z[3])
        frac_lo = _uniform_sum_cdf(edges[hi[k]] - centre, a, b)
        if along_x:
            v_lo, v_hi = tex.values[IY[0][k], lo[k]], tex.values[IY[0][k], hi[k]]
        else:
            v_lo, v_hi = tex.values[lo[k], IX[0][k]], tex.values[hi[k], IX[0][k]]
        vals[k] = frac_lo * levels[v_lo] + (1 - frac_lo) * levels[v_hi]
        done[k] = True
    k = np.nonzero(~done)[0]
    if k.size:
        s, t = _fibonacci_lattice()
        W4 = ((1 - s) * (1 - t), s * (1 - t), (1 - s) * t, s * t)
        Xs = sum(w[None] * Zc[k][:, None] for w, Zc in zip(W4, XC))
        Ys = sum(w[None] * Zc[k][:, None] for w, Zc in zip(W4, YC))
        vals[k] = levels[tex.value(Xs, Ys)].mean(axis=1)
    E[idx] = vals
    return E


# --------------------------------------------------------------------------- rendering


def _plane_coordinates(x, y, T_c_b: np.ndarray, shift_mm: float):
    """Board coordinates (mm, squares' top-left origin) where the rays ``(x, y, 1)`` meet the
    board plane; +inf where the ray misses the board's front."""
    R, t = T_c_b[:3, :3], T_c_b[:3, 3]
    Hinv = np.linalg.inv(np.column_stack([R[:, 0], R[:, 1], t])).astype(x.dtype)
    w = Hinv[2, 0] * x + Hinv[2, 1] * y + Hinv[2, 2]
    X = (Hinv[0, 0] * x + Hinv[0, 1] * y + Hinv[0, 2]) / w + shift_mm
    Y = (Hinv[1, 0] * x + Hinv[1, 1] * y + Hinv[1, 2]) / w + shift_mm
    behind = w * np.sign(Hinv[2, 2]) <= 0
    X[behind] = Y[behind] = np.inf
    return X, Y


def _vignetting(camera, u, v, settings: BoardRenderSettings):
    rho2 = (u - camera.cx) ** 2 + (v - camera.cy) ** 2
    return 1 - settings.vignetting * rho2 / (camera.cx ** 2 + camera.cy ** 2)


def _vignetting_map(camera, u: np.ndarray, v: np.ndarray, settings: BoardRenderSettings):
    """:func:`_vignetting` (len(v), len(u)) float32 on the grid of columns ``u`` and rows
    ``v`` (px), from one row and one column (rho^2 is a sum of the two)."""
    k = np.float32(settings.vignetting / (camera.cx ** 2 + camera.cy ** 2))
    du2 = ((np.asarray(u, np.float32) - np.float32(camera.cx)) ** 2 * k)[None, :]
    dv2 = ((np.asarray(v, np.float32) - np.float32(camera.cy)) ** 2 * k)[:, None]
    return (np.float32(1) - dv2) - du2


def _levels(settings: BoardRenderSettings) -> np.ndarray:
    return np.array([settings.black_level, settings.white_level, settings.background_level])


#: pixel-corner spacing (px) of the exact ray lattice that the frame's rays interpolate
_LATTICE_STEP = 4


@functools.lru_cache(maxsize=4)
def _ray_lattice(key: tuple, step: int = _LATTICE_STEP) -> tuple[np.ndarray, np.ndarray]:
    """Ideal normalised coordinates (float64, (ceil(H/step)+2, ceil(W/step)+2)) of the pixel
    corners ``(step i - 0.5, step j - 0.5)`` of the camera ``key``, exact (Newton to 1e-14,
    started from the bilinear interpolation of a 16-times coarser lattice); a sixteenth of
    the full-frame ray map's points, cached per process."""
    W, H, fx, fy, cx, cy, dist, trefoil = key
    field = None if trefoil is None else LensField(trefoil)
    n_u, n_v = -(-W // step) + 2, -(-H // step) + 2
    u = np.arange(n_u) * step - 0.5
    v = np.arange(n_v) * step - 0.5
    start = None if step >= 64 else _interpolated(_ray_lattice(key, 16 * step), 16 * step, u, v)
    x, y = undistort(*np.meshgrid((u - cx) / fx, (v - cy) / fy), dist, start=start,
                     field=field)
    x.flags.writeable = y.flags.writeable = False
    return x, y


def _lattice_rays(camera, u: np.ndarray, v: np.ndarray, dtype=np.float64):
    """Rays (len(v), len(u)) at pixel positions ``u`` (columns) and ``v`` (rows) inside
    ``[-0.5, W - 0.5] x [-0.5, H - 0.5]``, bilinear in the exact lattice of
    :func:`_ray_lattice`. The lens maps pixels to rays smoothly: the interpolation error is
    ``step^2 / 8`` times the second derivative, 8e-5 px at the paper camera's corner
    (k1 = -0.075) for the 4-px lattice -- below the float32 rounding (1.5e-4 px) of the
    whole-frame pass that uses it; corner patches refine it by Newton's method."""
    return _interpolated(_ray_lattice(_camera_key(camera)), _LATTICE_STEP, u, v, dtype)


def _interpolated(lattice: tuple, step: int, u, v, dtype=np.float64):
    """Bilinear interpolation (len(v), len(u)) of a ray lattice of pixel spacing ``step``
    (:func:`_ray_lattice`) at pixel positions ``u``, ``v`` (separable: rows, then columns;
    linear extrapolation outside)."""
    xl, yl = lattice
    fu = (np.asarray(u, float) + 0.5) / step
    fv = (np.asarray(v, float) + 0.5) / step
    iu = np.clip(np.floor(fu).astype(int), 0, xl.shape[1] - 2)
    iv = np.clip(np.floor(fv).astype(int), 0, xl.shape[0] - 2)
    wu, wv = (fu - iu).astype(dtype)[None, :], (fv - iv).astype(dtype)[:, None]
    cols = np.arange(iu.min(), iu.max() + 2)

    def interp(L):
        band = L[np.ix_(np.r_[iv, iv + 1], cols)].astype(dtype)  # the lattice rows needed
        rows = band[:len(iv)] * (1 - wv) + band[len(iv):] * wv
        return rows[:, iu - cols[0]] * (1 - wu) + rows[:, iu - cols[0] + 1] * wu

    return interp(xl), interp(yl)


#: block side (px) of the whole-frame pass: blocks inside one cell get its level at once
_BLOCK = 2 * _LATTICE_STEP


def _irradiance(camera, board, T_c_b: np.ndarray, settings: BoardRenderSettings) -> np.ndarray:
    """Area-sampled irradiance (H, W) of the whole frame, vignetting included, unblurred,
    in float32 (adequate for finding the board: the corners' neighbourhoods are rendered
    again, exactly, by :func:`_corner_patch`).

    The frame is cut in blocks of 8 x 8 pixels whose corners are points of the exact ray
    lattice (:func:`_ray_lattice`). A block whose four corners lie in one cell lies in it
    (cells are convex, and over 8 px the lens bends a block's sides by < 3e-4 px) and gets
    the cell's level; the background counts as one cell, except in the blocks that hold a
    corner of the board's outline. Only the other blocks (those crossed by a cell boundary,
    about a third on a close board) are area-sampled pixel by pixel
    (:func:`_block_pixels`)."""
    tex = board_texture_cached(board)
    levels = _levels(settings)
    xl, yl = _ray_lattice(_camera_key(camera))
    n_v, n_u = -(-camera.height // _BLOCK), -(-camera.width // _BLOCK)
    shift = _origin_shift(board)
    X, Y = _plane_coordinates(xl[:2 * n_v + 1:2, :2 * n_u + 1:2].astype(np.float32),
                              yl[:2 * n_v + 1:2, :2 * n_u + 1:2].astype(np.float32), T_c_b, shift)
    ix, iy = tex.cell(X, Y)
    key = np.where(tex.values[iy, ix] == _BG, -1, iy * tex.values.shape[1] + ix)
    E = levels[tex.values[iy[:-1, :-1], ix[:-1, :-1]]].astype(np.float32)
    mixed = ((key[:-1, :-1] != key[:-1, 1:]) | (key[:-1, :-1] != key[1:, :-1])
             | (key[:-1, :-1] != key[1:, 1:]))
    for uv in _outline_corners_px(camera, board, T_c_b):
        bu, bv = int((uv[0] + 0.5) // _BLOCK), int((uv[1] + 0.5) // _BLOCK)
        if 0 <= bu < n_u and 0 <= bv < n_v:
            mixed[bv, bu] = True
    blocks = np.empty((n_v, _BLOCK, n_u, _BLOCK), np.float32)
    blocks[...] = E[:, None, :, None]
    E = blocks.reshape(n_v * _BLOCK, n_u * _BLOCK)
    bi, bj = np.nonzero(mixed)
    for k in range(0, bi.size, 20000):  # bounded memory
        sel = slice(k, k + 20000)
        blocks[bi[sel], :, bj[sel], :] = _block_pixels(tex, (xl, yl), bi[sel], bj[sel], T_c_b,
                                                       shift, levels)
    E = E[:camera.height, :camera.width]
    if settings.vignetting:
        E *= _vignetting_map(camera, np.arange(camera.width), np.arange(camera.height), settings)
    return E


def _block_pixels(tex: BoardTexture, lattice: tuple, bi: np.ndarray, bj: np.ndarray, T_c_b,
                  shift_mm: float, levels: np.ndarray) -> np.ndarray:
    """Area-sampled pixels (n, 8, 8) of the blocks (row ``bi``, column ``bj``): rays at
    their pixel corners bilinear in the 3 x 3 lattice points about each block (one matrix
    product), then :func:`_pixel_values` in float32."""
    W2 = _block_weights()
    rows = 2 * bi[:, None] + np.arange(3)[None, :]
    cols = 2 * bj[:, None] + np.arange(3)[None, :]

    def rays(L):
        G = L[rows[:, :, None], cols[:, None, :]].reshape(len(bi), 9)
        return (G @ W2.T).astype(np.float32).reshape(len(bi), _BLOCK + 1, _BLOCK + 1)

    X, Y = _plane_coordinates(rays(lattice[0]), rays(lattice[1]), T_c_b, shift_mm)
    return _pixel_values(tex, X, Y, levels)


@functools.lru_cache(maxsize=1)
def _block_weights() -> np.ndarray:
    """Bilinear weights (81, 9): the 9 x 9 pixel corners of a block from the 3 x 3 lattice
    points about it (spacing :data:`_LATTICE_STEP`)."""
    f = np.arange(_BLOCK + 1) / _LATTICE_STEP
    i = np.minimum(np.floor(f).astype(int), 1)
    w1 = np.zeros((_BLOCK + 1, 3))
    w1[np.arange(_BLOCK + 1), i] = 1 - (f - i)
    w1[np.arange(_BLOCK + 1), i + 1] = f - i
    return np.kron(w1, w1)


def _outline_corners_px(camera, board, T_c_b: np.ndarray) -> np.ndarray:
    """Distorted pixels (k, 2) of the corners of the board's outline (border included)
    that are in front of the camera."""
    s = float(board.square_mm)
    lo = -s / 2 - _origin_shift(board)
    hi_x = board.squares_x * s + s / 2 - _origin_shift(board)
    hi_y = board.squares_y * s + s / 2 - _origin_shift(board)
    P = np.array([[lo, lo, 0], [hi_x, lo, 0], [hi_x, hi_y, 0], [lo, hi_y, 0]]) @ T_c_b[:3, :3].T
    P = P[P[:, 2] + T_c_b[2, 3] > 1e-6] + T_c_b[:3, 3]
    return project_points(camera, P)


def _blur(E: np.ndarray, sigma_px: float) -> np.ndarray:
    import cv2

    if sigma_px <= 0:
        return E
    k = 2 * math.ceil(4 * sigma_px) + 1
    return cv2.GaussianBlur(E, (k, k), sigma_px, borderType=cv2.BORDER_REFLECT)


def _corner_patch(camera, board, T_c_b, settings, sigma_px, u0: int, v0: int, n: int, k: int):
    """Physically blurred irradiance (n, n) of the pixels ``u0..u0+n-1, v0..v0+n-1`` (see
    :func:`_fine_patch`)."""
    return _fine_patch(camera, board_texture_cached(board), _origin_shift(board), T_c_b,
                       settings, sigma_px, (u0, v0, u0 + n, v0 + n), k)


def _fine_patch(camera, tex: BoardTexture, shift_mm: float, T_c_p, settings, sigma_px,
                roi: tuple, k: int):
    """Physically blurred irradiance (v1 - v0, u1 - u0) of the pixels ``u0 <= u < u1``,
    ``v0 <= v < v1`` (``roi``) of a planar texture at pose ``T_c_p``: area sampling on a
    k-times finer grid, the blur there, then k x k binning (the PSF acts before the pixels
    integrate). Rays: :func:`undistort` at the patch's pixel corners (from the lattice's
    interpolation), bilinear on the finer grid (:func:`_subdivided_rays`)."""
    u0, v0, u1, v1 = roi
    pad = math.ceil(4 * sigma_px) + 1
    nu, nv = (u1 - u0 + 2 * pad) * k, (v1 - v0 + 2 * pad) * k
    x, y = _subdivided_rays(camera, u0 - pad, v0 - pad, u1 - u0 + 2 * pad, v1 - v0 + 2 * pad, k)
    X, Y = _plane_coordinates(x, y, T_c_p, shift_mm)
    E = _pixel_values(tex, X, Y, _levels(settings)).astype(np.float32)
    if settings.vignetting:
        u = u0 - pad + (np.arange(nu) + 0.5) / k - 0.5
        v = v0 - pad + (np.arange(nv) + 0.5) / k - 0.5
        E *= _vignetting_map(camera, u, v, settings)
    E = _blur(E, sigma_px * k)[pad * k:nv - pad * k, pad * k:nu - pad * k]
    return E.reshape(v1 - v0, k, u1 - u0, k).mean(axis=(1, 3))


def _subdivided_rays(camera, u0: int, v0: int, n_u: int, n_v: int, k: int):
    """Rays (n_v k + 1, n_u k + 1) at the corners of a k-times finer grid over the pixels
    ``u0 .. u0 + n_u - 1``, ``v0 .. v0 + n_v - 1``: exact (Newton to 1e-14) at the pixel
    corners, bilinear between them. The error is 1/8 of the map's second derivative over a
    pixel, 5e-6 px at the paper camera's corner (k1 = -0.075; 1e-5 px in
    tests/vision/test_intrinsics_corners.py), against Newton on every fine point at 16x the cost."""
    u = u0 - 0.5 + np.arange(n_u + 1)
    v = v0 - 0.5 + np.arange(n_v + 1)
    xd, yd = np.meshgrid((u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy)
    x, y = undistort(xd, yd, camera.dist, start=_lattice_rays(camera, u, v),
                     field=lens_field(camera))
    t = np.arange(k) / k
    return _subdivide(x, t), _subdivide(y, t)


def _subdivide(M: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Bilinear refinement of a grid (n + 1, m + 1) at the fractions ``t`` (k,) of every
    cell along both axes: (n k + 1, m k + 1)."""
    k = len(t)

    def along_last(A):
        a, b = A[..., :-1, None], A[..., 1:, None]
        fine = (a * (1 - t) + b * t).reshape(*A.shape[:-1], -1)
        return np.concatenate([fine, A[..., -1:]], axis=-1)

    rows = along_last(M)
    return along_last(rows.T).T if k > 1 else rows


def _blurred_irradiance(camera, board, T_c_b, settings: BoardRenderSettings, sigma_px: float):
    """The frame's blurred irradiance: the whole frame area-sampled then blurred (adequate
    for finding markers), and about every inner corner in view a patch of
    ``settings.corner_patch_px`` rendered physically (:func:`_corner_patch`). Blurring an
    area-sampled image is not the same as sampling a blurred one for a PSF of about a
    pixel: it leaves sub-pixel structure that moves fitted corners by ~0.01 px (measured
    in tests/vision/test_intrinsics_corners.py); 4x supersampling before the blur brings that
    below 3e-4 px."""
    E = _blur(_irradiance(camera, board, T_c_b, settings), sigma_px)
    k, half = settings.corner_supersampling, settings.corner_patch_px
    if k <= 1 or half <= 0:
        return E
    _, uv = true_corners(camera, board, T_c_b)
    n = 2 * half + 1
    for uc, vc in np.rint(uv).astype(int):
        u0, v0 = max(0, uc - half), max(0, vc - half)
        u1, v1 = min(camera.width, uc + half + 1), min(camera.height, vc + half + 1)
        patch = _corner_patch(camera, board, T_c_b, settings, sigma_px, uc - half, vc - half, n, k)
        E[v0:v1, u0:u1] = patch[v0 - (vc - half):v1 - (vc - half), u0 - (uc - half):u1 - (uc - half)]
    return E


@functools.lru_cache(maxsize=4)
def _texture_for(key: tuple) -> BoardTexture:
    from types import SimpleNamespace

    names = ("type", "squares_x", "squares_y", "square_mm", "marker_mm", "dictionary", "marker_ids")
    return board_texture(SimpleNamespace(**dict(zip(names, key))))


def board_texture_cached(board) -> BoardTexture:
    return _texture_for((board.type, board.squares_x, board.squares_y, board.square_mm,
                         board.marker_mm, board.dictionary, board.marker_ids))


def render_board_image(camera, board, T_c_b: np.ndarray, rng, settings=None,
                       blur_sigma_px: float | None = None) -> np.ndarray:
    """One frame (H, W) uint8/uint16 of the board at pose ``T_c_b`` (4x4, mm: board frame in
    the camera frame). ``blur_sigma_px`` defaults to a draw from ``settings.blur_sigma_px``."""
    settings = settings or BoardRenderSettings()
    if blur_sigma_px is None:
        blur_sigma_px = float(rng.uniform(*settings.blur_sigma_px))
    E = _blurred_irradiance(camera, board, np.asarray(T_c_b, float), settings, blur_sigma_px)
    return _expose(E, rng, settings, camera)


def _expose(E: np.ndarray, rng, settings: BoardRenderSettings, camera,
            u0: int = 0, v0: int = 0) -> np.ndarray:
    """Digital numbers of the irradiance of pixels from (u0, v0): the settings' sensor
    (synthetic_images/sensor.py: fixed pattern, well, shot + read noise, response)."""
    return expose_roi(E, rng, settings.sensor, camera.width, camera.height, u0, v0)


# --------------------------------------------------------------------------- poses and views


def _rot(axis: int, a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    i, j = [(1, 2), (0, 2), (0, 1)][axis]
    R = np.eye(3)
    R[i, i] = R[j, j] = c
    R[i, j], R[j, i] = (-s, s) if axis != 1 else (s, -s)
    return R


#: image corners (fractions of the image: u, v) that the corner frames reach into, in turn
_IMAGE_CORNERS = ((0, 0), (1, 1), (1, 0), (0, 1))
#: corner frames in a set (each image corner twice, with different tilts and depths); the
#: rest aim the board centre at the edges, the image centre and random points
_N_CORNER_FRAMES = 8


def _anchor_targets(camera, n: int, rng) -> np.ndarray:
    """Image points (n, 2) to aim the board centre at (frames that are not corner frames):
    the edge midpoints (inset 12%) and the centre first, then random points."""
    W, H = camera.width, camera.height
    f = np.array([[0.5, 0.5], [0.5, 0.12], [0.88, 0.5], [0.5, 0.88], [0.12, 0.5]])
    extra = rng.uniform(0.1, 0.9, size=(max(0, n - len(f)), 2))
    return np.vstack([f, extra])[:n] * [W - 1, H - 1]


def _visible_corners(camera, board, T_c_b: np.ndarray, margin_px: float) -> np.ndarray:
    P = board_corners_mm(board) @ T_c_b[:3, :3].T + T_c_b[:3, 3]
    uv = project_points(camera, P)
    return ((uv[:, 0] > margin_px) & (uv[:, 0] < camera.width - 1 - margin_px)
            & (uv[:, 1] > margin_px) & (uv[:, 1] < camera.height - 1 - margin_px) & (P[:, 2] > 0))


def _random_rotation(rng, max_tilt_deg: float) -> np.ndarray:
    """Roll +-20 deg, tilts about y and x uniform in +-``max_tilt_deg``."""
    return (_rot(2, np.radians(rng.uniform(-20, 20))) @ _rot(1, np.radians(
        rng.uniform(-max_tilt_deg, max_tilt_deg))) @ _rot(0, np.radians(
            rng.uniform(-max_tilt_deg, max_tilt_deg))))


def _aimed_pose(camera, R: np.ndarray, P_b: np.ndarray, q_px, depth_mm: float,
                ctr_b: np.ndarray) -> np.ndarray:
    """Pose with rotation ``R`` that puts the board point ``P_b`` (3,) on the ray of the
    distorted pixel ``q_px`` and the board centre ``ctr_b`` at ``depth_mm``."""
    xn, yn = undistort(np.array([(q_px[0] - camera.cx) / camera.fx]),
                       np.array([(q_px[1] - camera.cy) / camera.fy]), camera.dist)
    lam = depth_mm - (R @ (ctr_b - P_b))[2]
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = lam * np.array([xn[0], yn[0], 1.0]) - R @ P_b
    return T


def _corner_region_mm(board, corner: tuple) -> tuple[np.ndarray, np.ndarray]:
    """The board's inner corner nearest to its corner ``corner`` (fractions (0|1, 0|1) of
    the board along x, y) and what must be in view for a detector to find it (board frame,
    mm): the corners (8, 3) of the two markers beside it with a 1.5 mm margin (ChArUco), or
    of the 2 x 2 squares about it (chessboard)."""
    s = float(board.square_mm)
    i = 1 if corner[0] == 0 else board.squares_x - 1
    j = 1 if corner[1] == 0 else board.squares_y - 1
    shift = _origin_shift(board)
    if board.type == "charuco":
        m = (s - float(board.marker_mm)) / 2.0 - 1.5
        boxes = [(c, r) for r in (j - 1, j) for c in (i - 1, i) if (r + c) % 2 == 1]
        pts = [(c * s + dx, r * s + dy) for c, r in boxes for dx in (m, s - m) for dy in (m, s - m)]
    else:
        pts = [((i + dx) * s, (j + dy) * s) for dx in (-1, 1) for dy in (-1, 1)]
    P = np.array([(x - shift, y - shift, 0.0) for x, y in pts])
    return np.array([i * s - shift, j * s - shift, 0.0]), P


def _corner_frame(camera, board, corner: tuple, depth_mm: float, R: np.ndarray,
                  ctr_b: np.ndarray, margin_px: float = 10.0) -> np.ndarray | None:
    """A pose that puts the board's inner corner nearest to its ``corner`` as close to the
    image corner ``corner`` (fractions of the image) as it can while the 2 x 2 squares about
    it (so the markers that identify it) stay ``margin_px`` inside the image: bisection on
    the inset of the aimed pixel along the image diagonal. None if no inset fits."""
    W, H = camera.width - 1, camera.height - 1
    q0 = np.array([corner[0] * W, corner[1] * H], float)
    inward = np.array([1.0 if corner[0] == 0 else -1.0, 1.0 if corner[1] == 0 else -1.0])
    P_c, ring = _corner_region_mm(board, corner)

    def pose_at(inset_px):
        return _aimed_pose(camera, R, P_c, q0 + inset_px * inward, depth_mm, ctr_b)

    def fits(T):
        P = ring @ T[:3, :3].T + T[:3, 3]
        if np.any(P[:, 2] <= 0):
            return False
        uv = project_points(camera, P)
        return bool(np.all((uv > margin_px) & (uv < [W - margin_px, H - margin_px])))

    lo, hi = 0.0, 0.45 * min(W, H)
    if not fits(pose_at(hi)):
        return None
    for _ in range(14):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if fits(pose_at(mid)) else (mid, hi)
    return pose_at(hi)


def board_poses(camera, board, n_frames: int, distances_mm=(250.0, 600.0), rng=None,
                max_tilt_deg: float = 40.0, min_visible: float = 0.3) -> list[np.ndarray]:
    """Board poses ``T_c_b`` (4x4, mm) for a calibration set, the board centre at a depth in
    ``distances_mm`` and tilted about x and y by up to +-``max_tilt_deg`` (roll +-20 deg).

    The first ``min(n_frames, 8)`` are *corner frames*: each image corner in turn (twice),
    the board's nearest inner corner as close to it as the markers that identify it allow
    (:func:`_corner_frame`), the centre in the far quarter of the depth range and the board
    tilted so that its corner recedes (where a square is smallest, so the corner gets
    closest). Without them the corners nearest to the image
    corners were 420-940 px away over 20 seeds, and the distortion fitted from the inside
    was extrapolated there: the worst seeds' projection error (0.06 px) sat at an image
    corner. The others aim the board centre at the edge midpoints, the image centre and
    random points, at a depth drawn uniformly; each pose is redrawn until ``min_visible``
    of the inner corners are in view."""
    rng = np.random.default_rng(rng)
    n_corner = min(n_frames, _N_CORNER_FRAMES)
    ctr = np.array([board.squares_x, board.squares_y, 0.0]) * board.square_mm / 2
    ctr[:2] -= _origin_shift(board)
    near, far = distances_mm
    poses = []
    for k in range(n_corner):
        corner = _IMAGE_CORNERS[k % 4]
        T = None
        for _ in range(200):
            z = rng.uniform(near + 0.75 * (far - near), far)
            R = _random_rotation(rng, max_tilt_deg)
            if (R @ (_corner_region_mm(board, corner)[0] - ctr))[2] < 0:
                continue  # the board's corner must recede (smaller squares there)
            T = _corner_frame(camera, board, corner, z, R, ctr)
            if T is not None and _visible_corners(camera, board, T, 8.0).mean() >= min_visible:
                break
        else:  # no corner frame fits (a board too large for the view): aim it inside
            q = (0.15 + 0.7 * np.array(corner)) * [camera.width - 1, camera.height - 1]
            T = _aimed_pose(camera, _random_rotation(rng, max_tilt_deg), ctr, q, far, ctr)
        poses.append(T)
    for q in _anchor_targets(camera, n_frames - n_corner, rng):
        for _ in range(200):
            T = _aimed_pose(camera, _random_rotation(rng, max_tilt_deg), ctr, q,
                            rng.uniform(*distances_mm), ctr)
            if _visible_corners(camera, board, T, 8.0).mean() >= min_visible:
                break
        poses.append(T)
    return poses


@dataclass(frozen=True)
class BoardView:
    """One rendered frame's truth: ``name`` (file name), ``T_c_b`` (4x4 mm), ``corner_ids``
    (k,) and ``corners_px`` (k, 2) exact distorted projections of the inner corners in the
    image (OpenCV pixel convention), ``blur_sigma_px``."""

    name: str
    T_c_b: np.ndarray
    corner_ids: np.ndarray
    corners_px: np.ndarray
    blur_sigma_px: float


def true_corners(camera, board, T_c_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ids (k,) and exact distorted pixels (k, 2) of the inner corners inside the image."""
    P = board_corners_mm(board) @ T_c_b[:3, :3].T + T_c_b[:3, 3]
    vis = _visible_corners(camera, board, T_c_b, 0.0)
    return np.nonzero(vis)[0], project_points(camera, P[vis])


def render_board_views(camera, board, n_frames: int, out_dir, distances_mm=(250.0, 600.0),
                       seed: int = 0, settings: BoardRenderSettings | None = None,
                       max_tilt_deg: float = 40.0, truth_path=None) -> list[BoardView]:
    """Render ``n_frames`` views of ``board`` by ``camera`` into ``out_dir`` as
    ``000.png, 001.png, ...``; with ``truth_path`` also a JSON file of the truth (camera,
    board, settings, per view: pose, blur, exact corners). Returns the views' truth."""
    import cv2

    from calib.utils.fileio import atomic_write_bytes

    settings = settings or BoardRenderSettings()
    rng = np.random.default_rng(seed)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    views = []
    for i, T in enumerate(board_poses(camera, board, n_frames, distances_mm, rng, max_tilt_deg)):
        sigma = float(rng.uniform(*settings.blur_sigma_px))
        img = render_board_image(camera, board, T, rng, settings, sigma)
        ok, png = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
        name = f"{i:03d}.png"
        atomic_write_bytes(out / name, png.tobytes())
        ids, uv = true_corners(camera, board, T)
        views.append(BoardView(name, T, ids, uv, sigma))
    if truth_path is not None:
        write_views_truth(truth_path, camera, board, settings, views)
    return views


def write_views_truth(path, camera, board, settings: BoardRenderSettings, views) -> None:
    """The truth of rendered views as JSON (see :func:`render_board_views`)."""
    field = lens_field(camera)
    atomic_write_json(path, {
        "camera": camera.to_dict(), "board": board.to_dict(),
        "lens_field": None if field is None else field.to_dict(), "settings": settings.to_dict(),
        "views": [{"name": v.name, "T_c_b": v.T_c_b, "blur_sigma_px": v.blur_sigma_px,
                   "corner_ids": v.corner_ids, "corners_px": v.corners_px} for v in views]})


# --------------------------------------------------------------------------- single markers

#: marker frame (vision/markers.py: x right, y up, z out of the face) -> plane frame of the
#: textures here (x right, y down on the print, z into it)
_MARKER_TO_PLANE = np.diag([1.0, -1.0, -1.0, 1.0])


def marker_texture(dictionary: str, marker_id: int, size_mm: float,
                   quiet_mm: float | None = None) -> BoardTexture:
    """One square fiducial (``dictionary`` a ``cv2.aruco.DICT_*`` name) as a tensor grid of
    cells about its centre (plane frame: x right, y down on the print, mm): the black
    square of side ``size_mm`` (border included) with its bits, a white quiet zone of
    ``quiet_mm`` (default one cell) around it, background beyond."""
    import cv2

    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    nb = d.markerSize + 2
    h, cell = size_mm / 2.0, size_mm / nb
    quiet = cell if quiet_mm is None else float(quiet_mm)
    inner = [-h + i * cell for i in range(nb + 1)]
    q = [-h - quiet] if quiet > 0 else []
    edges = np.asarray([-np.inf, *q, *inner, *[-e for e in q], np.inf])
    n = len(edges) - 1
    values = np.full((n, n), _BG, np.uint8)
    o = 1 + len(q)
    if q:
        values[1:-1, 1:-1] = _WHITE
    values[o:o + nb, o:o + nb] = d.generateImageMarker(int(marker_id), nb) > 127
    return BoardTexture(edges, edges.copy(), values)


def marker_corners_true(camera, T_c_m: np.ndarray, size_mm: float) -> np.ndarray:
    """Exact distorted pixels (4, 2) of the black square's corners TL, TR, BR, BL (marker
    frame of vision/markers.py) with this module's lens model."""
    h = size_mm / 2.0
    P = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    return project_points(camera, P @ T_c_m[:3, :3].T + T_c_m[:3, 3])


def texture_outline_px(camera, tex: BoardTexture, T_c_p: np.ndarray, per_side: int = 32):
    """Distorted pixels (4 per_side, 2) along the outline of the texture's finite cells."""
    x0, x1 = tex.edges_x[1], tex.edges_x[-2]
    y0, y1 = tex.edges_y[1], tex.edges_y[-2]
    t = np.linspace(0.0, 1.0, per_side, endpoint=False)
    pts = np.concatenate([np.column_stack([x0 + (x1 - x0) * t, np.full_like(t, y0)]),
                          np.column_stack([np.full_like(t, x1), y0 + (y1 - y0) * t]),
                          np.column_stack([x1 - (x1 - x0) * t, np.full_like(t, y1)]),
                          np.column_stack([np.full_like(t, x0), y1 - (y1 - y0) * t])])
    P = np.column_stack([pts, np.zeros(len(pts))]) @ T_c_p[:3, :3].T + T_c_p[:3, 3]
    return project_points(camera, P)


def render_planar_roi(camera, tex: BoardTexture, T_c_p: np.ndarray, roi: tuple, rng,
                      settings: BoardRenderSettings | None = None, blur_sigma_px: float = 1.0,
                      supersampling: int = 2) -> np.ndarray:
    """Pixels ``u0 <= u < u1, v0 <= v < v1`` (``roi``) of a frame showing the planar texture
    ``tex`` at ``T_c_p`` (plane frame in the camera frame, mm): area sampling on a grid
    ``supersampling`` times finer, the PSF, binning, vignetting, noise (see the module
    docstring). Returns (v1 - v0, u1 - u0) uint8/uint16."""
    settings = settings or BoardRenderSettings()
    E = _fine_patch(camera, tex, 0.0, np.asarray(T_c_p, float), settings, blur_sigma_px,
                    tuple(int(r) for r in roi), max(int(supersampling), 1))
    return _expose(E, rng, settings, camera, int(roi[0]), int(roi[1]))


def render_marker_frame(camera, dictionary: str, marker_id: int, size_mm: float,
                        T_c_m: np.ndarray, rng, settings: BoardRenderSettings | None = None,
                        blur_sigma_px: float = 1.0, quiet_mm: float | None = None,
                        supersampling: int = 2, margin_px: int = 16):
    """A full frame (H, W) of one marker at ``T_c_m`` (marker frame of vision/markers.py,
    mm) and its rendered region ``(u0, v0, u1, v1)``: the marker and its quiet zone plus
    ``margin_px`` are rendered as :func:`render_planar_roi`; the rest of the frame is the
    background's expected level (vignetted, noise-free: nothing there but background).
    The marker may be cut by the image border."""
    settings = settings or BoardRenderSettings()
    tex = marker_texture(dictionary, marker_id, size_mm, quiet_mm)
    T_c_p = np.asarray(T_c_m, float) @ _MARKER_TO_PLANE
    uv = texture_outline_px(camera, tex, T_c_p)
    u0, v0 = np.floor(uv.min(axis=0)).astype(int) - margin_px
    u1, v1 = np.ceil(uv.max(axis=0)).astype(int) + margin_px + 1
    roi = (max(u0, 0), max(v0, 0), min(u1, camera.width), min(v1, camera.height))
    if roi[0] >= roi[2] or roi[1] >= roi[3]:
        raise InputError("the marker is outside the image")
    v, u = np.ogrid[0:camera.height, 0:camera.width]
    bg = (settings.background_level * _vignetting(camera, u.astype(np.float32),
                                                  v.astype(np.float32), settings)
          if settings.vignetting else np.full((camera.height, camera.width),
                                              settings.background_level, np.float32))
    flat = replace(settings.sensor, noise=False, prnu_rel=0.0, dsnu_e=0.0)
    img = expose_roi(bg, None, flat)
    img[roi[1]:roi[3], roi[0]:roi[2]] = render_planar_roi(
        camera, tex, T_c_p, roi, rng, settings, blur_sigma_px, supersampling)
    return img, roi


def marker_view_pose(camera, view_deg: float, distance_mm: float, u_px: float, v_px: float,
                     axis_deg: float = 0.0, roll_deg: float = 0.0) -> np.ndarray:
    """Marker pose ``T_c_m`` (4x4, mm; marker frame of vision/markers.py) for envelope
    scans: the centre at ``distance_mm`` along the ray of the distorted pixel (u, v), the
    face normal turned ``view_deg`` away from the line of sight (the view angle) about an
    axis in the face at ``axis_deg`` from the marker's x axis, the marker rolled
    ``roll_deg`` about its normal first."""
    from calib.utils import se3

    xn, yn = undistort(np.array([(u_px - camera.cx) / camera.fx]),
                       np.array([(v_px - camera.cy) / camera.fy]), camera.dist,
                       field=lens_field(camera))
    ray = np.array([xn[0], yn[0], 1.0])
    ray /= np.linalg.norm(ray)
    z = -ray  # the face looks at the camera
    x0 = np.cross([0.0, 1.0, 0.0], z)
    x0 /= np.linalg.norm(x0)
    R0 = np.column_stack([x0, np.cross(z, x0), z])
    a = math.radians(axis_deg)
    axis = R0 @ np.array([math.cos(a), math.sin(a), 0.0])
    R = se3.exp_so3(axis * math.radians(view_deg)) @ R0 @ se3.rot_z(math.radians(roll_deg))
    return se3.make_T(R, ray * distance_mm)
