"""The world's camera sensor: irradiance to digital numbers, shared by both renderers.

One :class:`SensorSettings` describes the sensor; render.py (marker frames) and
board_render.py (calibration-board pictures) expose through this module, so the pictures
the intrinsics are calibrated from and the marker frames come from the same camera.

Signal chain of one pixel (irradiance ``E`` is the fraction of the full well the pixel
would collect with a perfectly linear well and an ideal pixel):

1. Fixed pattern (the same in every frame of one camera, seeded by the camera's pixel grid
   and ``serial``, :func:`fixed_pattern`): photo-response non-uniformity, a gain
   ``1 + prnu_rel * n1`` per pixel, and dark-signal non-uniformity, an offset of
   ``dsnu_e * n2`` electrons (n1, n2 independent standard normal per pixel; EMVA 1288's
   PRNU1288 and DSNU1288 as 1-sigma values). ``x = E * gain + offset / full_well_e``.
2. Well saturation with a soft knee (:func:`well_fill`): linear up to ``knee_rel`` of the
   full well, then ``1 - (1 - k) exp(-(x - k) / (1 - k))`` (continuous in value and slope,
   approaching the full well); ``knee_rel = 1`` is the hard clip ``min(x, 1)``.
3. Temporal noise, independent per pixel and frame: shot noise of the photo-electrons
   (Gaussian approximation of Poisson, exact in mean and variance) through the well's
   slope (a full well is quiet: the photon transfer curve drops at saturation), then read
   noise.
4. Conversion (:func:`response`): an integral non-linearity, the bow
   ``y = x + 4 inl_rel x (1 - x)`` (deviation from the straight line through black and
   full scale, peak ``inl_rel`` at half scale; compressive, as the source follower and the
   ADC of a real pixel: EMVA 1288 reports this "linearity error" at 0.1-1 % of full scale
   for machine-vision cameras; its best-fit-line LE, ``(max - min) / 2`` of the deviation
   from the least-squares line, is ``inl_rel / 2`` for this bow), then an optional display
   gamma ``y^(1 / gamma)`` (``gamma = 1`` off, the machine-vision default; 2.2 is the
   sRGB-like setting of a camera with "gamma on").
5. Digital numbers: ``max_dn * y + dark_offset_rel * max_dn`` (the black-level pedestal),
   rounded to nearest and clipped to the code range (8 or 16 bits).

The noise of step 3 is carried through steps 4-5 to first order (the response's slope at
the pixel's mean signal times the electron noise): the mean of every pixel is exact, its
variance exact to second order in the noise (0.2 % of the signal at mid-grey; the
second-order shift of the mean is below 0.02 DN even at the black level with gamma 2.2).
This keeps the fast path of the renderers (one OpenCV Gaussian draw for the frame, the
background's DN and noise cached per camera, only the marker regions exposed in full).

Defaults of :class:`SensorSettings` are the ideal linear sensor (the ``clean`` world);
:func:`lab_sensor` gives a 25 MP global-shutter machine-vision camera in linear mode as a
datasheet describes it (INL 0.6 %, knee at 90 % of the full well, PRNU 0.7 %, DSNU 2 e-,
a black-level pedestal of 1 % of full scale) -- the ``lab`` world's sensor.
"""

from __future__ import annotations

import functools
import hashlib
import math
from dataclasses import dataclass, fields, replace

import numpy as np

from calib.utils.errors import InputError

__all__ = [
    "SensorSettings",
    "at_scale",
    "measured_response",
    "expose_frame",
    "expose_roi",
    "fixed_pattern",
    "lab_sensor",
    "response",
    "well_fill",
]


