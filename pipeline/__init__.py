"""elastocal.pipeline: the end-to-end job (``elastocal run`` / ``elastocal demo``).

It chains the four packages -- vision (images -> marker poses), handeye (tracker ->
transforms), calib (pose table -> model) and, for synthetic datasets, synthetic_images --
so that ``calib`` itself never needs to know about images.

Modules:

- ``budget``: The error budget of a run: what each source of error predicts at the held-
  out configurations, next to the error measured there;
- ``cache``: Stages with cached outputs: a stage re-runs only when what it read or its
  settings changed, and a cached stage is used only if its files are the ones it
  committed;
- ``chain_truth``: How close every measuring stage came to the truth (synthetic datasets
  only; the validate stage's ``chain`` block);
- ``context``: What a stage of ``elastocal run`` sees: the :class:`StageContext`, and the
  contract of a stage (:class:`StagePlan`);
- ``handeye_file``: The hand-eye stage's ``handeye.json``: the tracker route's file
  (``elastocal handeye`` format), or, without tracker files, the fallback written here:
  ``^cT_0`` from the camera's view of marker-2 and the design value of ``^KT_m1``;
- ``html``: A small self-contained HTML report writer: sections, paragraphs, tables, PNG
  figures embedded as base64 (one file, no external resources);
- ``options``: Settings of ``elastocal run`` (:class:`RunOptions`) and the names of its
  stages, in order;
- ``parallel``: Where parallel work runs: a local process pool (default), Dask, or in-
  process;
- ``report``: The end-to-end report: one self-contained HTML file, read top to bottom;
- ``run``: ``elastocal run``: a dataset folder in; marker poses, hand-eye transforms, a
  pose table, identified models, validation and one HTML report out;
- ``rundir``: The run folder of ``elastocal run`` (``--out``): what lives in it, how a
  stage's folder is replaced in one step, and the clean-up of what an interrupted run left
  behind;
- ``runlock``: The lock of a run folder: one ``elastocal run`` at a time per ``--out``;
- ``scenario``: The embedded default scenario: the paper's experiment in the synthetic
  world;
- ``truthio``: Reading the ground truth of a synthetic dataset (``truth/``), for
  validation only;
- ``validation``: How good is a calibration on configurations it never saw? (the validate
  stage's figures);
- ``stages/``: The stages of ``elastocal run``, one module each, registered here in run
  order.
"""

from calib.utils.lazy import attach

__getattr__, __dir__, __all__ = attach(__name__, {
    "RunOptions": ".options",
    "RunResult": ".run",
    "STAGES": ".options",
    "StageEvent": ".run",
    "run_pipeline": ".run",
})
