"""Calibration boards (``board.json``): ChArUco and plain chessboards.

``board.json``::

    {"type": "charuco", "squares_x": 14, "squares_y": 10, "square_mm": 28.0,
     "marker_mm": 20.0, "dictionary": "DICT_5X5_100"}

    {"type": "chessboard", "inner_corners_x": 9, "inner_corners_y": 6, "square_mm": 25.0}

ChArUco: ``squares_x`` x ``squares_y`` squares of ``square_mm`` with ArUco markers of
``marker_mm`` (black border included) from ``dictionary`` (any ``cv2.aruco.DICT_*`` name) in
the white squares, in OpenCV's layout (4.6 and later): the top-left square is black, marker
ids ``0, 1, 2, ...`` (or ``marker_ids``, optional) fill the white squares row by row.
Chessboard: ``inner_corners_x`` x ``inner_corners_y`` inner corners (the corners where four
squares meet, OpenCV's ``patternSize``), squares of ``square_mm``; the whole board must be
in view (``cv2.findChessboardCornersSB``).

Board frame (OpenCV's): origin at the top-left corner of the printed board (ChArUco) or at
the first inner corner (chessboard), x to the right, y down on the print, z into the
board. Corner ids: ChArUco inner corners in OpenCV's order (row by row from the top left,
``id = row * (squares_x - 1) + column``); chessboard corners row by row as
``findChessboardCornersSB`` returns them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib.utils.errors import InputError
from calib.utils.fileio import atomic_write_json, read_json

BOARD_TYPES = ("charuco", "chessboard")
_KEYS = {
    "charuco": ("squares_x", "squares_y", "square_mm", "marker_mm", "dictionary"),
    "chessboard": ("inner_corners_x", "inner_corners_y", "square_mm"),
}


@dataclass(frozen=True)
class Board:
    """A calibration board; see the module docstring. For a chessboard ``squares_x`` and
    ``squares_y`` count squares (inner corners + 1), ``marker_mm`` is 0, ``dictionary`` ''.
    """

    type: str
    squares_x: int
    squares_y: int
    square_mm: float
    marker_mm: float = 0.0
    dictionary: str = ""
    marker_ids: tuple | None = None

    @property
    def inner_x(self) -> int:
        return self.squares_x - 1

    @property
    def inner_y(self) -> int:
        return self.squares_y - 1

    @property
    def n_corners(self) -> int:
        return self.inner_x * self.inner_y

    @property
    def n_markers(self) -> int:
        return (self.squares_x * self.squares_y) // 2 if self.type == "charuco" else 0

    @property
    def quiet_mm(self) -> float:
        """Half-width of the region about an inner corner that holds only the two chessboard
        edges: the white margin around a marker (ChArUco) or half a square (chessboard)."""
        if self.type == "charuco":
            return (self.square_mm - self.marker_mm) / 2.0
        return self.square_mm / 2.0

    def corners_mm(self) -> np.ndarray:
        """Inner corners (n, 3) in the board frame (mm), index = corner id."""
        j, i = np.mgrid[0:self.inner_y, 0:self.inner_x]
        x = (i.ravel() + 1.0) * self.square_mm
        y = (j.ravel() + 1.0) * self.square_mm
        if self.type == "chessboard":
            x, y = x - self.square_mm, y - self.square_mm
        return np.column_stack([x, y, np.zeros_like(x)])

    def ids(self) -> np.ndarray:
        """Marker ids (n_markers,) in OpenCV's placement order (ChArUco only)."""
        if self.marker_ids is not None:
            return np.asarray(self.marker_ids, dtype=np.int32)
        return np.arange(self.n_markers, dtype=np.int32)

    def cv_dictionary(self):
        import cv2

        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))

    def cv_board(self):
        """``cv2.aruco.CharucoBoard`` of a ChArUco board (mm)."""
        import cv2

        if self.type != "charuco":
            raise InputError("a chessboard has no cv2.aruco.CharucoBoard")
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_mm,
                                      self.marker_mm, self.cv_dictionary(), self.ids())

    def to_dict(self) -> dict:
        if self.type == "chessboard":
            return {"type": "chessboard", "inner_corners_x": self.inner_x,
                    "inner_corners_y": self.inner_y, "square_mm": self.square_mm}
        d = {"type": "charuco", "squares_x": self.squares_x, "squares_y": self.squares_y,
             "square_mm": self.square_mm, "marker_mm": self.marker_mm,
             "dictionary": self.dictionary}
        if self.marker_ids is not None:
            d["marker_ids"] = [int(i) for i in self.marker_ids]
        return d

    def save(self, path) -> None:
        atomic_write_json(path, self.to_dict())

    @classmethod
    def from_dict(cls, d, source="board file") -> Board:
        if not isinstance(d, dict):
            raise InputError("expected a JSON object", path=source)
        kind = d.get("type")
        if kind not in BOARD_TYPES:
            raise InputError(f"'type' must be one of {list(BOARD_TYPES)}, got {kind!r}", path=source)
        missing = [k for k in _KEYS[kind] if k not in d]
        if missing:
            raise InputError(f"{kind} board needs key(s) {missing}", path=source)
        try:
            if kind == "chessboard":
                board = cls("chessboard", _int(d, "inner_corners_x", source) + 1,
                            _int(d, "inner_corners_y", source) + 1, float(d["square_mm"]))
            else:
                ids = d.get("marker_ids")
                board = cls("charuco", _int(d, "squares_x", source), _int(d, "squares_y", source),
                            float(d["square_mm"]), float(d["marker_mm"]), str(d["dictionary"]),
                            None if ids is None else tuple(int(i) for i in ids))
        except (TypeError, ValueError) as e:
            raise InputError(f"bad value ({e})", path=source) from None
        board.validate(source)
        return board

    def validate(self, source="board") -> None:
        import cv2

        if not (np.isfinite(self.square_mm) and self.square_mm > 0):
            raise InputError(f"'square_mm' must be positive, got {self.square_mm}", path=source)
        if self.inner_x < 2 or self.inner_y < 2:
            raise InputError("a board needs at least 2 x 2 inner corners", path=source)
        if self.type != "charuco":
            return
        if not (0 < self.marker_mm < self.square_mm):
            raise InputError(f"'marker_mm' must be in (0, square_mm), got {self.marker_mm}",
                             path=source)
        if not (self.dictionary.startswith("DICT_") and hasattr(cv2.aruco, self.dictionary)):
            raise InputError(f"unknown ArUco dictionary {self.dictionary!r}", path=source)
        n_dict = self.cv_dictionary().bytesList.shape[0]
        ids = self.ids()
        if ids.size != self.n_markers or ids.min() < 0 or ids.max() >= n_dict:
            raise InputError(f"the board needs {self.n_markers} marker ids within the "
                             f"{n_dict} of {self.dictionary}", path=source)

    @classmethod
    def load(cls, path) -> Board:
        return cls.from_dict(read_json(path, "board file"), source=str(Path(path)))


def _int(d: dict, key: str, source) -> int:
    v = d[key]
    if isinstance(v, bool) or not float(v).is_integer():
        raise InputError(f"'{key}' must be an integer, got {v!r}", path=source)
    return int(v)
