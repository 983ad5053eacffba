"""Stage 6, lab: what physical effect is the calibrated model missing?

Runs :func:`calib.lab.loop.run_lab` on the measured pose table (every payload together, so a
payload-dependent elasticity is one of the things it can find), with the camera pose from
the hand-eye stage for the ``camera-scale`` candidate; writes ``lab/`` and the residual
views before and after the lab's additions."""

from __future__ import annotations

from pathlib import Path

from pipeline.context import StageContext, StagePlan


def plan(ctx: StageContext) -> StagePlan | None:
    o = ctx.options
    if not o.lab:
        return None
    fp = {"poses": ctx.digest_of_stage("poses"), "handeye": ctx.digest_of_stage("handeye"),
          "identify": ctx.digest_of_stage("identify"), "max_steps": o.lab_max_steps,
          "order": o.order, "method": o.method}
    return StagePlan(fp, lambda work: _run(ctx, work))


def _run(ctx: StageContext, work: Path) -> tuple[dict, dict]:
    from calib.lab.diagnose.views import write_report_files
    from calib.lab.loop import run_lab

    o = ctx.options
    lab = run_lab(ctx.robot, ctx.pose_table(), effects=ctx.summary("identify").get("effects"),
                  order=o.order, max_steps=o.lab_max_steps, method=o.method,
                  camera_T_c_0=ctx.transforms().T_c_0, progress=not o.quiet)
    lab.write_files(work)
    write_report_files(lab.diagnoses[0], work / "views_before")
    if len(lab.diagnoses) > 1:
        write_report_files(lab.diagnoses[-1], work / "views_after")
    first, last = lab.steps[0], lab.steps[-1]
    headline = (f"held-out RMS {first.heldout_rms_mm:.4g} -> {last.heldout_rms_mm:.4g} mm "
                f"with {len(lab.added)} added effect(s) "
                f"({', '.join(lab.added) or 'none'}); {lab.stop_reason}")
    return {"headline": headline, "added": lab.added, "stop_reason": lab.stop_reason}, {
        "lab": "lab.json", "log": "lab.md", "chart": "error_fall.png", "model": "model.json"}
