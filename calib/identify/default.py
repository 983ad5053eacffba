"""The default identification method: scaled, rank-revealing Gauss-Newton with adaptive
Levenberg-Marquardt damping.

Each iteration linearises the whitened problem (Jacobian assembled in row chunks for large
problems, so memory stays bounded), column-scales it (millimetre and radian parameters weigh
alike), decomposes it (:mod:`calib.identify.linalg`: normal equations when well conditioned,
SVD otherwise), drops directions below ``rcond * s_max`` (a combination the data cannot
determine gets no step instead of a huge one), and takes the Gauss-Newton step. If the cost
does not fall, damping ``lambda`` (in the scaled space) is raised and the step retried from
the same decomposition; after a success it is lowered again, reaching pure Gauss-Newton
near the solution: quadratic convergence and the efficiency of Gauss-Newton at the optimum.
"""

from __future__ import annotations

import numpy as np

from calib.identify.iteration import RunLog, relative_stop
from calib.identify.linalg import RANK_RTOL, decompose
from calib.identify.methods import register_method
from calib.identify.problem import CHUNK_MB


@register_method("default", summary="scaled rank-revealing Gauss-Newton with adaptive damping")
def solve_default(problem, x0, *, max_iter=100, xtol=1e-12, ftol=1e-15, mtol=1e-6,
                  rcond=RANK_RTOL, chunk_mb=None, route="auto", callback=None):
    """Identify by scaled, truncated Gauss-Newton with adaptive LM damping.

    Stops when the scaled step falls below ``xtol`` (relative), the last step moved the
    predictions by less than ``mtol`` measurement sigmas (``|J dx|``, its length in units of
    the estimate's own standard deviation), the cost stops falling (relative change below
    ``ftol``), the residual is at rounding level, or after ``max_iter`` iterations.
    ``chunk_mb`` bounds the Jacobian memory (default ``calib.identify.problem.CHUNK_MB``);
    ``route`` "auto", "gram" or "svd" forces the decomposition (see
    :mod:`calib.identify.linalg`). ``callback(iteration, params)`` is
    called after each iteration.
    """
    chunk = CHUNK_MB if chunk_mb is None else float(chunk_mb)
    log = RunLog(problem, callback)
    x = np.array(x0, dtype=float)
    lin = problem.linearise(x, chunk_mb=chunk)
    log.start(lin.r)
    lam = 0.0
    first = None
    routes = set()
    converged, message = False, f"stopped after max_iter={max_iter} iterations"
    n_iter = 0
    for n_iter in range(1, max_iter + 1):  # noqa: B007 (kept after the loop)
        dec = decompose(lin, rcond, problem=problem, p=x, route=route)
        routes.add(dec.route)
        s_max2 = dec.s_max2
        xs_norm = float(np.linalg.norm(x * dec.D))
        old_cost = lin.cost
        dx, dz, lin_new, lam = _damped_step(problem, x, lin, dec, lam, chunk)
        at_minimum = lin_new is None
        if at_minimum:
            dx, dz, lin_new = np.zeros_like(x), np.zeros_like(x), lin
        elif first is None:
            first = x + dx
        x, lin = x + dx, lin_new
        log.step(lin.r, x, float(np.linalg.norm(dx)), damping=lam)
        lam = lam / 10.0 if lam > 1e-9 * s_max2 else 0.0
        if at_minimum:
            converged, message = True, "no step reduces the cost any more (at a minimum)"
            break
        why = relative_stop(float(np.linalg.norm(dz)), xs_norm, old_cost, lin.cost, problem.n_obs,
                            xtol=xtol, ftol=ftol)
        # the predictions moved by less than mtol sigmas (tested after the step size)
        small_move = 2.0 * max(dec.predicted_decrease(dz), 0.0) <= mtol**2 and lam == 0.0
        if why != "step below tolerance" and small_move:
            why = f"last step below {mtol:g} standard deviations"
        if why:
            converged, message = True, why
            break
    return log.result(x, converged, message, n_iter, first,
                      extra={"decomposition": "+".join(sorted(routes))})


def _damped_step(problem, x, lin, dec, lam, chunk):
    """The step from ``x`` with the least damping (from ``lam`` up, x10 each time) that does
    not raise the cost: ``(dx, dz, linearisation there, lam)``; the linearisation is None
    when even a damping of 1e12 * s_max^2 finds none (``x`` is at a minimum)."""
    s_max2 = dec.s_max2
    while True:
        dx, dz = dec.step(lam)
        lin_new = problem.linearise(x + dx, chunk_mb=chunk)
        if np.isfinite(lin_new.cost) and lin_new.cost <= lin.cost * (1 + 1e-12) + 1e-300:
            return dx, dz, lin_new, lam
        lam = max(10.0 * lam, 1e-6 * s_max2)
        if lam > 1e12 * s_max2:
            return dx, dz, None, lam
