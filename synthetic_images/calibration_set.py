"""The camera-calibration images of a synthetic dataset (``calibration/``).

A lab calibrates its camera from pictures of a board before the experiment; the synthetic
dataset ships them: ``calibration/board.json`` (vision/board.py format) and
``calibration/images/000.png ...`` of the board at 250-600 mm through the *true* camera,
rendered by synthetic_images/board_render.py (its own lens model and geometry, independent
of vision; the true lens's beyond-model field included, synthetic_images/lens.py).
``elastocal run``'s ``intrinsics`` stage calibrates from them; the views' truth
(poses, exact corners) goes to ``truth/calibration_views.json``.

Frames are rendered in parallel (one process per worker, each frame seeded on its own, so
the images do not depend on the number of workers).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib.utils.fileio import atomic_write_bytes
from calib.utils.workers import WorkerPool
from synthetic_images.board_render import (
    BoardRenderSettings,
    BoardView,
    board_poses,
    render_board_image,
    true_corners,
    write_views_truth,
)
from synthetic_images.lens import LensField, lens_field, with_lens_field
from synthetic_images.sensor import SensorSettings

__all__ = ["CALIBRATION_BOARD", "CalibrationSet", "write_calibration_set"]

#: the board of the synthetic calibration: 14 x 10 ChArUco squares of 28 mm (392 x 280 mm),
#: 20 mm DICT_5X5_100 markers -- it fills the view at 250 mm and a quarter of it at 600 mm
CALIBRATION_BOARD = {"type": "charuco", "squares_x": 14, "squares_y": 10, "square_mm": 28.0,
                     "marker_mm": 20.0, "dictionary": "DICT_5X5_100"}
DISTANCES_MM = (250.0, 600.0)


@dataclass(frozen=True)
class CalibrationSet:
    """What :func:`write_calibration_set` wrote: the board file, the images folder, the
    number of frames and their total size (bytes)."""

    board: Path
    images: Path
    n_frames: int
    bytes_written: int


def render_settings(camera, sensor: SensorSettings | None = None) -> BoardRenderSettings:
    """The renderer's defaults through ``sensor`` (the marker frames' sensor: one camera;
    default the linear one), with the finely rendered patch about every inner corner
    (30 px half-width on the 5120-px sensor) shrunk with a reduced-scale camera, to no less
    than 8 px: its cost is per corner, not per pixel."""
    return BoardRenderSettings(corner_patch_px=int(np.clip(round(30 * camera.width / 5120), 8, 30)),
                               sensor=sensor)


def _png_params() -> list:
    """PNG encoding as the marker pictures' default (synthetic_images/render.py): zlib level
    1, SUB filter, Huffman only (on a noisy 5120 x 5120 frame 20 % faster and 17 % smaller
    than level 1 alone)."""
    import cv2

    return [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_SUB,
            cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY]


def _render_frame(task) -> dict:
    """One board frame (runs in a worker): render, write the PNG, return its truth."""
    import cv2

    from vision.board import Board
    from vision.camera import Camera

    cv2.setNumThreads(1)
    camera = with_lens_field(Camera.from_dict(task["camera"]),
                             LensField.from_dict(task["lens_field"]))
    board = Board.from_dict(task["board"])
    T = np.asarray(task["T_c_b"], float)
    rng = np.random.default_rng(np.random.SeedSequence(task["seed"]))
    settings = BoardRenderSettings(**{**task["settings"], "sensor": SensorSettings.from_dict(
        task["settings"]["sensor"])})
    sigma = float(rng.uniform(*settings.blur_sigma_px))
    img = render_board_image(camera, board, T, rng, settings, sigma)
    ok, png = cv2.imencode(".png", img, _png_params())
    if not ok:
        raise RuntimeError("PNG encoding of a calibration frame failed")
    atomic_write_bytes(task["path"], png.tobytes())
    ids, uv = true_corners(camera, board, T)
    return {"name": Path(task["path"]).name, "T_c_b": T, "ids": ids, "uv": uv,
            "sigma": sigma, "bytes": len(png)}


def _map(fn, tasks: list, workers: int, progress: bool) -> list:
    """``[fn(t) for t in tasks]`` in ``workers`` spawned processes (calib.utils.workers'
    pool, as the marker pictures: a Ctrl-C leaves no worker and no traceback) or here."""
    from tqdm import tqdm

    bar = tqdm(total=len(tasks), unit="frame", desc="calibration board", disable=not progress)
    try:
        if workers <= 1 or len(tasks) <= 1:
            out = []
            for t in tasks:
                out.append(fn(t))
                bar.update(1)
            return out
        with WorkerPool(min(workers, len(tasks)), start_method="spawn") as pool:
            return pool.map(fn, tasks, done=lambda i, r: bar.update(1))
    finally:
        bar.close()


def write_calibration_set(dataset_dir, camera, n_frames: int = 20, seed: int = 0,
                          workers: int = 2, progress: bool = True,
                          truth_dir=None, sensor: SensorSettings | None = None) -> CalibrationSet:
    """Render ``n_frames`` views of :data:`CALIBRATION_BOARD` through ``camera`` (the true
    camera, any scale) and ``sensor`` (the marker frames' sensor; default linear) into
    ``dataset_dir/calibration/`` and their truth into ``truth_dir/calibration_views.json``
    (default ``dataset_dir/truth``)."""
    from vision.board import Board

    folder = Path(dataset_dir) / "calibration"
    images = folder / "images"
    images.mkdir(parents=True, exist_ok=True)
    board = Board.from_dict(CALIBRATION_BOARD)
    board.save(folder / "board.json")
    settings = render_settings(camera, sensor)
    seeds = np.random.SeedSequence([seed, 1999]).spawn(n_frames + 1)
    poses = board_poses(camera, board, n_frames, DISTANCES_MM, np.random.default_rng(seeds[0]))
    field = lens_field(camera)
    field_d = None if field is None else field.to_dict()
    tasks = [{"camera": camera.to_dict(), "lens_field": field_d, "board": board.to_dict(),
              "T_c_b": T.tolist(),
              "seed": [int(x) for x in s.generate_state(4)], "path": str(images / f"{i:03d}.png"),
              "settings": {"corner_patch_px": settings.corner_patch_px,
                           "sensor": settings.sensor.to_dict()}}
             for i, (T, s) in enumerate(zip(poses, seeds[1:]))]
    results = _map(_render_frame, tasks, workers, progress)
    views = [BoardView(r["name"], r["T_c_b"], r["ids"], r["uv"], r["sigma"]) for r in results]
    tdir = Path(truth_dir) if truth_dir is not None else Path(dataset_dir) / "truth"
    write_views_truth(tdir / "calibration_views.json", camera, board, settings, views)
    return CalibrationSet(folder / "board.json", images, n_frames,
                          sum(r["bytes"] for r in results))
