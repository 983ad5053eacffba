"""Stage 7, report: one self-contained ``report.html`` in the run folder (next to the stage
folders; :mod:`pipeline.report` builds it)."""

from __future__ import annotations

from pathlib import Path

from ..context import StageContext, StagePlan
from ..report import build_report

#: the stages whose outputs the report shows
SHOWN = ("intrinsics", "vision", "handeye", "poses", "identify", "validate", "budget", "lab")


def plan(ctx: StageContext) -> StagePlan:
    fp = {name: ctx.digest_of_stage(name) for name in SHOWN}
    return StagePlan(fp, lambda work: _run(ctx, work))


def _run(ctx: StageContext, work: Path) -> tuple[dict, dict]:
    path = build_report(ctx).write(ctx.out / "report.html")
    return {"headline": f"wrote {path}"}, {"report": "../report.html"}
