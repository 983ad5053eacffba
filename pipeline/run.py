"""``elastocal run``: a dataset folder in; marker poses, hand-eye transforms, a pose table,
identified models, validation and one HTML report out.

Stages (each caches its outputs in ``OUT/<stage>/`` and re-runs only when what it reads
changed; ``from_stage`` forces a stage and all later ones):

1. ``vision``   images -> averaged marker poses (``vision/poses_cam.csv``)
2. ``handeye``  tracker files + marker poses -> ``^cT_0`` and ``^8T_m1`` (``handeye/handeye.json``)
3. ``poses``    -> base-frame pose tables (``poses/poses.csv``, ``poses/validation_poses.csv``)
4. ``identify`` -> per method and payload ``model.json`` files, multi-load and joint fits
5. ``validate`` -> held-out residuals, compensation on the true arm (synthetic data)
6. ``lab``      -> the model lab: what the model misses (``lab/``)
7. ``report``   -> ``report.html``

Configurations that cannot be used (no image folder, no visible marker, ...) are excluded,
listed in the report, and the run goes on; it stops with one clear message only when what
is left cannot identify the model.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from calib.errors import InputError
from calib.fileio import atomic_write_json

from . import stages as st
from .parallel import Executor, make_executor

log = logging.getLogger(__name__)

STAGES = ("vision", "handeye", "poses", "identify", "validate", "lab", "report")
PAPER_METHODS = ("adaptive", "iterative", "lm")


@dataclass(frozen=True)
class RunOptions:
    """Settings of a run.

    method : the identification method whose model is the result (default: ours)
    compare_methods : methods also run and reported (the paper's M1, M2, M3)
    order : Chebyshev order; effects : extra effects (spec string)
    scheduler : "local" (process pool), "serial", or a Dask address (tcp://host:port)
    workers : processes of the local pool
    from_stage : re-run this stage and everything after it
    lab : run the model lab stage
    lab_max_steps : effects the lab may add at most
    force_handeye : go on with a hand-eye result the tracker checks do not trust
    quiet : no progress bars
    """

    method: str = "default"
    compare_methods: tuple[str, ...] = PAPER_METHODS
    order: int = 2
    effects: str | None = None
    scheduler: str | None = "local"
    workers: int = 2
    from_stage: str | None = None
    lab: bool = True
    lab_max_steps: int = 3
    force_handeye: bool = False
    quiet: bool = False

    def methods(self) -> tuple[str, ...]:
        out = [self.method] + [m for m in self.compare_methods if m != self.method]
        return tuple(out)


@dataclass
class RunResult:
    """What a run produced: the stage records, the report path, the excluded configs."""

    out_dir: Path
    stages: list = field(default_factory=list)
    report: Path | None = None
    excluded: dict = field(default_factory=dict)

    def timings(self) -> dict[str, float]:
        return {r.name: r.elapsed_s for r in self.stages}


class _Ctx:
    """Shared state of one run (paths, options, executor, stage summaries)."""

    def __init__(self, dataset: Path, out: Path, options: RunOptions, executor: Executor):
        self.dataset = dataset
        self.out = out
        self.options = options
        self.executor = executor
        self.records: dict[str, st.StageRecord] = {}
        self.force_from = STAGES.index(options.from_stage) if options.from_stage else None

    def stage_dir(self, name: str) -> Path:
        return self.out / name

    def forced(self, name: str) -> bool:
        return self.force_from is not None and STAGES.index(name) >= self.force_from

    def digest_of_stage(self, name: str) -> str:
        rec = self.records.get(name)
        return rec.fingerprint if rec else ""

    def say(self, text: str) -> None:
        if not self.options.quiet:
            print(text, flush=True)


def run_pipeline(dataset, out, options: RunOptions | None = None,
                 executor: Executor | None = None) -> RunResult:
    """Run every stage on ``dataset`` into ``out`` (see the module docstring)."""
    options = options or RunOptions()
    dataset, out = Path(dataset), Path(out)
    if not dataset.is_dir():
        raise InputError("dataset folder not found", path=dataset)
    if options.from_stage is not None and options.from_stage not in STAGES:
        raise InputError(f"unknown stage '{options.from_stage}' (stages: {', '.join(STAGES)})")
    if out.resolve() == dataset.resolve() or dataset.resolve() in out.resolve().parents:
        raise InputError("the output folder must not be inside the dataset (inputs are never "
                         "modified)", path=out)
    out.mkdir(parents=True, exist_ok=True)
    own = executor is None
    executor = executor or make_executor(options.scheduler, options.workers, options.quiet)
    ctx = _Ctx(dataset, out, options, executor)
    result = RunResult(out)
    from . import stage_impl as impl

    funcs = {
        "vision": impl.stage_vision,
        "handeye": impl.stage_handeye,
        "poses": impl.stage_poses,
        "identify": impl.stage_identify,
        "validate": impl.stage_validate,
        "lab": impl.stage_lab,
        "report": impl.stage_report,
    }
    try:
        for i, name in enumerate(STAGES, start=1):
            if name == "lab" and not options.lab:
                continue
            t0 = time.perf_counter()
            fp_parts, run = funcs[name](ctx)
            fp = st.fingerprint({"stage": name, "version": st.code_version(), **fp_parts})
            rec = None if ctx.forced(name) else st.cached(out, name, fp)
            if rec is not None:
                ctx.say(f"[{i}/{len(STAGES)}] {name}: unchanged, reusing {out / name}")
            else:
                ctx.say(f"[{i}/{len(STAGES)}] {name} ...")
                (out / name).mkdir(parents=True, exist_ok=True)
                summary, outputs = run()
                rec = st.record(out, name, fp, t0, summary, outputs)
                ctx.say(f"[{i}/{len(STAGES)}] {name}: done in {rec.elapsed_s:.1f} s"
                        + (f" -- {summary['headline']}" if summary.get("headline") else ""))
            ctx.records[name] = rec
            result.stages.append(rec)
    finally:
        if own:
            executor.close()
    result.report = out / "report.html"
    atomic_write_json(out / "run.json", {
        "dataset": str(dataset), "options": asdict(options),
        "stages": [{"name": r.name, "ran": r.ran, "elapsed_s": r.elapsed_s,
                    "summary": r.summary} for r in result.stages],
        "report": str(result.report),
    })
    return result

