"""Stage 1, vision: image folders -> averaged marker poses per configuration
(``vision/poses_cam.csv``), one configuration per task of the run's executor."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from calib.utils.errors import InputError
from calib.utils.fileio import atomic_write_json
from pipeline import cache
from pipeline.context import StageContext, StagePlan

#: the columns of poses_cam.csv the summary keeps per marker and configuration
SUMMARY_COLUMNS = ("config", "role", "frames_found", "frames_used", "frames_rejected",
                   "std_x_mm", "std_y_mm", "std_z_mm", "std_rot_rad", "reproj_rms_px", "flags")


def process_config_task(args):
    """One configuration (picklable, for the executor): ``vision.folder.process_config(*args)``."""
    from vision.folder import process_config

    return process_config(*args)


def plan(ctx: StageContext) -> StagePlan:
    from vision.folder import dataset_inputs

    # the camera of the intrinsics stage (calibrated), not the dataset's camera.json
    inp = replace(dataset_inputs(ctx.dataset), camera=ctx.camera())
    val = ctx.configurations.validation if not ctx.files.validation_images else None
    if val is not None and inp.configs:
        # held-out configurations without pictures: validated on the true arm only
        skip = set(val.config)
        inp = replace(inp, configs=[c for c in inp.configs if c not in skip])
    fp = {
        "images": ctx.digests.tree(inp.images_dir),
        "manifest": cache.file_digest(ctx.dataset / "dataset.json"),
        "camera": ctx.digest_of_stage("intrinsics"),
        "markers": cache.file_digest(ctx.files.path("markers", "markers.json")),
        "configs": inp.configs,
    }
    return StagePlan(fp, lambda work: _run(ctx, inp, work))


def _tasks(inp) -> tuple[list[tuple], list[str]]:
    """process_config arguments for every configuration, then for the image folders that
    are in no table (set-up configurations may live there); and those folders' names."""
    images = inp.images_dir
    if not images.is_dir():
        raise InputError("image folder not found", path=images)
    folders = sorted(p.name for p in images.iterdir() if p.is_dir())
    configs = list(inp.configs or folders)
    known = set(configs)
    extra = [f for f in folders if f not in known]
    tasks = [(c, images / c, inp.camera, inp.markers, None, True) for c in configs]
    tasks += [(f, images / f, inp.camera, inp.markers, None, False) for f in extra]
    return tasks, extra


def _summary(vr) -> dict:
    per_marker = []
    for c in vr.configs:
        for m in c.markers:
            r = m.row()
            per_marker.append({k: r.get(k) for k in SUMMARY_COLUMNS})
    n_frames = sum(c.n_frames for c in vr.configs)
    return {
        "headline": f"{len(vr.configs)} configurations, {n_frames} frames, "
                    f"{len(vr.unusable())} without a usable marker",
        "n_configs": len(vr.configs), "n_frames": n_frames,
        "unusable": vr.unusable(),
        "issues": [str(i) for i in vr.all_issues()],
        "per_marker": per_marker,
        "repeatability_per_frame": {
            str(mid): {"n_configs": p.n_configs, "dof": p.dof,
                       "std_x_mm": float(p.std_per_frame[0]),
                       "std_y_mm": float(p.std_per_frame[1]),
                       "std_z_mm": float(p.std_per_frame[2]),
                       "std_rot_rad": float(np.sqrt(np.mean(p.std_per_frame[3:] ** 2)))}
            for mid, p in sorted(vr.repeatability.items())},
    }


def _run(ctx: StageContext, inp, work: Path) -> tuple[dict, dict]:
    from vision.folder import Issue, VisionResult

    tasks, extra = _tasks(inp)
    results = ctx.executor.map(process_config_task, tasks, desc="vision (configurations)")
    issues = [Issue("not-in-table", f, "image folder is in no configuration table")
              for f in extra]
    vr = VisionResult.from_configs(results, issues)
    vr.write(work / "poses_cam.csv")
    summary = _summary(vr)
    atomic_write_json(work / "vision.json", summary)
    return summary, {"poses_cam": "poses_cam.csv", "summary": "vision.json"}
