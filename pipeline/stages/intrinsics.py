"""Stage 1, intrinsics: the camera every later stage uses (``intrinsics/camera.json``).

With calibration images (``calibration/board.json`` and ``calibration/images/``,
docs/DATASET.md) the camera is calibrated from them (vision/intrinsics.py: the board's
corners one frame per task of the run's executor, then the bundle with covariance); the
dataset's camera.json is only checked against their size and reported next to the result
(its ``response``, if any, is kept: the board pictures do not measure it).
Without them the dataset's camera.json is used as it is, and the report says so."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from calib.utils.errors import InputError
from calib.utils.fileio import atomic_write_json
from pipeline import cache
from pipeline.context import StageContext, StagePlan

#: the distortion model of the calibration (vision/bundle.py MODELS)
MODEL = "brown"
UNCALIBRATED = "camera not calibrated: datasheet values"


def corner_task(args):
    """Board corners of one frame (picklable, for the executor): ``(name, FrameCorners or
    None, (width, height))``."""
    from vision.board import Board
    from vision.intrinsics import frame_corners, read_frame

    name, path, board_d = args
    img = read_frame(path)
    return name, frame_corners(name, img, Board.from_dict(board_d)), (img.shape[1], img.shape[0])


def plan(ctx: StageContext) -> StagePlan:
    board, images = ctx.files.calibration
    fp = {"camera": cache.file_digest(ctx.files.camera), "model": MODEL,
          "board": cache.file_digest(board) if board else "",
          "images": ctx.digests.tree(images) if images else ""}
    return StagePlan(fp, lambda work: _run(ctx, board, images, work))


def _run(ctx: StageContext, board_path, images, work: Path) -> tuple[dict, dict]:
    from vision.camera import Camera

    given = Camera.load(ctx.files.camera)
    if board_path is None:
        given.save(work / "camera.json")
        summary = {"headline": f"{UNCALIBRATED} ({ctx.files.camera.name}: no calibration "
                               "images in the dataset)",
                   "calibrated": False, "camera": given.to_dict()}
        atomic_write_json(work / "intrinsics.json", summary)
        return summary, {"camera": "camera.json", "summary": "intrinsics.json"}
    res = _calibrate(ctx, board_path, images, given)
    if given.response is not None:  # the sensor's measured response is not in the images
        res = replace(res, camera=replace(res.camera, response=given.response))
    res.save(work / "camera.json")
    res.plot(work / "calibration.png")
    atomic_write_json(work / "covariance.json", {
        "names": list(res.bundle.names), "matrix": np.asarray(res.bundle.cov),
        "note": "covariance of the calibrated intrinsics (px^2 for fx, fy, cx, cy; "
                "distortion unitless), s^2 (J^T J)^-1 of the bundle"})
    summary = _summary(res, given)
    atomic_write_json(work / "intrinsics.json", summary)
    return summary, {"camera": "camera.json", "summary": "intrinsics.json",
                     "covariance": "covariance.json", "plot": "calibration.png"}


def _calibrate(ctx: StageContext, board_path: Path, images: Path, given):
    """The calibration from the board images (corners per frame on the executor)."""
    from vision.board import Board
    from vision.intrinsics import calibrate_from_corners, list_images

    board = Board.load(board_path)
    files = list_images(images)
    tasks = [(p.name, str(p), board.to_dict()) for p in files]
    found = ctx.executor.map(corner_task, tasks, desc="intrinsics (board frames)")
    sizes = {size for _, _, size in found}
    if sizes != {(given.width, given.height)}:
        w, h = sorted(sizes)[0]
        raise InputError(f"calibration images are {w}x{h} px, camera.json says "
                         f"{given.width}x{given.height}", path=images)
    frames = [fc for _, fc, _ in found if fc is not None]
    missing = [name for name, fc, _ in found if fc is None]
    return calibrate_from_corners(frames, board, (given.width, given.height), MODEL, missing)


def _summary(res, given) -> dict:
    """The stage summary: the calibrated camera, its 1-sigma, and how far the camera.json
    of the dataset (typically a datasheet) was from it."""
    cam = res.camera
    used = sum(f.status == "used" for f in res.frames)
    df = (0.5 * (cam.fx + cam.fy) / (0.5 * (given.fx + given.fy)) - 1.0)
    dc = float(np.hypot(cam.cx - given.cx, cam.cy - given.cy))
    unc = res.uncertainty_summary()
    return {
        "headline": f"calibrated from {used} of {len(res.frames)} board frames: fx {cam.fx:.2f} "
                    f"+/- {res.std['fx']:.2f} px, reprojection RMS {res.reprojection_rms_px:.4f} px, "
                    f"projection 1-sigma <= {unc['max_px']:.3f} px; camera.json was "
                    f"{100 * df:+.2f} % in focal length and {dc:.1f} px in principal point off",
        "calibrated": True, "camera": cam.to_dict(),
        "std": {k: float(v) for k, v in res.std.items()},
        "reprojection_rms_px": res.reprojection_rms_px, "frames_used": used,
        "frames": len(res.frames), "notes": list(res.notes),
        "projection_uncertainty": unc,
        "given_camera": given.to_dict(), "focal_vs_given_rel": df, "principal_point_vs_given_px": dc,
    }
