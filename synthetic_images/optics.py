"""Optics of the synthetic world beyond the lens geometry: defocus that varies with depth
and motion blur during the exposure (used by render.py).

**Defocus** (thin lens). A lens of focal length ``f`` at f-number ``N`` focused at the
object distance ``s`` images a point at distance ``z`` as a disc of diameter (on the
sensor) ``c = f^2 |z - s| / (N (s - f) z)``. A uniform disc of diameter ``c`` has a
per-axis standard deviation of ``c / 4``; with a floor ``sigma_0`` for what does not depend
on the focus (diffraction -- about 0.42 lambda N, 1.0 px at f/11 and 2.5 um pixels for
green light -- plus the pixel's own and the lens's aberrations) the blur sigma is
``sqrt(sigma_0^2 + (c / 4 / pixel)^2)`` pixels, Gaussian (:func:`defocus_sigma_px`).
A tilted plate gets its own sigma per pixel from the depth of its plane along that
pixel's ray (:func:`plane_depth_mm`); the image is blurred at a few levels spanning the
patch's sigmas and blended per pixel with hat weights (:func:`blur_by_sigma_map`; the
blend of two Gaussians has the interpolated second moment to within the levels' spacing).

**Motion blur**: a marker that moves by ``d`` during the exposure is the time average of
its images along the path; for the sub-pixel paths of a vibrating arm it is the static
image convolved with a line segment of the projected displacement. The segment is folded
into the PSF (:func:`psf_kernel`: the Gaussian averaged over points along the segment,
evaluated at the pixel offsets, unit sum so flux is kept), so it adds exactly its own
variance ``L^2 / 12`` along the motion -- a segment splatted onto the pixel grid by itself
would add up to 1/4 px^2 of interpolation blur, more than a 0.3 px motion's 0.0075. The
(static) background is smooth on the kernel's scale, so blurring the composited patch
with it is blurring the moving plate alone.
"""

from __future__ import annotations

import math

import numpy as np

from calib.utils.errors import InputError
from synthetic_images.lens import undistort_pixels

__all__ = ["blur_by_sigma_map", "defocus_sigma_px", "gaussian_blur", "plane_depth_mm",
           "psf_blur", "psf_kernel"]


def defocus_sigma_px(z_mm, camera, focus_mm: float, f_number: float,
                     floor_px: float) -> np.ndarray:
    """Blur sigma (px, Gaussian) of points at object distance ``z_mm`` (array) through
    ``camera`` (needs ``focal_length_mm`` and ``pixel_size_um``) focused at ``focus_mm``
    at f-number ``f_number``, with the floor ``floor_px`` (module docstring)."""
    f = camera.focal_length_mm
    pix_um = camera.pixel_size_um
    if not f or not pix_um:
        raise InputError("defocus needs the camera's focal_length_mm and pixel_size_um")
    if not focus_mm > f:
        raise InputError(f"focus distance {focus_mm} mm must exceed the focal length {f} mm")
    z = np.asarray(z_mm, dtype=float)
    c_mm = f * f * np.abs(z - focus_mm) / (f_number * (focus_mm - f) * np.maximum(z, 1e-9))
    return np.sqrt(floor_px ** 2 + (c_mm * 1000.0 / pix_um / 4.0) ** 2)


def plane_depth_mm(camera, T_c_m: np.ndarray, u0: int, v0: int, w: int, h: int,
                   step: int = 16, of=None) -> np.ndarray:
    """Depth (h, w) float32 (mm, camera z) where the rays of pixels u0..u0+w-1, v0..v0+h-1
    meet the plane z = 0 of the frame ``T_c_m``: exact (lens.py's inversion) on a lattice of
    ``step`` px, bilinear in between (depth is smooth); 1e7 where the ray misses it.
    ``of``: a smooth function of depth to evaluate on the lattice and interpolate instead
    (e.g. the blur sigma)."""
    T = np.asarray(T_c_m, float)
    n, t = T[:3, 2], T[:3, 3]
    gu = u0 + np.arange(0, w + step, step, dtype=float)
    gv = v0 + np.arange(0, h + step, step, dtype=float)
    x, y = undistort_pixels(camera, *np.meshgrid(gu, gv))
    den = n[0] * x + n[1] * y + n[2]
    with np.errstate(divide="ignore"):
        z = np.where(den * (n @ t) > 0, (n @ t) / den, np.inf).astype(np.float32)
    z = np.minimum(z, np.float32(1e7))
    if of is not None:
        z = np.asarray(of(z), np.float32)
    fu, fv = np.arange(w) / step, np.arange(h) / step
    iu = np.minimum(fu.astype(int), len(gu) - 2)
    iv = np.minimum(fv.astype(int), len(gv) - 2)
    wu = (fu - iu).astype(np.float32)[None, :]
    wv = (fv - iv).astype(np.float32)[:, None]
    top = z[iv][:, iu] * (1 - wu) + z[iv][:, iu + 1] * wu
    bot = z[iv + 1][:, iu] * (1 - wu) + z[iv + 1][:, iu + 1] * wu
    return (top * (1 - wv) + bot * wv).astype(np.float32)


