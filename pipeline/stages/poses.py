"""Stage 3, poses: marker poses + hand-eye transforms -> base-frame pose tables of the
calibration and the held-out configurations (``poses/poses.csv``,
``poses/validation_poses.csv``); configurations without a usable pose are listed."""

from __future__ import annotations

from pathlib import Path

from calib.utils.errors import InputError
from calib.utils.fileio import atomic_write_json
from pipeline import cache
from pipeline.context import StageContext, StagePlan

#: vision flags of a measured row that make it suspect: the identification leaves such a
#: row out from 3 sigma (calib.identify.robust.SUSPECT_THRESHOLD_SIGMA) instead of 5
SUSPECT_FLAGS = ("ambiguous-pose", "pose-mean-mismatch")


def vision_flags(table, poses_cam) -> dict:
    """Configuration -> its suspect vision flags, for the rows of ``table`` that have some."""
    out = {}
    for c in table.config:
        row = poses_cam.get(c, "marker-1")
        bad = [f for f in (row.flags if row is not None else ()) if f in SUSPECT_FLAGS]
        if bad:
            out[c] = "vision flag " + ";".join(bad)
    return out


def plan(ctx: StageContext) -> StagePlan:
    fp = {"vision": ctx.digest_of_stage("vision"), "handeye": ctx.digest_of_stage("handeye"),
          "configs": cache.file_digest(ctx.files.configs),
          "validation": cache.file_digest(ctx.files.validation_configs)}
    return StagePlan(fp, lambda work: _run(ctx, work))


def _run(ctx: StageContext, work: Path) -> tuple[dict, dict]:
    from calib.tables.posetable import write_pose_table
    from handeye.posechain import pose_table
    from handeye.poses_cam import read_poses_cam

    robot, tables, he = ctx.robot, ctx.configurations, ctx.transforms()
    pc = read_poses_cam(ctx.output_path("vision", "poses_cam"))
    res = pose_table(tables.calibration, pc, he, robot)
    write_pose_table(work / "poses.csv", res.table)
    outputs = {"poses": "poses.csv"}
    excluded = dict(res.excluded)
    n_val = 0
    val = tables.validation if ctx.files.validation_images else None
    if val is not None:
        try:
            vres = pose_table(val, pc, he, robot)
        except InputError as e:
            excluded.update({c: str(e) for c in val.config})
        else:
            write_pose_table(work / "validation_poses.csv", vres.table)
            outputs["validation"] = "validation_poses.csv"
            excluded.update(vres.excluded)
            n_val = vres.table.n
    summary = {
        "headline": f"{res.table.n} calibration and {n_val} validation poses, "
                    f"{len(excluded)} configurations excluded",
        "n_calibration": res.table.n, "n_validation": n_val, "excluded": excluded,
        "handeye_method": he.method, "handeye_trusted": he.trusted,
        "vision_flags": vision_flags(res.table, pc),
    }
    atomic_write_json(work / "summary.json", summary)
    outputs["summary"] = "summary.json"
    return summary, outputs
