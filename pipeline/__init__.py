"""elastocal.pipeline: the end-to-end job (``elastocal run`` / ``elastocal demo``).

It chains the four packages -- vision (images -> marker poses), handeye (tracker ->
transforms), calib (pose table -> model) and, for synthetic datasets, synthetic_images --
so that ``calib`` itself never needs to know about images.
"""

from .run import STAGES, RunOptions, RunResult, run_pipeline

__all__ = ["STAGES", "RunOptions", "RunResult", "run_pipeline"]
