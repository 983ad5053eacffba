"""The camera's measured response: digital numbers against light, to linearise frames.

The partial-area edge corners (vision/corners.py) are exact only when the grey level is
an affine function of the light a pixel collects. A real sensor bends a little (its
integral non-linearity, 0.1-1 % of full scale in EMVA 1288 reports, moves the edges of a
marker by about 0.015 px per 0.6 %: 10 um of depth at 400 mm) and a camera with a display
gamma bends a lot (gamma 2.2: 0.6 px, 0.4 mm). When the response is known (a flat-field
sweep over exposure times, the EMVA 1288 linearity measurement), ``camera.json`` carries it
and vision maps every frame back to a linear signal before the edge fit::

    "response": {"dn": [2.6, 10.4, ..., 255.0], "signal": [0.0, 0.03125, ..., 1.0]}

``dn``: mean output (digital numbers of the image's bit depth, pedestal included) at the
light ``signal`` (any linear unit: exposure time, irradiance, fraction of full well), both
increasing, at least 2 points; grey levels between the points are interpolated linearly,
beyond them held at the end values. :meth:`Response.linearise` returns the frame as
float32 in digital numbers of a linear sensor with the same range (``dn[0]`` at the first
signal, ``dn[-1]`` at the last), so noise levels keep their scale.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from calib.utils.errors import InputError

__all__ = ["Response"]


@dataclass(frozen=True)
class Response:
    """A monotone response table (see the module docstring): ``dn`` (n,) and ``signal``
    (n,) increasing."""

    dn: tuple
    signal: tuple

    def __post_init__(self):
        dn, sig = np.asarray(self.dn, float), np.asarray(self.signal, float)
        if dn.ndim != 1 or dn.shape != sig.shape or len(dn) < 2:
            raise InputError("response: 'dn' and 'signal' need the same length (>= 2)")
        if not (np.all(np.isfinite(dn)) and np.all(np.isfinite(sig))):
            raise InputError("response: values must be finite")
        if np.any(np.diff(dn) <= 0) or np.any(np.diff(sig) <= 0):
            raise InputError("response: 'dn' and 'signal' must both increase")

    @classmethod
    def from_dict(cls, d, source="camera file") -> Response:
        try:
            return cls(tuple(float(x) for x in d["dn"]), tuple(float(x) for x in d["signal"]))
        except (KeyError, TypeError, ValueError) as e:
            raise InputError(f"'response' needs lists 'dn' and 'signal' ({e})", path=source) from None
        except InputError as e:
            raise InputError(str(e), path=source) from None

    def to_dict(self) -> dict:
        return {"dn": [float(x) for x in self.dn], "signal": [float(x) for x in self.signal]}

    def linear_dn(self, dn: np.ndarray) -> np.ndarray:
        """Grey levels ``dn`` (any shape) mapped to the linear sensor's digital numbers."""
        d, s = np.asarray(self.dn, float), np.asarray(self.signal, float)
        sig = np.interp(np.asarray(dn, float), d, s)
        return d[0] + (sig - s[0]) * ((d[-1] - d[0]) / (s[-1] - s[0]))

    def linearise(self, image: np.ndarray) -> np.ndarray:
        """The frame (H, W) as float32 linear digital numbers: a lookup table per code
        value for 8- and 16-bit frames, interpolation otherwise."""
        import cv2

        img = np.asarray(image)
        if img.dtype == np.uint8:
            return cv2.LUT(img, _lut(self, 8).reshape(1, 256))
        if img.dtype == np.uint16:
            return _lut(self, 16)[img]
        return self.linear_dn(img).astype(np.float32)


@functools.lru_cache(maxsize=8)
def _lut(response: Response, bits: int) -> np.ndarray:
    lut = response.linear_dn(np.arange(1 << bits)).astype(np.float32)
    lut.setflags(write=False)
    return lut
