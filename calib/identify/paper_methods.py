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

from dataclasses import dataclass

import numpy as np

from calib.identify.iteration import RunLog, relative_stop
from calib.identify.linalg import RANK_RTOL, decompose
from calib.identify.methods import register_method
from calib.utils.errors import InputError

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


@dataclass(frozen=True)
class AdaptiveSettings:
    """M1's settings: initial weights ``w``, reduction factors ``mu`` (Step 3) and
    ``sigma`` (Step 4), weight floors ``eps_w`` (triples in the order of
    :data:`WEIGHT_GROUPS`), the step threshold ``eps_U`` (mixed units) and ``eps_I``, the
    number of weighted steps before the weights are reduced anyway."""

    w: np.ndarray
    mu: np.ndarray
    sigma: np.ndarray
    eps_w: np.ndarray
    eps_U: float
    eps_I: int

    @classmethod
    def from_options(cls, preset="simulation", **overrides) -> AdaptiveSettings:
        """A preset of :data:`PRESETS` (None: "simulation") with the options that are not
        None replacing its values; bad values raise InputError naming the option."""
        if preset is not None and preset not in PRESETS:
            raise InputError(f"method 'adaptive': unknown preset '{preset}' "
                             f"(available: {', '.join(PRESETS)})")
        cfg = dict(PRESETS["simulation" if preset is None else preset])
        cfg.update({key: val for key, val in overrides.items() if val is not None})
        return cls(w=_triple(cfg["w"], "w"), mu=_triple(cfg["mu"], "mu"),
                   sigma=_triple(cfg["sigma"], "sigma"), eps_w=_triple(cfg["eps_w"], "eps_w"),
                   eps_U=float(cfg["eps_U"]), eps_I=int(cfg["eps_I"]))


class AdaptiveWeights:
    """M1's weights through Steps 3-4, in our reading (the paper is ambiguous):

    * Step 3: "J^T J positive definite" means full numerical rank of the column-scaled
      Jacobian: the Cholesky factor of the scaled normal matrix exists with a condition
      estimate below 1e10, or else the SVD has no singular value below ``rcond * s_max``.
      If it is not, or if ``eps_I`` weighted steps have been taken since the weights last
      changed, the weights are multiplied by ``mu`` (:meth:`reduce`) and the step of this
      linearisation is applied with the reduced weights; the counter q is not advanced for
      it (a non-finite step is not applied at all).
    * Step 4: when, after such a reduction, any weight is below its ``eps_w`` while
      ``||dU_q|| >= eps_U``, the current run stops and the method restarts with q = 1:
      from the nominal parameters ``x0`` (``restart_from="start"``, the literal reading of
      "let q = 1", since eq. 25 sums the steps from q = 1) or from the current estimate
      (``restart_from="current"``), with the *initial* weights of the previous run
      multiplied by ``sigma`` (multiplying the exhausted weights would end the run at once).
      When those restart weights are themselves below ``eps_w``, M1 gives up (not
      converged).
    """

    def __init__(self, settings: AdaptiveSettings):
        self.settings = settings
        self.run_start = settings.w.copy()  # initial weights of the current run
        self.now = settings.w.copy()
        self.steps = 0  # weighted steps since the weights last changed
        self.reductions: list[int] = []
        self.restarts: list[int] = []

    def due(self, full_rank: bool, finite: bool) -> bool:
        """Whether Step 3 reduces the weights before this linearisation's step."""
        return not full_rank or not finite or self.steps >= self.settings.eps_I

    def count_step(self, accepted: bool) -> None:
        """Count a weighted step; one the model could not evaluate makes the next
        linearisation reduce the weights."""
        self.steps = self.steps + 1 if accepted else self.settings.eps_I

    def reduce(self, q: int) -> str:
        """Step 3 at solve ``q``, and Step 4 when a weight falls below its floor: returns
        "" (go on), "restart" (weights reset to the sigma-reduced initial ones) or
        "exhausted" (M1 gives up)."""
        s = self.settings
        self.now, self.steps = self.now * s.mu, 0
        self.reductions.append(q)
        if not np.any(self.now < s.eps_w):
            return ""
        self.run_start = self.run_start * s.sigma
        self.restarts.append(q)
        if np.any(self.run_start < s.eps_w):
            return "exhausted"
        self.now = self.run_start.copy()
        return "restart"


