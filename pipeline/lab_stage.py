"""Model-lab stage: what physical effect is the calibrated model missing?

Runs :func:`calib.lab.run_lab` on the measured pose table (every payload together, so a
payload-dependent elasticity is one of the things it can find), with the camera pose from
the hand-eye stage for the ``camera-scale`` candidate.
"""

from __future__ import annotations

from . import stages as st
from .stage_impl import _robot, _transforms


def stage_lab(ctx):
    o = ctx.options
    fp = {"poses": ctx.digest_of_stage("poses"), "handeye": ctx.digest_of_stage("handeye"),
          "identify": ctx.digest_of_stage("identify"), "max_steps": o.lab_max_steps,
          "order": o.order}

    def run():
        from calib.lab import run_lab
        from calib.posetable import read_pose_table

        robot = _robot(ctx)
        poses = read_pose_table(ctx.stage_dir("poses") / "poses.csv", k=robot.k)
        effects = ctx.records["identify"].summary.get("effects")
        he = _transforms(ctx, robot)
        lab = run_lab(robot, poses, effects=effects, order=o.order, max_steps=o.lab_max_steps,
                      method=o.method, camera_T_c_0=he.T_c_0, progress=not o.quiet)
        from calib.diagnose.views import write_report

        d = ctx.stage_dir("lab")
        lab.save(d)  # replaces the folder: the residual views go in after it
        write_report(lab.diagnoses[0], d / "views_before")
        if len(lab.diagnoses) > 1:
            write_report(lab.diagnoses[-1], d / "views_after")
        first, last = lab.steps[0], lab.steps[-1]
        headline = (f"held-out RMS {first.heldout_rms_mm:.4g} -> {last.heldout_rms_mm:.4g} mm "
                    f"with {len(lab.added)} added effect(s) "
                    f"({', '.join(lab.added) or 'none'}); {lab.stop_reason}")
        return {"headline": headline, "added": lab.added, "stop_reason": lab.stop_reason}, {
            "lab": "lab.json", "log": "lab.md", "chart": "error_fall.png", "model": "model.json"}

    return fp, run


__all__ = ["st", "stage_lab"]
