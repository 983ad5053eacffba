"""What the identification methods' iterations share: the run log and the stopping tests.

:class:`RunLog` keeps one run's history (an :class:`~calib.identify.result.Iteration` per
step, from the whitened residual), calls the user's ``callback(iteration, params)`` after
each step and builds the :class:`~calib.identify.result.SolverResult`; :func:`relative_stop`
is the scale-free stopping rule of the damped Gauss-Newton methods (default, lm).
"""

from __future__ import annotations

import time

import numpy as np

from calib.identify.result import Iteration, SolverResult


class RunLog:
    """History, callback and result of one run of a method on ``problem``.

    The clock starts when the log is made; ``elapsed_s`` of every record counts from there.
    """

    def __init__(self, problem, callback=None):
        self.problem = problem
        self.callback = callback
        self.t0 = time.perf_counter()
        self.history: list[Iteration] = []

    def _record(self, r, step_norm, damping, accepted, weights) -> Iteration:
        s = self.problem.summary_from_residual(r)
        rec = Iteration(
            step_norm=float(step_norm),
            pos_rms_mm=s["pos_rms_mm"],
            rot_rms_rad=s["rot_rms_rad"],
            cost=s["cost"],
            weights=tuple(float(w) for w in weights),
            damping=float(damping),
            elapsed_s=time.perf_counter() - self.t0,
            accepted=accepted,
        )
        self.history.append(rec)
        return rec

    def start(self, r: np.ndarray, weights=()) -> Iteration:
        """The first record: whitened residual ``r`` (m,) at the start (step norm 0; the
        callback is not called)."""
        return self._record(r, 0.0, 0.0, True, weights)

    def step(self, r: np.ndarray, x: np.ndarray, step_norm: float, *, damping: float = 0.0,
             accepted: bool = True, weights=()) -> Iteration:
        """Record a step that leaves residual ``r`` at parameters ``x`` (P,) and tell the
        callback."""
        rec = self._record(r, step_norm, damping, accepted, weights)
        if self.callback is not None:
            self.callback(rec, x)
        return rec

    def result(self, x: np.ndarray, converged: bool, message: str, n_iter: int,
               first_step: np.ndarray | None, extra: dict | None = None) -> SolverResult:
        """The method's result: estimate ``x``, this log's history and the wall time."""
        return SolverResult(
            params=x,
            history=tuple(self.history),
            converged=converged,
            message=message,
            n_iter=n_iter,
            elapsed_s=time.perf_counter() - self.t0,
            first_step=first_step,
            extra=extra or {},
        )


def relative_stop(dz_norm: float, xs_norm: float, old_cost: float, cost: float, n_obs: int, *,
                  xtol: float, ftol: float) -> str:
    """Why a damped Gauss-Newton iteration ends after an accepted step ("" to go on).

    It ends when the column-scaled step ``dz_norm`` is below ``xtol`` relative to the scaled
    estimate ``xs_norm``, when the cost (half the whitened sum of squares) is at rounding
    level for ``n_obs`` observations, or when it fell by less than ``ftol`` relative.
    """
    if dz_norm <= xtol * (xtol + xs_norm):
        return "step below tolerance"
    if cost <= 1e-24 * n_obs:
        return "residual at rounding level"
    if 0 <= old_cost - cost <= ftol * old_cost:
        return "cost no longer decreases"
    return ""