@register_method("adaptive", summary="M1: the paper's adaptive iterative identification")
def solve_adaptive(problem, x0, *, preset="simulation", w=None, mu=None, sigma=None,
                   eps_U=None, eps_I=None, eps_w=None, restart_from="start", max_iter=5000,
                   rcond=RANK_RTOL, callback=None):
    """M1, the paper's adaptive iterative identification (Section 4, Steps 1-4).

    Each iteration solves ``dU_q = J^+ E`` at the current parameters (Step 1) and adds
    ``w1 * dU`` to the alpha errors, ``w2 * dU`` to the joint-angle (Chebyshev) model and
    ``w3 * dU`` to the lengths ``d_a, d_d`` (Step 2; groups from ``ParamInfo.group``).
    Steps 3-4 (weight reductions and restarts) as :class:`AdaptiveWeights` reads them.

    Defaults are the paper's simulation settings (``preset="simulation"``: w = (1, .5, .5),
    mu = sigma = .5, eps_U = 1e-5, eps_I = 200, eps_w = (.01, .005, .005));
    ``preset="experiment"`` gives Section 6's (w = 1, mu = (.8, .5, .5)). Any of ``w``,
    ``mu``, ``sigma``, ``eps_w`` (scalars or triples) and ``eps_U``, ``eps_I`` override it.
    ``restart_from`` is "start" (restart from ``x0``) or "current". It stops, converged,
    when ``||dU_q|| < eps_U``; that last increment is added in full (it is the final term
    of eq. 25). ``max_iter`` bounds the total number of solves.

    ``history[i].weights`` holds (w1, w2, w3) of each step; ``extra`` lists the iterations
    where weights were reduced and where runs restarted.
    """
    settings = AdaptiveSettings.from_options(preset, w=w, mu=mu, sigma=sigma, eps_U=eps_U,
                                             eps_I=eps_I, eps_w=eps_w)
    if restart_from not in ("start", "current"):
        raise InputError(f"method 'adaptive': restart_from must be 'start' or 'current', "
                         f"got {restart_from!r}")
    log = RunLog(problem, callback)
    weights = AdaptiveWeights(settings)
    gidx = group_index(problem)
    x_start = np.array(x0, dtype=float)
    x = x_start.copy()
    lin = problem.linearise(x)
    log.start(lin.r, weights=weights.now)
    first = None
    converged, message = False, f"stopped after max_iter={max_iter} solves"
    n_iter = 0
    for n_iter in range(1, max_iter + 1):  # noqa: B007 (kept after the loop)
        dec = decompose(lin, rcond, problem=problem, p=x)  # Step 1: dU_q = J^+ E
        dU, _ = dec.step(0.0)
        finite = bool(np.all(np.isfinite(dU)))
        norm = float(np.linalg.norm(dU)) if finite else float("inf")
        if first is None and finite:
            first = x + dU
        if finite and norm < settings.eps_U:  # converged: the last increment in full
            x = x + dU
            log.step(problem.residual(x), x, norm, weights=weights.now)
            converged, message = True, f"||dU_q|| = {norm:.3g} < eps_U = {settings.eps_U:g}"
            break
        full_rank = dec.rank >= problem.n_params
        change = weights.reduce(n_iter) if weights.due(full_rank, finite) else ""
        if change == "exhausted":
            message = (f"weights exhausted after {len(weights.restarts)} restarts "
                       f"(||dU_q|| = {norm:.3g} >= eps_U)")
            break
        if change == "restart":  # Step 4: q = 1 again, with the sigma-reduced weights
            x = x_start.copy() if restart_from == "start" else x
            lin = problem.linearise(x)
        accepted = False
        if finite and not change:  # Step 2: the weighted step, if the model can be evaluated
            x, lin, accepted = _weighted_step(problem, x, lin, weights.now[gidx] * dU)
            weights.count_step(accepted)
        log.step(lin.r, x, norm, weights=weights.now, accepted=accepted)
    return log.result(x, converged, message, n_iter, first,
                      extra={"weight_reductions_at": weights.reductions,
                             "restarts_at": weights.restarts, "preset": preset,
                             "restart_from": restart_from})


def _weighted_step(problem, x, lin, dx):
    """``(x + dx, its linearisation, True)``, or ``(x, lin, False)`` when the model cannot
    be evaluated at ``x + dx`` (non-finite cost): M1 then keeps ``x`` and shrinks next."""
    lin_new = problem.linearise(x + dx)
    if not np.isfinite(lin_new.cost):
        return x, lin, False
    return x + dx, lin_new, True


def _plain_gauss_newton(problem, x0, *, max_iter, rcond, callback, stop):
    """Full Gauss-Newton steps ``x += J^+ r``; ``stop(norm_dx, norm_dz, xs_norm, cost_old,
    cost_new)`` returns a message when the iteration should end."""
    log = RunLog(problem, callback)
    x = np.array(x0, dtype=float)
    lin = problem.linearise(x)
    cost0 = lin.cost
    log.start(lin.r)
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
        log.step(lin.r, x, float(np.linalg.norm(dx)))
        why = stop(float(np.linalg.norm(dx)), float(np.linalg.norm(dz)), xs_norm, old_cost,
                   lin.cost)
        if why:
            converged, message = True, why
            break
    return log.result(x, converged, message, n_iter, first)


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
    log = RunLog(problem, callback)
    x = np.array(x0, dtype=float)
    lin = problem.linearise(x)
    log.start(lin.r)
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
        log.step(lin.r, x, float(np.linalg.norm(dx)), damping=mu)
        why = relative_stop(float(np.linalg.norm(dz)), xs_norm, old_cost, lin.cost, problem.n_obs,
                            xtol=xtol, ftol=ftol)
        if why:
            converged, message = True, why
            break
    return log.result(x, converged, message, n_iter, first, extra={"rejected": rejected})
