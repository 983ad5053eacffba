"""The paper's identification methods and their baselines, selectable by name.

* ``adaptive`` -- M1, the paper's adaptive iterative identification (Section 4, Steps 1-4),
* ``iterative`` -- M2, plain iterative identification: full pseudo-inverse steps, no weights,
* ``lm`` -- M3, Levenberg-Marquardt with adaptive (Nielsen) damping,
* ``gn`` -- plain Gauss-Newton with a scale-free stopping rule: the reference of an
  efficient estimator that the default method is compared with.

All of them solve the whitened problem of :class:`~calib.identify.problem.Problem` (pose
errors in frame k divided by their 1-sigma), with the pseudo-inverse taken of the
column-scaled Jacobian (identical to the paper's ``J^+`` when ``J`` has full rank; in
rank-deficient directions it returns the minimum-norm step in scaled units). ``||dU_q||`` in
the history is the Euclidean norm of the full (unweighted) solve ``J^+ E`` in the
parameters' own mixed units (rad and mm), as the paper's Fig. 7 plots it.
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import InputError
from .default import record
from .linalg import RANK_RTOL, decompose
from .methods import register_method
from .result import SolverResult

#: the weight groups of M1 in the order (w1, w2, w3)
WEIGHT_GROUPS = ("alpha", "theta", "length")

#: M1 settings of the paper: Section 5 (simulation) and Section 6 (experiment)
PRESETS = {
    "simulation": {
        "w": (1.0, 0.5, 0.5),
        "mu": (0.5, 0.5, 0.5),
        "sigma": (0.5, 0.5, 0.5),
        "eps_U": 1e-5,
        "eps_I": 200,
        "eps_w": (0.01, 0.005, 0.005),
    },
    "experiment": {
        "w": (1.0, 1.0, 1.0),
        "mu": (0.8, 0.5, 0.5),
        "sigma": (0.5, 0.5, 0.5),
        "eps_U": 1e-5,
        "eps_I": 200,
        "eps_w": (0.01, 0.005, 0.005),
    },
}


def _triple(v, name) -> np.ndarray:
    a = np.broadcast_to(np.asarray(v, dtype=float), (3,)).copy()
    if not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise InputError(f"method 'adaptive': {name} must be positive, got {v!r}")
    return a


def group_index(problem) -> np.ndarray:
    """Weight index (0: w1 alpha, 1: w2 theta, 2: w3 length) of every parameter.

    Parameters of any other group (terms of effects beyond the paper's model) get w2, the
    weight of the paper's non-kinematic (joint-angle) terms.
    """
    lookup = {g: i for i, g in enumerate(WEIGHT_GROUPS)}
    return np.array([lookup.get(str(g), 1) for g in problem.groups], dtype=int)


@register_method("adaptive", summary="M1: the paper's adaptive iterative identification")
def solve_adaptive(problem, x0, *, preset="simulation", w=None, mu=None, sigma=None,
                   eps_U=None, eps_I=None, eps_w=None, restart_from="start", max_iter=5000,
                   rcond=RANK_RTOL, callback=None):
    """M1, the paper's adaptive iterative identification (Section 4, Steps 1-4).

    Each iteration solves ``dU_q = J^+ E`` at the current parameters (Step 1) and adds
    ``w1 * dU`` to the alpha errors, ``w2 * dU`` to the joint-angle (Chebyshev) model and
    ``w3 * dU`` to the lengths ``d_a, d_d`` (Step 2; groups from ``ParamInfo.group``).

    Defaults are the paper's simulation settings (``preset="simulation"``: w = (1, .5, .5),
    mu = sigma = .5, eps_U = 1e-5, eps_I = 200, eps_w = (.01, .005, .005));
    ``preset="experiment"`` gives Section 6's (w = 1, mu = (.8, .5, .5)). Any of ``w``,
    ``mu``, ``sigma``, ``eps_w`` (scalars or triples) and ``eps_U``, ``eps_I`` override it.

    Our reading of Steps 3-4 (the paper is ambiguous; this is what the code does):

    * Step 3: "J^T J positive definite" means full numerical rank of the column-scaled
      Jacobian: the Cholesky factor of the scaled normal matrix exists with a condition
      estimate below 1e10, or else the SVD has no singular value below ``rcond * s_max``.
      If it is not, or if ``eps_I`` weighted steps have been taken since the weights last
      changed, the weights are multiplied by ``mu`` and the step
      of this linearisation is applied with the reduced weights; the counter q is not
      advanced for it (a non-finite step is not applied at all).
    * Step 4: when, after such a reduction, any weight is below its ``eps_w`` while
      ``||dU_q|| >= eps_U``, the current run stops and the method restarts with q = 1:
      from the nominal parameters ``x0`` (``restart_from="start"``, the literal reading of
      "let q = 1", since eq. 25 sums the steps from q = 1) or from the current estimate
      (``restart_from="current"``), with the *initial* weights of the previous run
      multiplied by ``sigma`` (multiplying the exhausted weights would end the run at once).
      When those restart weights are themselves below ``eps_w``, M1 gives up (not
      converged).
    * It stops, converged, when ``||dU_q|| < eps_U``; that last increment is added in full
      (it is the final term of eq. 25). ``max_iter`` bounds the total number of solves.

    ``history[i].weights`` holds (w1, w2, w3) of each step; ``extra`` lists the iterations
    where weights were reduced and where runs restarted.
    """
    if preset is not None and preset not in PRESETS:
        raise InputError(f"method 'adaptive': unknown preset '{preset}' "
                         f"(available: {', '.join(PRESETS)})")
    cfg = dict(PRESETS[preset]) if preset is not None else dict(PRESETS["simulation"])
    for key, val in (("w", w), ("mu", mu), ("sigma", sigma), ("eps_U", eps_U),
                     ("eps_I", eps_I), ("eps_w", eps_w)):
        if val is not None:
            cfg[key] = val
    w0 = _triple(cfg["w"], "w")
    mu_ = _triple(cfg["mu"], "mu")
    sig_ = _triple(cfg["sigma"], "sigma")
    epsw = _triple(cfg["eps_w"], "eps_w")
    epsU = float(cfg["eps_U"])
    epsI = int(cfg["eps_I"])
    if restart_from not in ("start", "current"):
        raise InputError(f"method 'adaptive': restart_from must be 'start' or 'current', "
                         f"got {restart_from!r}")
    t0 = time.perf_counter()
    gidx = group_index(problem)
    P = problem.n_params
    x_start = np.array(x0, dtype=float)
    x = x_start.copy()
    lin = problem.linearise(x)
    history = [record(problem, lin.r, 0.0, t0, weights=w0)]
    w_run = w0.copy()
    wts = w0.copy()
    count = 0
    first = None
    reductions, restarts = [], []
    converged, message = False, f"stopped after max_iter={max_iter} solves"
    n_iter = 0
    for n_iter in range(1, max_iter + 1):  # noqa: B007 (kept after the loop)
        dec = decompose(lin, rcond, problem=problem, p=x)
        dU, _ = dec.step(0.0)
        finite = bool(np.all(np.isfinite(dU)))
        norm = float(np.linalg.norm(dU)) if finite else float("inf")
        if first is None and finite:
            first = x + dU
        if finite and norm < epsU:
            x = x + dU
            r = problem.residual(x)
            rec = record(problem, r, norm, t0, weights=wts)
            history.append(rec)
            if callback is not None:
                callback(rec, x)
            converged, message = True, f"||dU_q|| = {norm:.3g} < eps_U = {epsU:g}"
            break
        if dec.rank < P or count >= epsI or not finite:
            wts = wts * mu_
            count = 0
            reductions.append(n_iter)
            if np.any(wts < epsw):
                # Step 4: this run stops; restart with q = 1 and sigma-reduced weights
                w_run = w_run * sig_
                restarts.append(n_iter)
                if np.any(w_run < epsw):
                    message = (f"weights exhausted after {len(restarts)} restarts "
                               f"(||dU_q|| = {norm:.3g} >= eps_U)")
                    break
                wts = w_run.copy()
                if restart_from == "start":
                    x = x_start.copy()
                lin = problem.linearise(x)
                rec = record(problem, lin.r, norm, t0, weights=wts, accepted=False)
                history.append(rec)
                if callback is not None:
                    callback(rec, x)
                continue
        if not finite:
            rec = record(problem, lin.r, norm, t0, weights=wts, accepted=False)
            history.append(rec)
            if callback is not None:
                callback(rec, x)
            continue
        x_new = x + wts[gidx] * dU
        lin_new = problem.linearise(x_new)
        if not np.isfinite(lin_new.cost):
            # the model cannot be evaluated there: keep x and shrink on the next pass
            count = epsI
            rec = record(problem, lin.r, norm, t0, weights=wts, accepted=False)
        else:
            x, lin = x_new, lin_new
            count += 1
            rec = record(problem, lin.r, norm, t0, weights=wts)
        history.append(rec)
        if callback is not None:
            callback(rec, x)
    return SolverResult(
        params=x,
        history=tuple(history),
        converged=converged,
        message=message,
        n_iter=n_iter,
        elapsed_s=time.perf_counter() - t0,
        first_step=first,
        extra={"weight_reductions_at": reductions, "restarts_at": restarts,
               "preset": preset, "restart_from": restart_from},
    )


def _plain_gauss_newton(problem, x0, *, max_iter, rcond, callback, stop):
    """Full Gauss-Newton steps ``x += J^+ r``; ``stop(norm_dx, norm_dz, xs_norm, cost_old,
    cost_new)`` returns a message when the iteration should end."""
    t0 = time.perf_counter()
    x = np.array(x0, dtype=float)
    lin = problem.linearise(x)
    cost0 = lin.cost
    history = [record(problem, lin.r, 0.0, t0)]
    first = None
    converged, message = False, f"stopped after max_iter={max_iter} iterations"
    n_iter = 0
    for n_iter in range(1, max_iter + 1):  # noqa: B007 (kept after the loop)
        dec = decompose(lin, rcond, problem=problem, p=x)
        dx, dz = dec.step(0.0)
        if not np.all(np.isfinite(dx)):
            message = "diverged (non-finite step); last finite estimate returned"
            break
        x_new = x + dx
        lin_new = problem.linearise(x_new)
        if not np.isfinite(lin_new.cost) or lin_new.cost > 1e12 * max(cost0, 1.0):
            message = "diverged (cost exploded); last estimate before it returned"
            break
        if first is None:
            first = x_new.copy()
        xs_norm = float(np.linalg.norm(x * dec.D))
        old_cost = lin.cost
        x, lin = x_new, lin_new
        rec = record(problem, lin.r, float(np.linalg.norm(dx)), t0)
        history.append(rec)
        if callback is not None:
            callback(rec, x)
        why = stop(float(np.linalg.norm(dx)), float(np.linalg.norm(dz)), xs_norm, old_cost,
                   lin.cost)
        if why:
            converged, message = True, why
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


@register_method("iterative", summary="M2: plain iterative identification (full steps)")
def solve_iterative(problem, x0, *, eps_U=1e-5, max_iter=200, rcond=RANK_RTOL, callback=None):
    """M2, plain iterative identification (the paper's baseline, its ref. 26).

    Repeats the linear identification ``x += J^+ E`` at the new parameters with full steps
    and no weights, damping or line search, until ``||dU_q|| < eps_U`` (the paper's absolute
    threshold in mixed units, 1e-5) or ``max_iter`` (the paper's eps_I = 200) iterations.
    If the cost explodes or becomes non-finite it stops and reports divergence.
    """
    def stop(ndx, ndz, xs, c_old, c_new):
        return f"||dU_q|| = {ndx:.3g} < eps_U = {eps_U:g}" if ndx < eps_U else ""

    return _plain_gauss_newton(problem, x0, max_iter=max_iter, rcond=rcond,
                               callback=callback, stop=stop)


@register_method("gn", summary="plain Gauss-Newton reference (full steps, relative stop)")
def solve_gn(problem, x0, *, max_iter=50, xtol=1e-12, ftol=1e-15, rcond=RANK_RTOL,
             callback=None):
    """Plain Gauss-Newton: full steps ``x += J^+ r`` (no damping, no line search), stopping
    when the column-scaled step is below ``xtol`` relative to the scaled estimate or the
    cost changes by less than ``ftol`` relative. The same iteration as M2 with a
    scale-free stopping rule; the reference the default method must match on noisy data.
    """
    def stop(ndx, ndz, xs, c_old, c_new):
        if ndz <= xtol * (xtol + xs):
            return "step below tolerance"
        if c_new <= 1e-24 * problem.n_obs:
            return "residual at rounding level"
        if abs(c_old - c_new) <= ftol * c_old:
            return "cost no longer changes"
        return ""

    return _plain_gauss_newton(problem, x0, max_iter=max_iter, rcond=rcond,
                               callback=callback, stop=stop)


@register_method("lm", summary="M3: Levenberg-Marquardt with adaptive damping")
def solve_lm(problem, x0, *, tau=1e-3, max_iter=200, xtol=1e-12, gtol=1e-12, ftol=1e-15,
             rcond=RANK_RTOL, callback=None):
    """M3, Levenberg-Marquardt with adaptive damping (the paper's baseline, its ref. 27).

    Marquardt's scaled form (damping ``mu`` added to the column-scaled normal matrix, i.e.
    ``J^T J + mu diag(J^T J)``), started at ``mu = tau`` and adapted with Nielsen's rule
    from the gain ratio ``rho`` of actual to predicted decrease: after a success
    ``mu *= max(1/3, 1 - (2 rho - 1)^3)``, after a failure ``mu *= nu, nu *= 2``.
    Stops on a small scaled step (``xtol``), a small scaled gradient (``gtol``), a stalled
    cost (``ftol``) or after ``max_iter`` accepted steps. Only accepted steps appear in the
    history; ``extra["rejected"]`` counts the others.
    """
    t0 = time.perf_counter()
    x = np.array(x0, dtype=float)
    lin = problem.linearise(x)
    history = [record(problem, lin.r, 0.0, t0)]
    mu, nu = float(tau), 2.0
    first = None
    rejected = 0
    converged, message = False, f"stopped after max_iter={max_iter} iterations"
    n_iter = 0
    for n_iter in range(1, max_iter + 1):  # noqa: B007 (kept after the loop)
        dec = decompose(lin, rcond, problem=problem, p=x)
        grad_inf = float(np.max(np.abs(dec.gradient))) if dec.D.size else 0.0
        if grad_inf <= gtol * max(np.sqrt(2.0 * lin.cost), 1e-300) * np.sqrt(dec.s_max2):
            converged, message = True, "gradient below tolerance"
            n_iter -= 1
            break
        xs_norm = float(np.linalg.norm(x * dec.D))
        while True:
            dx, dz = dec.step(mu)
            x_new = x + dx
            lin_new = problem.linearise(x_new)
            pred = dec.predicted_decrease(dz)
            actual = lin.cost - lin_new.cost
            rho = actual / pred if pred > 0 else -1.0
            if np.isfinite(lin_new.cost) and rho > 0:
                mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
                nu = 2.0
                break
            rejected += 1
            mu *= nu
            nu *= 2.0
            if mu > 1e16:
                break
        if mu > 1e16:
            converged, message = True, "no step reduces the cost any more (at a minimum)"
            break
        if first is None:
            first = x_new.copy()
        old_cost = lin.cost
        x, lin = x_new, lin_new
        rec = record(problem, lin.r, float(np.linalg.norm(dx)), t0, damping=mu)
        history.append(rec)
        if callback is not None:
            callback(rec, x)
        if float(np.linalg.norm(dz)) <= xtol * (xtol + xs_norm):
            converged, message = True, "step below tolerance"
            break
        if lin.cost <= 1e-24 * problem.n_obs:
            converged, message = True, "residual at rounding level"
            break
        if 0 <= old_cost - lin.cost <= ftol * old_cost:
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
        extra={"rejected": rejected},
    )
