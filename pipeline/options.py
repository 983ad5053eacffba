"""Settings of ``elastocal run`` (:class:`RunOptions`) and the names of its stages, in order.

Kept free of heavy imports: the command line reads :data:`STAGES` for ``--from``."""

from __future__ import annotations

from dataclasses import dataclass

#: the stages of a run, in the order they run (``pipeline.stages.REGISTRY`` holds them)
STAGES = ("intrinsics", "vision", "handeye", "poses", "identify", "validate", "budget", "lab", "report")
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
    allow_unconverged : go on when the result method's fit does not converge (else the
        identify stage fails the run)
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
    lab_max_steps: int = 5
    force_handeye: bool = False
    allow_unconverged: bool = False
    quiet: bool = False

    def methods(self) -> tuple[str, ...]:
        """The result method first, then the compared ones (each once)."""
        out = [self.method] + [m for m in self.compare_methods if m != self.method]
        return tuple(out)