@dataclass(frozen=True)
class SensorSettings:
    """The sensor of a rendering (see the module docstring for the signal chain).

    full_well_e : electrons at full well; read_noise_e : read noise (e-, 1-sigma).
    bit_depth : 8 or 16. noise : False renders the expected image (rounded).
    inl_rel : peak integral non-linearity of the conversion (fraction of full scale,
        0 = linear, < 0.25 keeps the response monotone).
    gamma : display gamma (output ``y^(1/gamma)``; 1 = off).
    knee_rel : start of the soft saturation knee of the well (fraction of full well;
        1 = hard clip at full well).
    prnu_rel : PRNU, 1-sigma relative gain spread of the pixels (0 = uniform).
    dsnu_e : DSNU, 1-sigma dark-offset spread of the pixels (electrons).
    dark_offset_rel : black-level pedestal (fraction of full scale) added to every pixel.
    serial : the camera's "serial number": with the pixel grid it seeds the fixed pattern.
    """

    full_well_e: float = 12000.0
    read_noise_e: float = 8.0
    bit_depth: int = 8
    noise: bool = True
    inl_rel: float = 0.0
    gamma: float = 1.0
    knee_rel: float = 1.0
    prnu_rel: float = 0.0
    dsnu_e: float = 0.0
    dark_offset_rel: float = 0.0
    serial: int = 0

    def __post_init__(self):
        nums = ("full_well_e", "read_noise_e", "inl_rel", "gamma", "knee_rel", "prnu_rel",
                "dsnu_e", "dark_offset_rel")
        checks = [
            (all(math.isfinite(float(getattr(self, f))) for f in nums), "values must be finite"),
            (self.full_well_e > 0, "full_well_e must be > 0"),
            (self.read_noise_e >= 0, "read_noise_e must be >= 0"),
            (self.bit_depth in (8, 16), "bit_depth must be 8 or 16"),
            (0 <= self.inl_rel < 0.25, "inl_rel must be in [0, 0.25) (monotone response)"),
            (0.2 <= self.gamma <= 5, "gamma must be in [0.2, 5]"),
            (0.5 <= self.knee_rel <= 1, "knee_rel must be in [0.5, 1]"),
            (0 <= self.prnu_rel < 0.2, "prnu_rel must be in [0, 0.2)"),
            (self.dsnu_e >= 0, "dsnu_e must be >= 0"),
            (0 <= self.dark_offset_rel < 0.5, "dark_offset_rel must be in [0, 0.5)"),
        ]
        for ok, msg in checks:
            if not ok:
                raise InputError(f"sensor settings: {msg}")

    @property
    def max_dn(self) -> int:
        return (1 << self.bit_depth) - 1

    @property
    def dtype(self):
        return np.uint8 if self.bit_depth == 8 else np.uint16

    @property
    def linear(self) -> bool:
        """No non-linearity, no knee, no fixed pattern, no pedestal (the ideal sensor)."""
        return (self.inl_rel == 0 and self.gamma == 1 and self.knee_rel == 1
                and not self.has_pattern and self.dark_offset_rel == 0)

    @property
    def has_pattern(self) -> bool:
        return self.prnu_rel > 0 or self.dsnu_e > 0

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, d: dict) -> SensorSettings:
        unknown = sorted(set(d) - {f.name for f in fields(cls)})
        if unknown:
            raise InputError(f"sensor settings: unknown key(s) {unknown}")
        return cls(**d)


#: the lab world's sensor beyond noise (see :func:`lab_sensor`)
LAB_SENSOR = {"inl_rel": 0.006, "knee_rel": 0.9, "prnu_rel": 0.007, "dsnu_e": 2.0,
              "dark_offset_rel": 0.01}


def lab_sensor(**changes) -> SensorSettings:
    """A 25 MP global-shutter machine-vision camera in linear mode, datasheet style: the
    default full well and read noise, INL 0.6 % of full scale (EMVA LE 0.3 %), the soft
    knee from 90 % of the full well, PRNU 0.7 %, DSNU 2 e-, a pedestal of 1 % of full
    scale, no gamma. ``changes`` override fields (e.g. ``gamma=2.2``)."""
    return replace(SensorSettings(**LAB_SENSOR), **changes)


