"""Stage 2, hand-eye: tracker files + marker poses -> ``^cT_0`` and ``^KT_m1``
(``handeye/handeye.json``). Without tracker files: ``^cT_0`` from the camera's view of
marker-2 and ``^KT_m1`` by design (:func:`pipeline.handeye_file.fallback_handeye`)."""

from __future__ import annotations

from pathlib import Path

from calib.utils.errors import InputError
from calib.utils.fileio import atomic_write_json
from pipeline import cache
from pipeline.context import StageContext, StagePlan
from pipeline.handeye_file import fallback_handeye

FALLBACK_HEADLINE = ("NO TRACKER DATA: T_c_0 from the camera's view of marker-2, T_K_m1 from "
                     "its design value (its error is identified with the 'marker' effect)")


def plan(ctx: StageContext) -> StagePlan:
    f = ctx.files
    fp = {
        "vision": ctx.digest_of_stage("vision"),
        "tracker": ctx.digests.tree(f.tracker),
        "force": ctx.options.force_handeye,
        "setup": cache.file_digest(f.setup),
        "robot": cache.file_digest(f.robot),
    }
    return StagePlan(fp, lambda work: _run(ctx, work))


def _run(ctx: StageContext, work: Path) -> tuple[dict, dict]:
    poses_cam = ctx.output_path("vision", "poses_cam")
    tracker = ctx.files.tracker
    if tracker.is_dir() and any(tracker.iterdir()):
        summary = _tracker_route(ctx, poses_cam, work / "handeye.json")
    else:
        atomic_write_json(work / "handeye.json", fallback_handeye(ctx.files.setup, poses_cam))
        summary = {"headline": FALLBACK_HEADLINE, "fallback": True, "trusted": False,
                   "warnings": [f"no tracker files in {tracker}: the marker-on-flange "
                                "transform is only known by design; the identification "
                                "adds the 'marker' effect to absorb its error"],
                   "summary_text": ""}
    atomic_write_json(work / "summary.json", summary)
    return summary, {"handeye": "handeye.json", "summary": "summary.json"}


def _tracker_route(ctx: StageContext, poses_cam: Path, path: Path) -> dict:
    """``elastocal handeye`` on the dataset; an untrusted result stops the run with its own
    message (``--force-handeye`` to go on)."""
    from handeye.chain import HandEyeOptions, compute_handeye, dataset_files
    from vision.markers import MarkerSet

    options = HandEyeOptions(force=True) if ctx.options.force_handeye else None
    try:
        markers_path = dataset_files(ctx.dataset).markers
        markers = MarkerSet.load(markers_path) if markers_path.is_file() else None
        res = compute_handeye(ctx.dataset, poses_cam, options, markers)
    except InputError as e:
        raise InputError(f"hand-eye: {e} (in 'elastocal run' the option is "
                         "--force-handeye)") from e
    res.save(path)
    return {"headline": f"T_c_0 by the {res.T_c_0.method} route; T_K_m1 from the tracker"
                        + ("" if res.trusted else " (FORCED, untrusted)"),
            "fallback": False, "trusted": res.trusted,
            "warnings": list(res.warnings) + list(res.untrusted_reasons),
            "summary_text": res.summary()}
