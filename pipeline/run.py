"""``elastocal run``: a dataset folder in; marker poses, hand-eye transforms, a pose table,
identified models, validation and one HTML report out.

Stages (each caches its outputs in ``OUT/<stage>/`` and re-runs only when what it reads
changed -- :mod:`pipeline.cache`; ``from_stage`` forces a stage and all later ones):

1. ``vision``   images -> averaged marker poses (``vision/poses_cam.csv``)
2. ``handeye``  tracker files + marker poses -> ``^cT_0`` and ``^KT_m1`` (``handeye/handeye.json``)
3. ``poses``    -> base-frame pose tables (``poses/poses.csv``, ``poses/validation_poses.csv``)
4. ``identify`` -> per method and payload ``model.json`` files, multi-load and joint fits
5. ``validate`` -> held-out residuals, compensation on the true arm (synthetic data)
6. ``lab``      -> the model lab: what the model misses (``lab/``)
7. ``report``   -> ``report/report.html``, copied to ``OUT/report.html``

Configurations that cannot be used (no image folder, no visible marker, ...) are excluded,
listed in the report, and the run goes on; it stops with one clear message only when what
is left cannot identify the model.

The run prints nothing: it logs (``logging``, debug level) and hands a :class:`StageEvent`
to the optional ``progress`` callback at every stage start and end.

A run holds the lock of ``OUT`` (:mod:`pipeline.runlock`: a second run on the same folder
stops with one line), first deletes what interrupted runs left there, and commits every
stage as one unit (:mod:`pipeline.rundir`): an interrupted run -- Ctrl-C, SIGTERM,
SIGKILL -- leaves every stage either committed or to be run again, never half-written,
so the next run ends with the result of an uninterrupted one.

Test hook: with ``ELASTOCAL_TEST_PAUSE_AT=<stage>`` the driver pauses
(:data:`TEST_PAUSE_S`) right after committing (or reusing) that stage, with
``<stage>:work`` after the stage wrote its files but before the commit; it first writes
its pid into the file named by ``ELASTOCAL_TEST_PAUSE_FLAG``.
tests/pipeline/test_run_reliability.py signals it there.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from calib.utils.errors import InputError
from calib.utils.fileio import atomic_write_json, atomic_write_text
from calib.utils.outputs import prepare_output_dir
from pipeline import cache, rundir
from pipeline.context import StageContext
from pipeline.options import PAPER_METHODS, STAGES, RunOptions
from pipeline.parallel import Executor, make_executor
from pipeline.runlock import RunLock
from pipeline.stages import REGISTRY

log = logging.getLogger(__name__)

#: the test hook (see the module docstring): environment variables and the pause
PAUSE_ENV, PAUSE_FLAG_ENV, TEST_PAUSE_S = "ELASTOCAL_TEST_PAUSE_AT", "ELASTOCAL_TEST_PAUSE_FLAG", 120

__all__ = ["PAPER_METHODS", "STAGES", "RunOptions", "RunResult", "StageEvent", "run_pipeline"]


@dataclass
class RunResult:
    """What a run produced: the stage records, the report path, the configurations the
    poses stage left out (config -> why), and what hashing the dataset's files cost
    (:meth:`pipeline.cache.FileDigests.stats`)."""

    out_dir: Path
    stages: list = field(default_factory=list)
    report: Path | None = None
    excluded: dict = field(default_factory=dict)
    input_digests: dict = field(default_factory=dict)

    def timings(self) -> dict[str, float]:
        return {r.name: r.elapsed_s for r in self.stages}


@dataclass(frozen=True)
class StageEvent:
    """Progress of a run, for the ``progress`` callback of :func:`run_pipeline`.

    index : 1-based position of the stage in ``STAGES``; name : the stage
    status : "reused" (cached outputs), "started" or "done"
    folder : the stage's output folder; record : its StageRecord (reused / done), else None
    """

    index: int
    name: str
    status: str
    folder: Path
    record: cache.StageRecord | None = None

    def message(self) -> str:
        """One line for people, e.g. ``[2/7] handeye: done in 1.2 s -- <headline>``."""
        head = f"[{self.index}/{len(STAGES)}] {self.name}"
        if self.status == "reused":
            return f"{head}: unchanged, reusing {self.folder}"
        if self.status == "started":
            return f"{head} ..."
        headline = self.record.summary.get("headline")
        return (f"{head}: done in {self.record.elapsed_s:.1f} s"
                + (f" -- {headline}" if headline else ""))


def _check_arguments(dataset: Path, out: Path, options: RunOptions) -> None:
    if not dataset.is_dir():
        raise InputError("dataset folder not found", path=dataset)
    if options.from_stage is not None and options.from_stage not in STAGES:
        raise InputError(f"unknown stage '{options.from_stage}' (stages: {', '.join(STAGES)})")
    if out.resolve() == dataset.resolve() or dataset.resolve() in out.resolve().parents:
        raise InputError("the output folder must not be inside the dataset (inputs are never "
                         "modified)", path=out)


def _forced(options: RunOptions, name: str) -> bool:
    return options.from_stage is not None and (
        STAGES.index(name) >= STAGES.index(options.from_stage))


def _test_pause(name: str, point: str) -> None:
    """The test hook of the module docstring (a no-op unless its variable is set)."""
    want = os.environ.get(PAUSE_ENV)
    if not want or want != (name if point == "done" else f"{name}:{point}"):
        return
    if os.environ.get(PAUSE_FLAG_ENV):
        atomic_write_text(os.environ[PAUSE_FLAG_ENV], f"{os.getpid()}\n")
    log.debug("test hook: pausing at %s", want)
    time.sleep(TEST_PAUSE_S)


def _publish(ctx: StageContext, name: str, published) -> None:
    for key, dest in published.items():
        rundir.publish(ctx.output_path(name, key), ctx.out / dest)


def _run_stage(ctx: StageContext, index: int, name: str, plan_fn,
               progress: Callable[[StageEvent], None]) -> None:
    """Plan one stage; reuse its cached outputs or run it and commit what it wrote."""
    t0 = time.perf_counter()
    ctx.begin(name)
    plan = plan_fn(ctx)
    ctx.digests.save()  # the input digests learnt while planning, kept even if the run stops
    if plan is None:
        return
    settings = {"stage": name, "version": cache.code_version(), **plan.fingerprint}
    fp = cache.fingerprint(settings)
    folder = ctx.stage_dir(name)
    rec = None if _forced(ctx.options, name) else cache.cached(folder, name, fp,
                                                               ctx.record_digests())
    if rec is not None:
        ctx.reuse(rec)
        _publish(ctx, name, plan.published)
        progress(StageEvent(index, name, "reused", folder, rec))
        _test_pause(name, "done")
        return
    progress(StageEvent(index, name, "started", folder))
    try:
        summary, outputs = plan.run(ctx.work_dir(name))
        _test_pause(name, "work")
        rec = ctx.commit(name, fp, settings, t0, summary, outputs)
    except BaseException:
        ctx.discard(name)
        raise
    _publish(ctx, name, plan.published)
    progress(StageEvent(index, name, "done", folder, rec))
    _test_pause(name, "done")


def _logged(progress: Callable[[StageEvent], None] | None) -> Callable[[StageEvent], None]:
    def report(event: StageEvent) -> None:
        log.debug("%s", event.message())
        if progress is not None:
            progress(event)

    return report


def run_pipeline(dataset, out, options: RunOptions | None = None,
                 executor: Executor | None = None,
                 progress: Callable[[StageEvent], None] | None = None) -> RunResult:
    """Run every stage on ``dataset`` into ``out`` (see the module docstring).

    executor : where parallel work runs (default: from ``options.scheduler``/``workers``,
        closed at the end); progress : called with a :class:`StageEvent` as stages start
        and end (``elastocal run`` prints ``event.message()``).
    """
    options = options or RunOptions()
    dataset, out = Path(dataset), Path(out)
    # a new or empty folder, or a previous run's (reused by the cache); never another one
    out_dir = prepare_output_dir(out, "run", inputs=(dataset,), reuse=True)
    _check_arguments(dataset, out, options)
    out_dir.claim()
    with RunLock(out):
        gone = rundir.remove_leftovers(out)
        if gone:
            log.debug("removed what an interrupted run left: %s", ", ".join(gone))
        return _run_locked(dataset, out, options, executor, _logged(progress))


def _run_locked(dataset: Path, out: Path, options: RunOptions, executor: Executor | None,
                notify: Callable[[StageEvent], None]) -> RunResult:
    own = executor is None
    executor = executor or make_executor(options.scheduler, options.workers, options.quiet)
    ctx = StageContext(dataset, out, options, executor)
    try:
        for index, (name, plan_fn) in enumerate(REGISTRY.items(), start=1):
            _run_stage(ctx, index, name, plan_fn, notify)
    finally:
        if own:
            executor.close()
    excluded = ctx.summary("poses").get("excluded", {}) if ctx.has_run("poses") else {}
    result = RunResult(out, list(ctx.records), out / "report.html", dict(excluded),
                       ctx.digests.stats())
    atomic_write_json(out / "run.json", {
        "dataset": str(dataset), "options": asdict(options),
        "input_digests": result.input_digests,
        "stages": [{"name": r.name, "ran": r.ran, "elapsed_s": r.elapsed_s,
                    "summary": r.summary} for r in result.stages],
        "report": str(result.report),
    })
    return result
