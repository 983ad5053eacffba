"""elastocal.pipeline: the end-to-end job (``elastocal run`` / ``elastocal demo``).

It chains the four packages -- vision (images -> marker poses), handeye (tracker ->
transforms), calib (pose table -> model) and, for synthetic datasets, synthetic_images --
so that ``calib`` itself never needs to know about images."""

from calib.utils.lazy import attach

__getattr__, __dir__, __all__ = attach(__name__, {
    "RunOptions": ".options",
    "RunResult": ".run",
    "STAGES": ".options",
    "StageEvent": ".run",
    "run_pipeline": ".run",
})
