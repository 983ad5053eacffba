"""Stage 7, report: one self-contained ``report/report.html`` (:mod:`pipeline.report`
builds it), copied to ``report.html`` in the run folder next to the stage folders."""

from __future__ import annotations

from pathlib import Path

from pipeline import cache
from pipeline.context import StageContext, StagePlan
from pipeline.report import build_report

#: the stages whose outputs the report shows
SHOWN = ("intrinsics", "vision", "handeye", "poses", "identify", "validate", "budget", "lab")


def plan(ctx: StageContext) -> StagePlan:
    fp = {name: ctx.digest_of_stage(name) for name in SHOWN}
    # the report names the dataset folder and the result method and shows the manifest
    fp.update(dataset=str(ctx.dataset.absolute()), method=ctx.options.method,
              manifest=cache.file_digest(ctx.dataset / "dataset.json"))
    return StagePlan(fp, lambda work: _run(ctx, work), published={"report": "report.html"})


def _run(ctx: StageContext, work: Path) -> tuple[dict, dict]:
    build_report(ctx).write(work / "report.html")
    return {"headline": f"wrote {ctx.out / 'report.html'}"}, {"report": "report.html"}