def at_scale(sensor: SensorSettings, scale: float) -> SensorSettings:
    """The sensor of a reduced-scale stand-in (``scale`` times the pixels per side): one
    of its pixels stands for ``1 / scale^2`` pixels of the real sensor, whose fixed
    patterns average, so PRNU and DSNU shrink by ``scale`` (the temporal noise and the
    response stay per pixel). Without this a quarter-scale frame would carry 4x the real
    camera's fixed-pattern error per marker edge, an error no averaging of frames removes."""
    if scale >= 1 or not sensor.has_pattern:
        return sensor
    return replace(sensor, prnu_rel=sensor.prnu_rel * scale, dsnu_e=sensor.dsnu_e * scale)


# --------------------------------------------------------------------------- response


def well_fill(x: np.ndarray, knee_rel: float) -> np.ndarray:
    """Collected charge (fraction of full well) of a linear signal ``x`` (same shape):
    ``x`` below the knee, the exponential approach to the full well above it."""
    return _well(np.asarray(x, np.float32), knee_rel)[0]


def _well(x: np.ndarray, knee_rel: float):
    """:func:`well_fill` of ``x`` (float32) and its slope (None where it is 1 everywhere:
    no pixel above the knee, the common case, costs one pass)."""
    k = np.float32(knee_rel)
    if float(x.max(initial=0.0)) <= k:
        return x, None
    if knee_rel >= 1:
        return np.minimum(x, np.float32(1.0)), (x < 1).astype(np.float32)
    one = np.float32(1.0)
    slope = np.exp(np.minimum(-(x - k) / (one - k), np.float32(0.0)))  # 1 below the knee
    return np.where(x > k, one - (one - k) * slope, x).astype(np.float32), slope


def response(x: np.ndarray, sensor: SensorSettings, slope: bool = False):
    """Output (fraction of full scale, pedestal excluded) of the collected charge ``x``
    (fraction of full well): the INL bow then the gamma; with ``slope`` also dy/dx."""
    x = np.clip(np.asarray(x, np.float32), 0.0, 1.0)
    a = np.float32(4.0 * sensor.inl_rel)
    y = x * ((np.float32(1.0) + a) - a * x) if a else x  # x + a x (1 - x)
    dy = (np.float32(1.0) + a) - (np.float32(2.0) * a) * x if (a and slope) else None
    if sensor.gamma != 1:
        g = np.float32(1.0 / sensor.gamma)
        yg = np.power(np.maximum(y, np.float32(1e-6)), g)
        if slope:
            dy = (g * yg / np.maximum(y, np.float32(1e-6))) * (1.0 if dy is None else dy)
        y = yg
    if not slope:
        return y
    return y, (np.ones_like(x) if dy is None else dy.astype(np.float32))


def measured_response(sensor: SensorSettings, rng, n_levels: int = 33,
                      exposure_error_rel: float = 5e-4) -> dict:
    """What a lab's flat-field sweep of ``sensor`` measures, as camera.json's
    ``"response"`` (vision/response.py): the mean output (DN) at ``n_levels`` exposures
    from dark to full well, the light ``signal`` being the exposure the lab set. Each
    exposure is off by a random ``exposure_error_rel`` (1-sigma, relative: the shutter's
    timing, the light's drift); the mean over a flat field of many pixels and frames
    removes the temporal noise and averages the fixed pattern to its mean gain. Points on
    the clipped top (equal DN) are dropped but the first."""
    x = np.linspace(0.0, 1.0, int(n_levels))
    actual = x * (1.0 + exposure_error_rel * rng.standard_normal(x.shape))
    y = response(well_fill(actual.astype(np.float32), sensor.knee_rel), sensor)
    dn = np.minimum((y.astype(float) + sensor.dark_offset_rel) * sensor.max_dn, sensor.max_dn)
    keep = np.concatenate([[True], np.diff(dn) > 1e-9])
    return {"dn": [round(float(v), 4) for v in dn[keep]], "signal": [float(v) for v in x[keep]]}


# --------------------------------------------------------------------------- fixed pattern


