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

import time

import numpy as np

from .linalg import RANK_RTOL, decompose
from .methods import register_method
from .result import Iteration, SolverResult


def record(problem, r, step_norm, t0, damping=0.0, accepted=True, weights=()) -> Iteration:
    """Iteration record from the whitened residual ``r`` after a step."""
    s = problem.summary_from_residual(r)
    return Iteration(
        step_norm=float(step_norm),
        pos_rms_mm=s["pos_rms_mm"],
        rot_rms_rad=s["rot_rms_rad"],
        cost=s["cost"],
        weights=tuple(float(w) for w in weights),
        damping=float(damping),
        elapsed_s=time.perf_counter() - t0,
        accepted=accepted,
    )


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
    from .problem import CHUNK_MB

    chunk = CHUNK_MB if chunk_mb is None else float(chunk_mb)
    t0 = time.perf_counter()
    x = np.array(x0, dtype=float)
    lin = problem.linearise(x, chunk_mb=chunk)
    cost = lin.cost
    history = [record(problem, lin.r, 0.0, t0)]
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
        at_minimum = False
        while True:
            dx, dz = dec.step(lam)
            x_new = x + dx
            lin_new = problem.linearise(x_new, chunk_mb=chunk)
            cost_new = lin_new.cost
            if np.isfinite(cost_new) and cost_new <= cost * (1 + 1e-12) + 1e-300:
                break
            lam = max(10.0 * lam, 1e-6 * s_max2)
            if lam > 1e12 * s_max2:
                at_minimum = True
                dx, dz = np.zeros_like(x), np.zeros_like(x)
                x_new, lin_new, cost_new = x, lin, cost
                break
        if first is None and not at_minimum:
            first = x_new.copy()
        decrease = cost - cost_new
        x, lin = x_new, lin_new
        old_cost, cost = cost, cost_new
        rec = record(problem, lin.r, float(np.linalg.norm(dx)), t0, damping=lam)
        history.append(rec)
        if callback is not None:
            callback(rec, x)
        lam = lam / 10.0 if lam > 1e-9 * s_max2 else 0.0
        if at_minimum:
            converged, message = True, "no step reduces the cost any more (at a minimum)"
            break
        if float(np.linalg.norm(dz)) <= xtol * (xtol + xs_norm):
            converged, message = True, "step below tolerance"
            break
        if 2.0 * max(dec.predicted_decrease(dz), 0.0) <= mtol**2 and lam == 0.0:
            converged, message = True, f"last step below {mtol:g} standard deviations"
            break
        if cost <= 1e-24 * problem.n_obs:
            converged, message = True, "residual at rounding level"
            break
        if 0 <= decrease <= ftol * old_cost:
            converged, message = True, "cost no longer decreases"
            break
    return SolverResult(
        params=x,
        history=tuple(history),
        converged=converged,
        message=message,
        n_iter=n_iter,
        elapsed_s=time.perf_counter() - t0,
        first_step=first,
        extra={"decomposition": "+".join(sorted(routes))},
    )
