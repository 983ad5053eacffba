"""Stage 6, lab: what physical effect is the calibrated model missing?

Runs :func:`calib.lab.loop.run_lab` on the measured pose table (every payload together, so a
payload-dependent elasticity is one of the things it can find), with the camera pose from
the hand-eye stage for the ``camera-scale`` candidate; writes ``lab/`` and the residual
views before and after the lab's additions. The lab's final model then goes through the
validate stage's checks (:func:`pipeline.validation.validate_one_model`): the measured
held-out configurations and, on a synthetic dataset, compensation sent to the true arm;
``lab/validation.json`` holds them next to the result method's figures of the validate
stage."""

from __future__ import annotations

from pathlib import Path

from calib.effects.spec_text import short_specs
from calib.utils.fileio import atomic_write_json
from pipeline import cache
from pipeline.context import StageContext, StagePlan
from pipeline.truthio import measured_frame_convention
from pipeline.validation import LAB_METHOD, TRUTH_FILES, true_arm_targets, validate_one_model

#: the stop reason in the stage's one-line headline is cut here (lab.md has it whole)
STOP_CHARS = 120


def plan(ctx: StageContext) -> StagePlan | None:
    o = ctx.options
    if not o.lab:
        return None
    truth = ctx.dataset / "truth"
    fp = {"poses": ctx.digest_of_stage("poses"), "handeye": ctx.digest_of_stage("handeye"),
          "identify": ctx.digest_of_stage("identify"), "validate": ctx.digest_of_stage("validate"),
          "max_steps": o.lab_max_steps, "order": o.order, "method": o.method,
          **{f: cache.file_digest(truth / f) for f in TRUTH_FILES}}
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
    val = _validation(ctx, lab.final)
    atomic_write_json(work / "validation.json", val)
    first, last = lab.steps[0], lab.steps[-1]
    added = short_specs(lab.added, max_chars=80) or "none"
    stop = lab.stop_reason if len(lab.stop_reason) <= STOP_CHARS else \
        lab.stop_reason[: STOP_CHARS - 20].rstrip() + "... (all in lab.md)"
    headline = (f"held-out RMS {first.heldout_rms_mm:.4g} -> {last.heldout_rms_mm:.4g} mm; "
                + (f"{val['headline']}; " if val.get("headline") else "")
                + f"{len(lab.added)} added effect(s) ({added}); " + stop)
    return {"headline": headline, "added": lab.added, "stop_reason": lab.stop_reason,
            "true_arm": val.get("true_arm", {})}, {
        "lab": "lab.json", "log": "lab.md", "chart": "error_fall.png", "model": "model.json",
        "validation": "validation.json"}


def _validation(ctx: StageContext, final) -> dict:
    """The validate stage's checks of the lab's final model, with the result method's
    figures beside them (``true_arm``: median true-arm errors, mm, of both)."""
    import json

    o = ctx.options
    loads = [float(m) for m in ctx.summary("identify")["loads_kg"]]
    X = measured_frame_convention(ctx.dataset)
    true_robot, targets = true_arm_targets(ctx.dataset, ctx.robot, X)
    out = {"method": LAB_METHOD, "result_method": o.method,
           "effects": [e.spec() for e in final.model.effects],
           **validate_one_model(final, ctx.validation_table(), loads, targets, true_robot, X)}
    if targets is not None:
        out["n_targets"] = targets.n
    paper = {}
    if ctx.has_output("validate", "validation"):
        paper = json.loads(ctx.output_path("validate", "validation").read_text())
    out["true_arm"] = true_arm_comparison(out, paper, o.method)
    out["headline"] = _headline(out["true_arm"], o.method)
    return out


def true_arm_comparison(lab_val: dict, paper_val: dict, method: str) -> dict:
    """Median true-arm position errors (mm) of the lab's model and of ``method``'s (the
    validate stage's), per compensation: ``{"classified": {"lab": x, method: y}, "full-model
    IK": {...}}`` with the entries that exist."""
    out = {}
    for kind, key in (("classified", "converged"), ("full-model IK", "converged (full-model IK)")):
        row = {}
        for who, src in ((LAB_METHOD, lab_val.get("compensated_true_arm", {}).get(LAB_METHOD, {})),
                         (method, paper_val.get("compensated_true_arm", {}).get(method, {}))):
            s = src.get(key, {}).get("pos_mm", {})
            if "median" in s:
                row[who] = float(s["median"])
        if row:
            out[kind] = row
    return out


def _headline(true_arm: dict, method: str) -> str:
    """``true arm 0.48 mm with the lab's model (default model 1.07 mm; full-model IK)``:
    the true-arm medians of the lab's and the result method's models, both with the
    full-model IK, or ""."""
    row = true_arm.get("full-model IK", {})
    if LAB_METHOD not in row:
        return ""
    other = f"{method} model {row[method]:.3g} mm; " if method in row else ""
    return f"true arm {row[LAB_METHOD]:.3g} mm with the lab's model ({other}full-model IK)"