def _splitmix(z: np.ndarray) -> np.ndarray:
    """SplitMix64 finaliser (uint64 arrays; overflow wraps): a counter-based generator, so
    a pixel's pattern value does not depend on which region is computed."""
    with np.errstate(over="ignore"):
        z = z + np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def _pattern_key(width: int, height: int, serial: int, which: int) -> np.uint64:
    h = hashlib.sha256(f"sensor-pattern/{width}x{height}/{serial}/{which}".encode()).digest()
    return np.uint64(int.from_bytes(h[:8], "little"))


def _pattern_normal(key: np.uint64, width: int, u0: int, v0: int, w: int, h: int) -> np.ndarray:
    """Standard normal values (h, w) float32 of pixels [u0, u0+w) x [v0, v0+h)."""
    idx = (np.arange(v0, v0 + h, dtype=np.uint64)[:, None] * np.uint64(width)
           + np.arange(u0, u0 + w, dtype=np.uint64)[None, :])
    z = _splitmix(idx ^ key)
    u1 = ((z >> np.uint64(40)).astype(np.float32) + np.float32(0.5)) * np.float32(2.0 ** -24)
    u2 = ((z & np.uint64(0xFFFFFF)).astype(np.float32)) * np.float32(2.0 ** -24)
    return np.sqrt(np.float32(-2.0) * np.log(u1)) * np.cos(np.float32(2 * np.pi) * u2)


def fixed_pattern(sensor: SensorSettings, width: int, height: int, u0: int = 0, v0: int = 0,
                  w: int | None = None, h: int | None = None):
    """PRNU gain and DSNU offset (fraction of full well) of pixels [u0, u0+w) x [v0, v0+h)
    of a ``width`` x ``height`` sensor: two float32 arrays (h, w), or scalars 1 and 0 for
    a sensor without a fixed pattern. The same for every frame and every region."""
    w = width - u0 if w is None else int(w)
    h = height - v0 if h is None else int(h)
    if sensor.has_pattern:  # slices of the whole sensor's pattern, computed once (cached)
        G, O = _full_pattern(sensor.prnu_rel, sensor.dsnu_e, sensor.full_well_e,
                             sensor.serial, width, height)
        return (G if np.ndim(G) == 0 else G[v0:v0 + h, u0:u0 + w],
                O if np.ndim(O) == 0 else O[v0:v0 + h, u0:u0 + w])
    return _pattern(sensor, width, height, u0, v0, w, h)


@functools.lru_cache(maxsize=1)
def _full_pattern(prnu_rel, dsnu_e, full_well_e, serial, width, height):
    """The whole sensor's fixed pattern (cached, read-only), computed in bands of rows."""
    sensor = SensorSettings(full_well_e=full_well_e, prnu_rel=prnu_rel, dsnu_e=dsnu_e,
                            serial=serial)
    G = np.empty((height, width), np.float32) if prnu_rel > 0 else np.float32(1.0)
    O = np.empty((height, width), np.float32) if dsnu_e > 0 else np.float32(0.0)
    for r0 in range(0, height, 512):
        g, o = _pattern(sensor, width, height, 0, r0, width, min(512, height - r0))
        if prnu_rel > 0:
            G[r0:r0 + 512] = g
        if dsnu_e > 0:
            O[r0:r0 + 512] = o
    for a in (G, O):
        if np.ndim(a):
            a.setflags(write=False)
    return G, O


def _pattern(sensor: SensorSettings, width: int, height: int, u0: int, v0: int, w: int,
             h: int):
    gain, offset = np.float32(1.0), np.float32(0.0)
    if sensor.prnu_rel > 0:
        n = _pattern_normal(_pattern_key(width, height, sensor.serial, 0), width, u0, v0, w, h)
        gain = np.float32(1.0) + np.float32(sensor.prnu_rel) * n
    if sensor.dsnu_e > 0:
        n = _pattern_normal(_pattern_key(width, height, sensor.serial, 1), width, u0, v0, w, h)
        offset = np.float32(sensor.dsnu_e / sensor.full_well_e) * n
    return gain, offset


