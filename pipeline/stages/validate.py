"""Stage 5, validate: held-out residuals, compensation on the true arm (synthetic data)
and held-out payloads (``validate/validation.json``; see :mod:`pipeline.validation`)."""

from __future__ import annotations

from pathlib import Path

from calib.utils.fileio import atomic_write_json
from pipeline import cache
from pipeline.chain_truth import (
    handeye_vs_truth,
    intrinsics_vs_truth,
    pose_table_vs_truth,
    vision_vs_truth,
)
from pipeline.context import StageContext, StagePlan
from pipeline.truthio import has_truth, load_true_robot, measured_frame_convention
from pipeline.validation import compensated_on_true_arm, heldout_loads, measured_holdout


def plan(ctx: StageContext) -> StagePlan:
    truth = ctx.dataset / "truth"
    o = ctx.options
    fp = {"identify": ctx.digest_of_stage("identify"), "poses": ctx.digest_of_stage("poses"),
          **{s: ctx.digest_of_stage(s) for s in ("intrinsics", "vision", "handeye")},
          "method": o.method, "order": o.order,
          **{f: cache.file_digest(truth / f) for f in (
              "truth.json", "validation_poses_true.csv", "camera.json", "poses_true.csv",
              "marker_poses_true.csv", "tracker_truth.json")}}
    return StagePlan(fp, lambda work: _run(ctx, work))


def _true_arm_targets(ctx: StageContext, X):
    """(true robot, held-out targets in the measured-frame convention) of a synthetic
    dataset, or (None, None)."""
    from calib.tables.posetable import read_pose_table

    tpath = ctx.dataset / "truth" / "validation_poses_true.csv"
    if not (has_truth(ctx.dataset) and tpath.is_file()):
        return None, None
    targets = read_pose_table(tpath, k=ctx.robot.k)
    return load_true_robot(ctx.dataset), targets.with_poses(targets.T_0_K @ X)


def _chain_vs_truth(ctx: StageContext, X) -> dict:
    """Every measuring stage against the truth (pipeline/chain_truth.py)."""
    from calib.tables.posetable import read_pose_table
    from handeye.poses_cam import read_poses_cam
    from synthetic_images.dataset import load_true_camera

    truth = ctx.dataset / "truth"
    out = {}
    if (truth / "camera.json").is_file():
        std = ctx.summary("intrinsics").get("std")
        out["intrinsics"] = intrinsics_vs_truth(ctx.camera(), load_true_camera(ctx.dataset),
                                                std)
    if (truth / "marker_poses_true.csv").is_file():
        out["vision"] = vision_vs_truth(read_poses_cam(ctx.output_path("vision", "poses_cam")),
                                        truth / "marker_poses_true.csv")
    out["handeye"] = handeye_vs_truth(ctx.transforms(), ctx.dataset)
    if (truth / "poses_true.csv").is_file():
        true_table = read_pose_table(truth / "poses_true.csv", k=ctx.robot.k)
        out["pose_table"] = pose_table_vs_truth(ctx.pose_table(), true_table, X)
    return out


def _headline(out: dict, method: str) -> str:
    headline = []
    comp = out.get("compensated_true_arm", {}).get(method, {})
    if "nominal" in comp and "converged" in comp:
        a, b = comp["nominal"]["pos_mm"]["median"], comp["converged"]["pos_mm"]["median"]
        headline.append(f"true-arm median error {a:.3g} -> {b:.3g} mm ({a / b:.0f}x)")
    meas = out.get("measured", {}).get(method, {})
    if "converged" in meas:
        headline.append(f"held-out measured median {meas['converged']['pos_mm']['median']:.3g} mm")
    return "; ".join(headline) or "no validation data"


def _run(ctx: StageContext, work: Path) -> tuple[dict, dict]:
    o = ctx.options
    fits = ctx.fits().per_method
    idsum = ctx.summary("identify")
    loads = [float(m) for m in idsum["loads_kg"]]
    poses, val = ctx.pose_table(), ctx.validation_table()
    out = {"loads_kg": loads, "methods": list(fits)}
    if val is not None and val.n:
        out["measured"] = measured_holdout(fits, val, loads)
        out["n_measured"] = val.n
    X = measured_frame_convention(ctx.dataset)
    true_robot, targets = _true_arm_targets(ctx, X)
    if true_robot is not None:
        out["compensated_true_arm"] = compensated_on_true_arm(fits, targets, true_robot,
                                                              o.method, X)
        out["n_targets"] = targets.n
    if has_truth(ctx.dataset):
        out["chain"] = _chain_vs_truth(ctx, X)
    out["heldout_loads"] = heldout_loads(ctx.robot, fits.get(o.method, {}), poses, val,
                                         targets, true_robot, o.order, idsum.get("effects"), X)
    out["headline"] = _headline(out, o.method)
    atomic_write_json(work / "validation.json", out)
    return {"headline": out["headline"]}, {"validation": "validation.json"}