def gaussian_blur(E: np.ndarray, sigma_px: float) -> np.ndarray:
    """Gaussian blur of ``E`` (4-sigma kernel, replicated border); sigma 0 = unchanged."""
    import cv2

    if sigma_px <= 0:
        return E
    k = 2 * int(math.ceil(4.0 * sigma_px)) + 1
    return cv2.GaussianBlur(E, (k, k), sigma_px, borderType=cv2.BORDER_REPLICATE)


def psf_kernel(sigma_px: float, du_px: float, dv_px: float, samples_per_px: int = 8,
               ) -> np.ndarray:
    """Unit-sum kernel (odd, odd) float32: a Gaussian of ``sigma_px`` averaged over a uniform
    motion along the segment from ``-(du, dv)/2`` to ``+(du, dv)/2`` px (centred), the
    continuous functions evaluated at the integer pixel offsets (as a discrete Gaussian
    blur samples its kernel)."""
    L = math.hypot(du_px, dv_px)
    r = int(math.ceil(4.0 * sigma_px + 0.5 * L)) + 1
    n = max(8, int(math.ceil(L * samples_per_px)) + 1)
    s = (np.arange(n) + 0.5) / n - 0.5
    g = np.arange(-r, r + 1, dtype=float)
    K = np.zeros((2 * r + 1, 2 * r + 1))
    for si in s:
        gx = np.exp(-0.5 * ((g - si * du_px) / sigma_px) ** 2)
        gy = np.exp(-0.5 * ((g - si * dv_px) / sigma_px) ** 2)
        K += gy[:, None] * gx[None, :]
    return (K / K.sum()).astype(np.float32)


def psf_blur(E: np.ndarray, sigma_px: float, motion_px=(0.0, 0.0)) -> np.ndarray:
    """``E`` through the Gaussian PSF of ``sigma_px`` and the motion ``(du, dv)`` px during the
    exposure (:func:`psf_kernel`; a separable Gaussian blur without motion). The segment is
    symmetric, so correlation (cv2.filter2D) is convolution."""
    import cv2

    du, dv = motion_px
    if math.hypot(du, dv) < 1e-3 or sigma_px <= 0:
        if math.hypot(du, dv) >= 1e-3:
            raise InputError("motion blur needs a PSF sigma > 0")
        return gaussian_blur(E, sigma_px)
    return cv2.filter2D(E, -1, psf_kernel(sigma_px, du, dv), borderType=cv2.BORDER_REPLICATE)


def blur_by_sigma_map(E: np.ndarray, sigma_px: np.ndarray, levels: int = 3,
                      tol_px: float = 0.02, motion_px=(0.0, 0.0)) -> np.ndarray:
    """``E`` blurred with a Gaussian whose sigma varies per pixel (``sigma_px``, same shape)
    and the motion ``motion_px`` (:func:`psf_blur`): blurs at ``levels`` sigmas from the
    map's smallest to its largest, blended per pixel by hat weights (one blur when the map
    spans less than ``tol_px``). The levels are evenly spaced in sigma^2 and the weights
    linear in sigma^2, so the blend's second moment is the map's exactly; ``levels`` is an
    upper bound: a level per 0.25 px of the span (plus one) is used."""
    lo, hi = float(np.min(sigma_px)), float(np.max(sigma_px))
    if hi - lo < tol_px or levels < 2:
        return psf_blur(E, 0.5 * (lo + hi), motion_px)
    levels = int(min(levels, 2 + math.floor((hi - lo) / 0.25)))
    lo2, hi2 = lo * lo, hi * hi
    pos = (np.square(sigma_px, dtype=np.float32) - np.float32(lo2)) * np.float32(
        (levels - 1) / (hi2 - lo2))
    out = np.zeros(E.shape, np.float32)
    for k, s in enumerate(np.sqrt(np.linspace(lo2, hi2, levels))):
        w = np.clip(1.0 - np.abs(pos - np.float32(k)), 0.0, 1.0)
        if np.any(w > 0):
            out += w * psf_blur(E, float(s), motion_px)
    return out
