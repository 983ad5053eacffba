"""Robust identification: one bad measurement must not ruin the model.

    outcome = robust_solve(problem, solver, x0, RobustSettings(loss="huber"), max_iter=50)

Every identification method runs inside the same outer loop; the method itself solves a
row-weighted least-squares problem (:meth:`Problem.with_row_weights`) and does not know.
A *row* is one measurement (a pose, 6 whitened components; a point, 3), and it is judged
as one by its deletion statistic ``D_i`` (:mod:`.rowstats`: what the model fitted to the
other rows cannot explain of it, chi-square in noise units) and its normal-equivalent score
``z_i``. The steps:

1. **Rotation screen** at the start ``x0``: a row whose measured orientation is more than
   :data:`FLIP_MARGIN_DEG` further from the start model than the median row never enters a
   fit. A 180 deg flip of a marker is such a row; the SE(3) log is not smooth there, so
   no weighting of its residual is trustworthy.
2. **Robust preliminary fit** from ``x0`` (:mod:`.preliminary`): Cauchy IRLS on the rows'
   deletion statistics with the robust scale re-estimated at every iteration, so that a
   gross row never gets full weight (a least-squares first fit would spread a few gross
   rows over all the others until none stands out). The rows beyond the threshold there
   are *screened*.
3. **Main loop**: the method, from ``x0``, with weights from the loss (``huber``: 1 up to the
   99 % chi-square quantile of the row's dof, ``c / t`` beyond; ``cauchy``; ``linear``:
   all 1) and weight 0 for rows beyond the threshold (*rejected*), repeated from the last
   estimate until the weights settle (:data:`MAX_ROUNDS`); on clean data the first round
   is the plain fit and the second (if any row passed Huber's corner) changes it within
   the noise. A row left out that the main
   fit explains within 0.9 of the threshold comes back (rotation-screened rows never do). Rows the
   vision stage flagged (``suspect``) are left out from :data:`SUSPECT_THRESHOLD_SIGMA`.

So a flagged row has weight 0 in the result: it is beyond the threshold against the model
fitted to the other rows. Huber's down-weighting of rows between its corner and the
threshold is the mild part for moderate errors (a row there is not called an outlier).
With ``loss="linear"`` nothing is screened or weighted (plain least squares, the paper's
estimator) and the rows beyond the threshold are only reported. The scale of ``D_i`` is
the independent noise when the sigmas are (table columns, given sigmas), never below the
robust scale of the rows; otherwise the robust scale (see :mod:`.rowstats`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calib.identify.preliminary import preliminary_fit
from calib.identify.result import SolverResult
from calib.identify.rowstats import LOSSES, RowStats, loss_weights, observed, row_statistics
from calib.utils.errors import InputError

DEFAULT_LOSS = "huber"
#: a row is an outlier when its deletion statistic is as unlikely as this normal deviate
DEFAULT_THRESHOLD_SIGMA = 5.0
#: rows the vision stage flagged are left out from this score already
SUSPECT_THRESHOLD_SIGMA = 3.0
#: rotation screen: this much (deg) further from the start model than the median row
FLIP_MARGIN_DEG = 20.0
#: rounds of the main loop, at most
MAX_ROUNDS = 8
#: the weights have settled when no weight moved by more than this (and no row left/came)
WEIGHT_TOL = 0.02
#: a row left out comes back only below this fraction of the threshold (hysteresis: a row
#: near the threshold does not flip in and out from round to round)
RETURN_FRACTION = 0.9
#: at most this share of the rows is left out (more would mean the model, not the rows,
#: is wrong); the rows with the highest scores go first
MAX_FLAGGED_FRACTION = 0.25


@dataclass(frozen=True)
class RobustSettings:
    """How :func:`robust_solve` weighs the rows.

    loss : "huber" (default), "cauchy" or "linear" (plain least squares, rows only reported)
    threshold_sigma : outlier threshold, as a one-sided normal deviate of ``D_i``
    known : (positions, rotations) whether the problem's sigmas are independent noise
    table_dof : (n,) degrees of freedom of the table's sigmas (None: exact or not stated)
    suspect : row index -> reason (vision flags): left out from SUSPECT_THRESHOLD_SIGMA
    """

    loss: str = DEFAULT_LOSS
    threshold_sigma: float = DEFAULT_THRESHOLD_SIGMA
    known: tuple = (False, False)
    table_dof: np.ndarray | None = None
    suspect: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.loss not in LOSSES:
            raise InputError(f"unknown loss '{self.loss}' (available: {', '.join(LOSSES)})")
        if not (np.isfinite(self.threshold_sigma) and self.threshold_sigma > 0):
            raise InputError(f"the outlier threshold must be a positive number of sigma, "
                             f"got {self.threshold_sigma}")

    def stats(self, problem, p, weights, **kw) -> RowStats:
        return row_statistics(problem, p, weights, known=self.known, table_dof=self.table_dof, **kw)


@dataclass(frozen=True)
class RobustOutcome:
    """What :func:`robust_solve` found.

    result : the method's result (histories of the main rounds concatenated)
    weights : (n,) final row weights; stats : row statistics of the final fit
    reasons : row index -> (reason, why) of every flagged row: reason "screened" (left out
        before the main fit), "rejected" (by the main loop) or "kept" (``loss="linear"``)
    rounds : main rounds; preliminary_rounds : linearisations of the robust preliminary fit
    """

    result: SolverResult
    weights: np.ndarray
    stats: RowStats
    reasons: dict
    settings: RobustSettings
    rounds: int
    preliminary_rounds: int = 0

    @property
    def flagged(self) -> list[int]:
        """Flagged row indices, highest score first."""
        z = np.nan_to_num(self.stats.z, nan=0.0)
        return sorted(self.reasons, key=lambda i: -z[i])

    @property
    def n_down_weighted(self) -> int:
        """Rows used below full weight (Huber/Cauchy), not flagged."""
        return int(np.sum((self.weights > 0) & (self.weights < 1 - 1e-12)))


def robust_settings(poses, sigma_pos_mm=None, sigma_rot_rad=None, loss: str = DEFAULT_LOSS,
                    threshold_sigma: float = DEFAULT_THRESHOLD_SIGMA, suspect: dict | None = None,
                    ) -> RobustSettings:
    """The settings for a pose table: its sigmas are independent noise where the table has
    columns or they are given (not None); ``suspect`` maps configuration ids (of rows an
    upstream check flagged; every row of such a configuration) to the reason."""
    known = (poses.sigma_pos_mm is not None or sigma_pos_mm is not None,
             poses.sigma_rot_rad is not None or sigma_rot_rad is not None)
    table_dof = poses.sigma_dof if poses.sigma_pos_mm is not None else None
    suspect = suspect or {}
    rows = {i: str(suspect[c]) for i, c in enumerate(poses.config) if c in suspect}
    return RobustSettings(loss=loss, threshold_sigma=float(threshold_sigma), known=known,
                          table_dof=table_dof, suspect=rows)


def z_words(z: float) -> str:
    """A score in words: "z 7.2 sigma", "z > 1000 sigma"."""
    return "z > 1000 sigma" if not np.isfinite(z) or z > 1e3 else f"z {z:.1f} sigma"


def rotation_screen(problem, x0) -> dict[int, str]:
    """Rows whose rotation error at ``x0`` exceeds the median row's by FLIP_MARGIN_DEG:
    row index -> why."""
    obs = observed(problem)[:, 3:].all(axis=1)
    if not obs.any():
        return {}
    err = problem.errors(x0)
    ang = np.degrees(np.linalg.norm(err[:, 3:], axis=1))
    med = float(np.median(ang[obs]))
    bad = obs & ~(ang <= med + FLIP_MARGIN_DEG)
    return {int(i): f"rotation {ang[i]:.1f} deg off the start model (median row {med:.2g} deg)"
            for i in np.flatnonzero(bad)}


def _capped(out: np.ndarray, z: np.ndarray, problem) -> np.ndarray:
    """``out`` (n,) bool limited to MAX_FLAGGED_FRACTION of the rows (and to what leaves
    the problem determined), highest scores first."""
    n = out.size
    room = min(int(MAX_FLAGGED_FRACTION * n), n - int(np.ceil((problem.n_params + 6) / 6)))
    if out.sum() <= max(room, 0):
        return out
    keep = np.zeros(n, bool)
    order = [i for i in np.argsort(-np.nan_to_num(z, nan=0.0)) if out[i]]
    keep[order[:max(room, 0)]] = True
    return keep


def _beyond(stats: RowStats, settings: RobustSettings) -> np.ndarray:
    """(n,) bool: rows beyond the threshold (vision-flagged rows: beyond the suspect one)."""
    z = np.nan_to_num(stats.z, nan=0.0)
    out = z > settings.threshold_sigma
    for i in settings.suspect:
        out[i] |= z[i] > SUSPECT_THRESHOLD_SIGMA
    return out


def _main_weights(stats: RowStats, settings: RobustSettings, locked: np.ndarray, problem,
                  w_prev: np.ndarray) -> np.ndarray:
    w = loss_weights(settings.loss, stats.chi2, stats.dof)
    z = np.nan_to_num(stats.z, nan=0.0)
    stay_out = (w_prev == 0) & (z > RETURN_FRACTION * settings.threshold_sigma)
    out = _capped(_beyond(stats, settings) | stay_out | locked, stats.z, problem) | locked
    w[out] = 0.0
    return w


def _settled(w_old: np.ndarray, w_new: np.ndarray) -> bool:
    return bool(np.array_equal(w_old == 0, w_new == 0) and np.max(np.abs(w_old - w_new)) < WEIGHT_TOL)


def _main_loop(problem, solver, x0, options, settings, w, locked):
    """Step 4: ``(results, weights used by the last fit, its stats, settled)``."""
    results = []
    x_start = x0
    for _ in range(MAX_ROUNDS):
        res = solver(problem.with_row_weights(w), x_start, **options)
        stats = settings.stats(problem, res.params, w)
        results.append(res)
        w_new = _main_weights(stats, settings, locked, problem, w)
        if _settled(w, w_new) or not np.all(np.isfinite(res.params)):
            return results, w, stats, True
        w, x_start = w_new, res.params
    return results, w, stats, False


def _merged(results: list[SolverResult], settled: bool, extra: dict) -> SolverResult:
    last = results[-1]
    converged, message = last.converged, last.message
    if not settled:
        converged = False
        message = f"robust weights still changing after {MAX_ROUNDS} rounds; last fit: {message}"
    return SolverResult(
        params=last.params,
        history=tuple(h for r in results for h in r.history),
        converged=converged,
        message=message,
        n_iter=sum(r.n_iter for r in results),
        elapsed_s=sum(r.elapsed_s for r in results),
        first_step=results[0].first_step,
        extra={**last.extra, "robust": extra},
    )


def robust_solve(problem, solver, x0, settings: RobustSettings | None = None,
                 **options) -> RobustOutcome:
    """Identify with ``solver(problem, x0, **options)`` robustly (module docstring).

    problem : the unweighted :class:`~calib.identify.problem.Problem`
    solver : a registered method (``get_method(name)``); options : its options
    """
    settings = settings or RobustSettings()
    n = problem.data.n
    x0 = np.asarray(x0, dtype=float)
    if settings.loss == "linear":
        res = solver(problem, x0, **options)
        stats = settings.stats(problem, res.params, np.ones(n))
        reasons = {int(i): ("kept", "beyond the threshold against the fit to the other rows; loss linear")
                   for i in np.flatnonzero(_beyond(stats, settings))}
        # a flip ruins a least-squares fit so that no row stands out: say so anyway
        reasons.update({i: ("kept", f"{why}; loss linear")
                        for i, why in rotation_screen(problem, x0).items()})
        merged = _merged([res], True, {"loss": "linear", "rounds": 1})
        return RobustOutcome(merged, np.ones(n), stats, reasons, settings, rounds=1)
    flips = rotation_screen(problem, x0)
    locked = np.zeros(n, bool)
    locked[list(flips)] = True
    base = np.where(locked, 0.0, 1.0)
    pre, pre_rounds = preliminary_fit(problem, x0, base, settings.table_dof)
    out = _capped(_beyond(pre, settings) & ~locked, pre.z, problem)
    screened = dict(flips)
    for i in np.flatnonzero(out):
        screened[int(i)] = f"beyond the threshold in the robust preliminary fit ({z_words(pre.z[i])})"
    w_start = np.where(out | locked, 0.0, 1.0)
    results, w, stats, settled = _main_loop(problem, solver, x0, options, settings, w_start, locked)
    reasons = {}
    for i in np.flatnonzero(w == 0):
        i = int(i)
        why = screened.get(i) or "beyond the threshold against the fit to the other rows"
        if i in settings.suspect:
            why = f"{why}; flagged upstream: {settings.suspect[i]}"
        reasons[i] = ("screened" if i in screened else "rejected", why)
    extra = {"loss": settings.loss, "rounds": len(results), "preliminary_rounds": pre_rounds,
             "settled": settled}
    return RobustOutcome(_merged(results, settled, extra), w, stats, reasons, settings,
                         rounds=len(results), preliminary_rounds=pre_rounds)