# --------------------------------------------------------------------------- exposure


def seed_cv_rng(rng) -> None:
    """Seed OpenCV's fast Gaussian generator from a numpy Generator."""
    import cv2

    cv2.setRNGSeed(int(rng.integers(1, 2**31 - 1)))


def _signal(E: np.ndarray, sensor: SensorSettings, width: int, height: int, u0: int, v0: int):
    """Photo-signal (fixed pattern applied), collected charge (fractions of full well) and
    the well's slope (None for a linear sensor) of irradiance ``E`` at pixels from (u0, v0)."""
    if sensor.has_pattern:
        gain, offset = fixed_pattern(sensor, width, height, u0, v0, E.shape[1], E.shape[0])
        E = E * gain + offset
    if sensor.linear:
        return E, E, None
    return (E, *_well(np.asarray(E, np.float32), sensor.knee_rel))


def mean_and_sigma_dn(E: np.ndarray, sensor: SensorSettings, width: int | None = None,
                      height: int | None = None, u0: int = 0, v0: int = 0, sigma: bool = True):
    """Expected DN (float32) and temporal noise 1-sigma (DN, float32; None unless
    ``sigma``) of irradiance ``E`` (h, w) at pixels from (u0, v0) of a ``width`` x
    ``height`` sensor (defaults: ``E`` is the full frame). The shot noise of the
    photo-electrons passes the well's knee (a full well is quiet, as the photon transfer
    curve of a real sensor drops at saturation), read noise adds after it, and both pass
    the conversion's slope."""
    import cv2

    width = E.shape[1] if width is None else width
    height = E.shape[0] if height is None else height
    photo, x, well_slope = _signal(E, sensor, width, height, u0, v0)
    m = np.float32(sensor.max_dn)
    if sensor.linear:
        dn = x * m
        slope = None
    else:
        y, slope = response(x, sensor, slope=True)
        dn = y * m
        dn += np.float32(sensor.dark_offset_rel * sensor.max_dn)
    if not sigma:
        return dn.astype(np.float32, copy=False), None
    if sensor.linear:
        var = x * np.float32(sensor.full_well_e)
    else:
        var = np.maximum(photo, 0.0) * np.float32(sensor.full_well_e)
        if well_slope is not None:
            var *= well_slope * well_slope
    var += np.float32(sensor.read_noise_e**2)
    sig = cv2.sqrt(var.astype(np.float32, copy=False))
    sig *= np.float32(sensor.max_dn / sensor.full_well_e)
    if slope is not None:
        sig *= slope
    return dn.astype(np.float32, copy=False), sig


def _bands(E, sensor, width, height, u0, v0, sigma: bool, rows: int = 512):
    """:func:`mean_and_sigma_dn` of a large ``E`` in bands of ``rows`` rows (bounded
    temporaries: the fixed pattern needs several full-size arrays)."""
    if E.shape[0] <= rows:
        return mean_and_sigma_dn(E, sensor, width, height, u0, v0, sigma)
    dn = np.empty(E.shape, np.float32)
    sig = np.empty(E.shape, np.float32) if sigma else None
    for r0 in range(0, E.shape[0], rows):
        d, s = mean_and_sigma_dn(E[r0:r0 + rows], sensor, width, height, u0, v0 + r0, sigma)
        dn[r0:r0 + rows] = d
        if sigma:
            sig[r0:r0 + rows] = s
    return dn, sig


def quantise(dn: np.ndarray, sensor: SensorSettings, clip_low: bool = True) -> np.ndarray:
    """Round to nearest and saturate to the code range (``dn`` may be overwritten).
    ``clip_low=False`` when no value can be negative (saves a pass over the frame)."""
    import cv2

    if sensor.bit_depth == 8:
        if clip_low:  # convertScaleAbs takes |x|: clip negatives first
            cv2.max(dn, 0.0, dst=dn)
        return cv2.convertScaleAbs(dn)
    dn += np.float32(0.5)
    np.clip(dn, 0.0, sensor.max_dn + 0.5, out=dn)  # (max + 0.999 rounds to 2^16 in float32)
    return dn.astype(np.uint16)


