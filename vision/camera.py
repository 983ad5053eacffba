"""Pinhole camera with Brown-Conrady distortion, stored as ``camera.json``.

``camera.json`` (OpenCV conventions: pixel (0, 0) is the *centre* of the top-left pixel,
x to the right, y down, camera z forward)::

    {"model": "opencv-brown-conrady", "width": 5120, "height": 5120,
     "fx": 6384.0, "fy": 6384.0, "cx": 2559.5, "cy": 2559.5,
     "dist": [k1, k2, p1, p2, k3],          # OpenCV order
     "pixel_size_um": 2.5, "focal_length_mm": 15.96,
     "response": {"dn": [...], "signal": [...]}}   # optional (vision/response.py)

``response`` (optional): the measured output against light; vision linearises the frames
with it before the edge corners (vision/response.py).

COLMAP puts pixel centres at +0.5 (its (0, 0) is the top-left *corner*): use
:meth:`Camera.to_colmap` / :func:`pixels_opencv_to_colmap` when talking to pycolmap.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calib.utils.errors import InputError
from calib.utils.fileio import atomic_write_json, read_json
from vision.response import Response

CAMERA_MODEL = "opencv-brown-conrady"


@dataclass(frozen=True)
class Camera:
    """Intrinsics (pixels) and distortion of one camera; see the module docstring."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple = (0.0, 0.0, 0.0, 0.0, 0.0)
    pixel_size_um: float | None = None
    focal_length_mm: float | None = None
    extra: dict = field(default_factory=dict, compare=False)
    response: Response | None = field(default=None, compare=False)

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix (OpenCV)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        return np.asarray(self.dist, dtype=float)

    @classmethod
    def from_sensor(cls, width: int, height: int, pixel_size_um: float, focal_length_mm: float,
                    dist=(0.0, 0.0, 0.0, 0.0, 0.0)) -> Camera:
        """Camera from pixel count, pixel pitch and focal length, principal point centred."""
        f_px = focal_length_mm * 1000.0 / pixel_size_um
        return cls(width, height, f_px, f_px, (width - 1) / 2.0, (height - 1) / 2.0,
                   tuple(float(d) for d in dist), pixel_size_um, focal_length_mm)

    def fov_deg(self) -> tuple[float, float]:
        """Horizontal and vertical field of view (deg), ignoring distortion."""
        return (float(np.degrees(2 * np.arctan(self.width / 2 / self.fx))),
                float(np.degrees(2 * np.arctan(self.height / 2 / self.fy))))

    def project(self, points_c: np.ndarray) -> np.ndarray:
        """Pixel coordinates (..., 2) of points (..., 3) given in the camera frame (mm)."""
        import cv2

        P = np.asarray(points_c, dtype=float).reshape(-1, 3)
        uv, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), self.K, self.dist_coeffs)
        return uv.reshape(np.shape(points_c)[:-1] + (2,))

    def undistort_pixels(self, uv: np.ndarray) -> np.ndarray:
        """Ideal (distortion-free) pixel coordinates of distorted pixels (..., 2)."""
        import cv2

        pts = np.asarray(uv, dtype=float).reshape(-1, 1, 2)
        out = cv2.undistortPoints(
            pts, self.K, self.dist_coeffs, None, self.K,
            criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14),
        )
        return out.reshape(np.shape(uv))

    def to_dict(self) -> dict:
        d = {
            "model": CAMERA_MODEL,
            "width": int(self.width),
            "height": int(self.height),
            "fx": float(self.fx),
            "fy": float(self.fy),
            "cx": float(self.cx),
            "cy": float(self.cy),
            "dist": [float(x) for x in self.dist],
        }
        if self.pixel_size_um is not None:
            d["pixel_size_um"] = float(self.pixel_size_um)
        if self.focal_length_mm is not None:
            d["focal_length_mm"] = float(self.focal_length_mm)
        if self.response is not None:
            d["response"] = self.response.to_dict()
        return d

    def distort_normalized(self, xy: np.ndarray) -> np.ndarray:
        """Distorted pixels (..., 2) of ideal normalised image coordinates ``x/z, y/z`` (..., 2)."""
        import cv2

        xy = np.asarray(xy, dtype=float)
        P = np.concatenate([xy.reshape(-1, 2), np.ones((xy.size // 2, 1))], axis=1)
        uv, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), self.K, self.dist_coeffs)
        return uv.reshape(xy.shape)

    def distort_pixels(self, uv_ideal: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`undistort_pixels`: distorted pixels (..., 2) of ideal pixels."""
        uv_ideal = np.asarray(uv_ideal, dtype=float)
        xy = np.stack([(uv_ideal[..., 0] - self.cx) / self.fx,
                       (uv_ideal[..., 1] - self.cy) / self.fy], axis=-1)
        return self.distort_normalized(xy)

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.dist_coeffs != 0.0))

    def scaled(self, factor: float) -> Camera:
        """The same lens on a sensor with ``factor`` times as many pixels per side (e.g.
        0.25 for a 1280 x 1280 stand-in of the 5120 x 5120 camera): focal lengths in pixels
        scale by ``factor``, the principal point keeps its place on the sensor (pixel
        centres at integers), distortion (normalised coordinates) is unchanged."""
        w = int(round(self.width * factor))
        h = int(round(self.height * factor))
        sx, sy = w / self.width, h / self.height
        pix = None if self.pixel_size_um is None else self.pixel_size_um / sx
        return Camera(w, h, self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5,
                      (self.cy + 0.5) * sy - 0.5, tuple(self.dist), pix, self.focal_length_mm,
                      response=self.response)

    def to_colmap(self) -> dict:
        """Parameters for a pycolmap ``Camera``, principal point shifted by +0.5 px to
        COLMAP's pixel-corner origin.

        Model ``OPENCV`` (fx, fy, cx, cy, k1, k2, p1, p2) when k3..k6 are zero, else
        ``FULL_OPENCV`` (fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6, the same rational
        model as OpenCV's 8 coefficients). OpenCV's thin-prism and tilt terms (12 or 14
        coefficients) have no COLMAP counterpart: non-zero ones raise ``InputError``.
        """
        d = list(self.dist) + [0.0] * (14 - len(self.dist))
        if any(abs(x) > 0 for x in d[8:]):
            raise InputError("COLMAP has no thin-prism / tilted-sensor distortion "
                             "(OpenCV coefficients s1..s4, tx, ty must be zero)")
        k1, k2, p1, p2, k3, k4, k5, k6 = d[:8]
        base = [self.fx, self.fy, self.cx + 0.5, self.cy + 0.5, k1, k2, p1, p2]
        if any(abs(x) > 0 for x in (k3, k4, k5, k6)):
            return {"model": "FULL_OPENCV", "width": int(self.width), "height": int(self.height),
                    "params": base + [k3, k4, k5, k6]}
        return {"model": "OPENCV", "width": int(self.width), "height": int(self.height),
                "params": base}

    def to_pycolmap(self):
        """A ``pycolmap.Camera`` (see :meth:`to_colmap`)."""
        import pycolmap

        d = self.to_colmap()
        return pycolmap.Camera(model=d["model"], width=d["width"], height=d["height"],
                               params=d["params"])

    @classmethod
    def from_colmap(cls, model: str, width: int, height: int, params) -> Camera:
        """Inverse of :meth:`to_colmap` for COLMAP models SIMPLE_PINHOLE, PINHOLE,
        SIMPLE_RADIAL, RADIAL, OPENCV and FULL_OPENCV (principal point shifted by -0.5)."""
        p = [float(x) for x in params]
        model = str(model).upper()
        if model == "SIMPLE_PINHOLE":
            f, cx, cy = p
            fx, fy, dist = f, f, (0.0,) * 5
        elif model == "PINHOLE":
            fx, fy, cx, cy = p
            dist = (0.0,) * 5
        elif model == "SIMPLE_RADIAL":
            f, cx, cy, k1 = p
            fx, fy, dist = f, f, (k1, 0.0, 0.0, 0.0, 0.0)
        elif model == "RADIAL":
            f, cx, cy, k1, k2 = p
            fx, fy, dist = f, f, (k1, k2, 0.0, 0.0, 0.0)
        elif model == "OPENCV":
            fx, fy, cx, cy, k1, k2, p1, p2 = p
            dist = (k1, k2, p1, p2, 0.0)
        elif model == "FULL_OPENCV":
            fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6 = p
            dist = (k1, k2, p1, p2, k3, k4, k5, k6)
        else:
            raise InputError(f"COLMAP camera model {model!r} is not supported")
        return cls(int(width), int(height), fx, fy, cx - 0.5, cy - 0.5, tuple(dist))

    def save(self, path) -> None:
        atomic_write_json(path, self.to_dict())

    @classmethod
    def from_dict(cls, d: dict, source="camera file") -> Camera:
        if d.get("model", CAMERA_MODEL) != CAMERA_MODEL:
            raise InputError(f"unsupported camera model {d.get('model')!r} "
                             f"(expected {CAMERA_MODEL})", path=source)
        try:
            dist = tuple(float(x) for x in d.get("dist", (0, 0, 0, 0, 0)))
            if len(dist) not in (4, 5, 8, 12, 14):
                raise InputError(f"'dist' has {len(dist)} coefficients (OpenCV takes 4, 5, 8, "
                                 "12 or 14)", path=source)
            response = (Response.from_dict(d["response"], source)
                        if d.get("response") is not None else None)
            cam = cls(int(d["width"]), int(d["height"]), float(d["fx"]), float(d["fy"]),
                      float(d["cx"]), float(d["cy"]), dist, d.get("pixel_size_um"),
                      d.get("focal_length_mm"), response=response)
        except KeyError as e:
            raise InputError(f"missing key {e}", path=source) from None
        except (TypeError, ValueError) as e:
            raise InputError(f"bad value ({e})", path=source) from None
        vals = [cam.fx, cam.fy, cam.cx, cam.cy, *cam.dist]
        if cam.width <= 0 or cam.height <= 0 or cam.fx <= 0 or cam.fy <= 0 or not np.all(
            np.isfinite(vals)
        ):
            raise InputError("width, height, fx, fy must be positive and all values finite",
                             path=source)
        return cam

    @classmethod
    def load(cls, path) -> Camera:
        return cls.from_dict(read_json(path, "camera file"), source=str(Path(path)))


def paper_camera(dist=(-0.05, 0.02, 0.0, 0.0, 0.0)) -> Camera:
    """The camera of the paper's Table 5: 5120 x 5120 pixels of 2.5 um, f = 15.96 mm
    (fx = fy = 6384 px; the paper's quoted FOV does not fit a square sensor, see NOTES.md),
    with a mild barrel distortion."""
    return Camera.from_sensor(5120, 5120, 2.5, 15.96, dist)


def pixels_opencv_to_colmap(uv: np.ndarray) -> np.ndarray:
    """OpenCV pixel coordinates -> COLMAP's (+0.5)."""
    return np.asarray(uv, dtype=float) + 0.5


def pixels_colmap_to_opencv(uv: np.ndarray) -> np.ndarray:
    """COLMAP pixel coordinates -> OpenCV's (-0.5)."""
    return np.asarray(uv, dtype=float) - 0.5
