"""Marker definitions (``markers.json``) and the marker frame convention.

``markers.json``::

    {"family": "aruco", "dictionary": "DICT_4X4_50",
     "markers": [{"role": "marker-1", "id": 1, "size_mm": 50.0},
                 {"role": "marker-2", "id": 2, "size_mm": 50.0}]}

``family`` is ``aruco`` (default), ``apriltag`` (dictionary e.g. ``DICT_APRILTAG_36h11``) or
``charuco`` (then each marker entry also has ``squares_x``, ``squares_y``,
``square_mm``, ``marker_mm``). ``size_mm`` is the side of the black square, border
included.

Marker frame: origin at the centre of the black square, x to the right and y up on the
printed face, z out of the face (towards a camera that sees it). Corners are ordered as
OpenCV returns them: top-left, top-right, bottom-right, bottom-left, i.e. at
``(-s/2, s/2), (s/2, s/2), (s/2, -s/2), (-s/2, -s/2)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calib.utils.errors import InputError
from calib.utils.fileio import atomic_write_json, read_json

FAMILIES = ("aruco", "apriltag", "charuco")


@dataclass(frozen=True)
class MarkerDef:
    role: str
    id: int
    size_mm: float
    extra: dict = field(default_factory=dict, compare=False)

    def corners_mm(self) -> np.ndarray:
        """Corner positions (4, 3) in the marker frame (TL, TR, BR, BL)."""
        h = self.size_mm / 2.0
        return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


@dataclass(frozen=True)
class MarkerSet:
    family: str
    dictionary: str
    markers: tuple[MarkerDef, ...]

    def by_role(self, role: str) -> MarkerDef:
        for m in self.markers:
            if m.role == role:
                return m
        raise InputError(f"no marker with role '{role}' in the marker definitions")

    def by_id(self, marker_id: int) -> MarkerDef | None:
        for m in self.markers:
            if m.id == marker_id:
                return m
        return None

    def cv_dictionary(self):
        import cv2

        name = self.dictionary
        if not hasattr(cv2.aruco, name):
            raise InputError(f"unknown marker dictionary '{name}'")
        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))

    def charuco_board(self, m: MarkerDef):
        """``cv2.aruco.CharucoBoard`` of a charuco entry (mm): ``squares_x``, ``squares_y``,
        ``square_mm``, ``marker_mm`` and optional ``marker_ids`` (default ``id, id+1, ...``)."""
        import cv2

        try:
            sx, sy = int(m.extra["squares_x"]), int(m.extra["squares_y"])
            square, mark = float(m.extra["square_mm"]), float(m.extra["marker_mm"])
        except KeyError as e:
            raise InputError(f"charuco marker {m.id} needs squares_x, squares_y, square_mm, "
                             f"marker_mm (missing {e})") from None
        n = (sx * sy) // 2
        ids = np.asarray(m.extra.get("marker_ids", np.arange(n) + m.id), dtype=np.int32)
        if ids.size != n:
            raise InputError(f"charuco marker {m.id}: marker_ids has {ids.size} entries, the "
                             f"{sx}x{sy} board has {n} markers")
        return cv2.aruco.CharucoBoard((sx, sy), square, mark, self.cv_dictionary(), ids)

    def points_mm(self, m: MarkerDef) -> np.ndarray:
        """Reference points (n, 3) in the marker frame: the four corners of a square marker,
        or a charuco board's inner chessboard corners in OpenCV's id order (board centre
        origin, y up: OpenCV's board frame has its origin top-left and y down)."""
        if self.family != "charuco":
            return m.corners_mm()
        board = self.charuco_board(m)
        sx, sy = board.getChessboardSize()
        s = board.getSquareLength()
        P = np.asarray(board.getChessboardCorners(), dtype=float).reshape(-1, 3)
        return np.column_stack([P[:, 0] - sx * s / 2, sy * s / 2 - P[:, 1], np.zeros(len(P))])

    def bits(self, marker_id: int) -> np.ndarray:
        """Marker image as a (cells, cells) array of 0/1 (border included), 1 = white."""
        import cv2

        d = self.cv_dictionary()
        cells = d.markerSize + 2
        img = cv2.aruco.generateImageMarker(d, int(marker_id), cells)
        return (img > 127).astype(np.uint8)

    def to_dict(self) -> dict:
        return {
            "family": self.family,
            "dictionary": self.dictionary,
            "markers": [
                {"role": m.role, "id": int(m.id), "size_mm": float(m.size_mm), **m.extra}
                for m in self.markers
            ],
        }

    def save(self, path) -> None:
        atomic_write_json(path, self.to_dict())

    @classmethod
    def from_dict(cls, d: dict, source="marker file") -> MarkerSet:
        fam = d.get("family", "aruco")
        if fam not in FAMILIES:
            raise InputError(f"unknown marker family '{fam}' (expected one of {FAMILIES})",
                             path=source)
        try:
            ms = []
            for m in d["markers"]:
                extra = {k: v for k, v in m.items() if k not in ("role", "id", "size_mm")}
                ms.append(MarkerDef(str(m["role"]), int(m["id"]), float(m["size_mm"]), extra))
        except (KeyError, TypeError, ValueError) as e:
            raise InputError(f"bad marker entry ({e})", path=source) from None
        ids = [m.id for m in ms]
        if len(set(ids)) != len(ids):
            raise InputError("duplicate marker ids", path=source)
        if any(m.size_mm <= 0 for m in ms):
            raise InputError("size_mm must be positive", path=source)
        default_dict = "DICT_APRILTAG_36h11" if fam == "apriltag" else "DICT_4X4_50"
        return cls(fam, str(d.get("dictionary", default_dict)), tuple(ms))

    @classmethod
    def load(cls, path) -> MarkerSet:
        return cls.from_dict(read_json(path, "marker file"), source=str(Path(path)))


def default_markers(size_mm: float = 50.0) -> MarkerSet:
    """Marker-1 (id 1, on the arm) and marker-2 (id 2, beside the base), 4x4 ArUco, 50 mm."""
    return MarkerSet("aruco", "DICT_4X4_50",
                     (MarkerDef("marker-1", 1, size_mm), MarkerDef("marker-2", 2, size_mm)))
