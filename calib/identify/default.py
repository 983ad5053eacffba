"""The default identification method: scaled, rank-revealing Gauss-Newton with adaptive
Levenberg-Marquardt damping.

Each iteration column-scales the whitened Jacobian (so millimetre and radian parameters
weigh alike), takes its SVD, drops directions below ``rcond * s_max`` (a parameter
combination the data cannot determine gets no step instead of a huge one), and solves the
Gauss-Newton step. If the cost does not fall, damping ``lambda`` (in the scaled space) is
raised and the step retried; after a success it is lowered again, reaching pure
Gauss-Newton near the solution, which gives quadratic convergence and the efficiency of
plain Gauss-Newton at the optimum.
"""

from __future__ import annotations

import time

import numpy as np

from .identifiability import RANK_RTOL, column_scale
from .methods import register_method
from .result import Iteration, SolverResult


def _record(problem, x, step_norm, t0, damping=0.0, accepted=True, weights=()):
    s = problem.summary(x)
    return Iteration(
        step_norm=float(step_norm),
        pos_rms_mm=s["pos_rms_mm"],
        rot_rms_rad=s["rot_rms_rad"],
        cost=s["cost"],
        weights=tuple(weights),
        damping=float(damping),
        elapsed_s=time.perf_counter() - t0,
        accepted=accepted,
    )


def scaled_svd_step(J, r, rcond=RANK_RTOL, damping=0.0):
    """Truncated, column-scaled (optionally damped) least-squares step for ``J dx ~= r``.

    Returns ``(dx, scaled_step_norm, singular_values)``.
    """
    D = column_scale(J)
    U, s, Vt = np.linalg.svd(J / D, full_matrices=False)
    g = U.T @ r
    keep = s > rcond * s[0]
    f = np.zeros_like(s)
    f[keep] = s[keep] / (s[keep] ** 2 + damping)
    dz = Vt.T @ (f * g)
    return dz / D, float(np.linalg.norm(dz)), s


@register_method("default", summary="scaled rank-revealing Gauss-Newton with adaptive damping")
def solve_default(problem, x0, *, max_iter=100, xtol=1e-12, ftol=1e-15, rcond=RANK_RTOL,
                  callback=None):
    """Identify by scaled, truncated-SVD Gauss-Newton with adaptive LM damping.

    Stops when the scaled step falls below ``xtol`` (relative), the cost stops falling
    (relative change below ``ftol``), the residual is at rounding level, or after
    ``max_iter`` iterations. ``callback(iteration_record)`` is called after each iteration.
    """
    t0 = time.perf_counter()
    x = np.array(x0, dtype=float)
    r, J = problem.residual_and_jacobian(x)
    cost = 0.5 * float(r @ r)
    history = [_record(problem, x, 0.0, t0)]
    lam = 0.0
    first = None
    converged, message = False, f"stopped after max_iter={max_iter} iterations"
    n_iter = 0
    for n_iter in range(1, max_iter + 1):  # noqa: B007 (kept after the loop)
        D = column_scale(J)
        U, s, Vt = np.linalg.svd(J / D, full_matrices=False)
        g = U.T @ r
        keep = s > rcond * s[0]
        xs_norm = float(np.linalg.norm(x * D))
        while True:
            f = np.zeros_like(s)
            f[keep] = s[keep] / (s[keep] ** 2 + lam)
            dz = Vt.T @ (f * g)
            dx = dz / D
            x_new = x + dx
            r_new, J_new = problem.residual_and_jacobian(x_new)
            cost_new = 0.5 * float(r_new @ r_new)
            if np.isfinite(cost_new) and cost_new <= cost * (1 + 1e-12) + 1e-300:
                break
            lam = max(10.0 * lam, 1e-6 * s[0] ** 2)
            if lam > 1e12 * s[0] ** 2:
                message = "no step reduces the cost any more (at a minimum)"
                converged = True
                dx = np.zeros_like(x)
                x_new, r_new, J_new, cost_new = x, r, J, cost
                break
        step_norm = float(np.linalg.norm(dx))
        if first is None:
            first = x_new.copy()
        dz_norm = float(np.linalg.norm(dz))
        decrease = cost - cost_new
        x, r, J = x_new, r_new, J_new
        old_cost, cost = cost, cost_new
        rec = _record(problem, x, step_norm, t0, damping=lam)
        history.append(rec)
        if callback is not None:
            callback(rec)
        lam = lam / 10.0 if lam > 1e-9 * s[0] ** 2 else 0.0
        if converged:
            break
        if dz_norm <= xtol * (xtol + xs_norm):
            converged, message = True, "step below tolerance"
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
    )