def expose_roi(E: np.ndarray, rng, sensor: SensorSettings, width: int | None = None,
               height: int | None = None, u0: int = 0, v0: int = 0) -> np.ndarray:
    """Digital numbers (h, w) uint8/uint16 of irradiance ``E`` (h, w) at pixels from
    (u0, v0) of a ``width`` x ``height`` sensor: fixed pattern, well, noise drawn for these
    pixels only (``rng`` seeds OpenCV's generator; None or ``sensor.noise=False``: the
    expected image), response, quantisation."""
    import cv2

    noisy = sensor.noise and rng is not None
    E = np.asarray(E, np.float32)
    width = E.shape[1] if width is None else width
    height = E.shape[0] if height is None else height
    dn, sig = _bands(E, sensor, width, height, u0, v0, noisy)
    if noisy:
        seed_cv_rng(rng)
        z = np.empty(dn.shape, np.float32)
        cv2.randn(z, 0.0, 1.0)
        dn += sig * z
    return quantise(dn, sensor)


_BG_CACHE: dict = {}  # (background key, sensor) -> (dn, sigma, may go negative)


def _background_dn(key, sensor: SensorSettings, background):
    """Expected DN and noise sigma of a full-frame background irradiance (cached for the
    two latest keys, read-only) and whether noise can push a value below zero (then the
    frame needs clipping). Computed in bands of rows (bounded temporaries)."""
    ck = (key, sensor)
    if ck in _BG_CACHE:
        return _BG_CACHE[ck]
    E = background()
    dn, sig = _bands(E, sensor, E.shape[1], E.shape[0], 0, 0, True)
    dn.setflags(write=False)
    sig.setflags(write=False)
    while len(_BG_CACHE) >= 2:
        _BG_CACHE.pop(next(iter(_BG_CACHE)))
    _BG_CACHE[ck] = (dn, sig, bool(np.min(dn - 12.0 * sig) < 0.0))
    return _BG_CACHE[ck]


def expose_frame(width: int, height: int, background_key, background, patches, rng,
                 sensor: SensorSettings) -> np.ndarray:
    """Full frame (height, width) uint8/uint16: the background everywhere, the patches
    ``(u0, v0, E)`` pasted, noise drawn for every pixel in one OpenCV pass.

    background_key : hashable identity of the background (the cache key);
    background : callable giving its irradiance (height, width) float32 (called once per
    key and sensor). ``rng`` None or ``sensor.noise=False``: the expected image.
    """
    import cv2

    bg_dn, bg_sig, may_go_negative = _background_dn(background_key, sensor, background)
    noisy = sensor.noise and rng is not None
    roi = []
    if noisy:
        seed_cv_rng(rng)
        z = np.empty((height, width), np.float32)
        cv2.randn(z, 0.0, 1.0)
        for u0, v0, E in patches:
            dn, sig = mean_and_sigma_dn(E, sensor, width, height, u0, v0)
            dn += sig * z[v0:v0 + E.shape[0], u0:u0 + E.shape[1]]
            roi.append((u0, v0, np.maximum(dn, 0.0, out=dn)))
        frame = np.array(bg_dn)
        cv2.accumulateProduct(z, bg_sig, frame)  # frame = bg + sigma * z in one pass
    else:
        roi = [(u0, v0, mean_and_sigma_dn(E, sensor, width, height, u0, v0, sigma=False)[0])
               for u0, v0, E in patches]
        frame = np.array(bg_dn)
        may_go_negative = False
    for u0, v0, dn in roi:
        frame[v0:v0 + dn.shape[0], u0:u0 + dn.shape[1]] = dn
    return quantise(frame, sensor, clip_low=may_go_negative)
