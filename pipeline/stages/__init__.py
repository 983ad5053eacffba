"""The stages of ``elastocal run``, one module each, registered here in run order.

Each module has ``plan(ctx) -> StagePlan | None`` (see :mod:`pipeline.context`): what the
stage reads (its fingerprint) and the work. A stage reads earlier stages' outputs only
through the :class:`~pipeline.context.StageContext`, never through another stage module.
"""

from __future__ import annotations

from pipeline.stages import budget, handeye, identify, intrinsics, lab, poses, report, validate, vision

#: stage name -> plan function, in the order of ``pipeline.options.STAGES``
REGISTRY = {
    "intrinsics": intrinsics.plan,
    "vision": vision.plan,
    "handeye": handeye.plan,
    "poses": poses.plan,
    "identify": identify.plan,
    "validate": validate.plan,
    "budget": budget.plan,
    "lab": lab.plan,
    "report": report.plan,
}
