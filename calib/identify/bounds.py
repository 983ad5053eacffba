"""Sign-constrained parameters: an estimate the data would put below its physical bound.

An effect may declare a lower bound for a parameter (``Param.lower``: a compliance, 1 /
stiffness, is not negative). The identification honours it with an *active set*:

1. fit with every parameter free (for a start inside the bounds this is the unconstrained
   fit itself, so a fit where no bound is active is the plain fit, to the bit);
2. a bounded parameter whose estimate fell below its bound is held at the bound (removed
   from the free set) and the fit is redone;
3. a held parameter is released when the profiled gradient at the fit says it wants to go
   up (the Karush-Kuhn-Tucker test: its Lagrange multiplier has the wrong sign), by more
   than :data:`RELEASE_Z` of its own standard deviation; the one that wants it most is
   released first and the fit redone.

Deterministic, a few rounds (at most :func:`max_rounds`); a set of held parameters seen
before ends the loop. Held parameters are not normal estimates: the result names them
(:func:`held_entries`), with the value the data prefer (the linearised unconstrained
optimum, below the bound) and a one-sided upper limit instead of a sigma.

:func:`active_set` is the rule alone (any fit that can hold parameters), shared by the
identification (:func:`solve_bounded`, :func:`with_bounds` around any registered method)
and the model lab's warm-started fit (:func:`calib.lab.diagnose.linalg.fit`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.effects.base import ONE_SIDED_Z95
from calib.identify.problem import Linearisation
from calib.identify.result import SolverResult

#: a held parameter is released when it wants to move up by more than this many of its
#: own standard deviations (profiled): below it, holding it costs nothing measurable and
#: rounding cannot make the set cycle
RELEASE_Z = 1e-3


def max_rounds(n_bounded: int) -> int:
    """Fits the active set may take for ``n_bounded`` bounded parameters (2 to 12)."""
    return int(min(2 + 2 * n_bounded, 12))


def profiled(N: np.ndarray, g: np.ndarray, held: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """KKT figures of the ``held`` (P,) bool parameters of a linearised least-squares
    problem ``J dx ~= r`` (``N = J^T J``, ``g = J^T r``), the free ones re-optimised.

    Returns ``z`` (P,): the profiled gradient of each held parameter in units of its own
    profiled standard deviation (> 0: the cost falls when it moves up; 0 for free ones),
    and ``dx`` (P,): the joint step of the held parameters to the unconstrained optimum of
    the linearised problem (parameter units; 0 for free ones). Column-scaled, truncated
    (pseudo-inverse) solves, so an ill-conditioned free set does no harm.
    """
    N, g = np.asarray(N, float), np.asarray(g, float)
    held = np.asarray(held, bool)
    z, dx = np.zeros(g.size), np.zeros(g.size)
    if not held.any():
        return z, dx
    d = np.sqrt(np.clip(np.diag(N), 0.0, None))
    d = np.where(d > 0, d, 1.0)
    Ns, gs = N / d[:, None] / d[None, :], g / d
    F, S = np.flatnonzero(held), np.flatnonzero(~held)
    A_FF, g_F = Ns[np.ix_(F, F)], gs[F]
    if S.size:
        X = np.linalg.lstsq(Ns[np.ix_(S, S)], np.column_stack([Ns[np.ix_(S, F)], gs[S]]), rcond=1e-12)[0]
        A_FF = A_FF - Ns[np.ix_(F, S)] @ X[:, :-1]
        g_F = g_F - Ns[np.ix_(F, S)] @ X[:, -1]
    info = np.clip(np.diag(A_FF), 0.0, None)
    z[F] = np.where(info > 0, g_F / np.sqrt(np.where(info > 0, info, 1.0)), 0.0)
    dx[F] = np.linalg.lstsq(A_FF, g_F, rcond=1e-12)[0] / d[F]
    return z, dx


def active_set(fit, x0: np.ndarray, lower: np.ndarray, kkt):
    """The active-set rule (module docstring) around ``fit``.

    fit(x_start (P,), held (P,) bool) -> x (P,): a fit from ``x_start`` with the held
    parameters kept at their start value; kkt(x, held) -> z (P,): the profiled gradients
    of :func:`profiled` at ``x``. ``lower`` (P,): bounds, -inf where none. Returns
    ``(x, held, rounds)``: the estimate (every bounded parameter at or above its bound),
    the parameters held at their bound, and the number of fits.
    """
    lower = np.asarray(lower, dtype=float)
    bounded = np.isfinite(lower)
    x = np.array(x0, dtype=float)
    held = bounded & (x < lower)  # a start below its bound starts at the bound, held
    x[held] = lower[held]
    seen = {tuple(np.flatnonzero(held))}
    rounds = 0
    limit = max_rounds(int(bounded.sum()))
    while True:
        x = np.asarray(fit(x, held), dtype=float)
        rounds += 1
        below = bounded & ~held & (x < lower)
        if below.any():
            held = held | below
            x = np.where(held, np.where(bounded, lower, x), x)
            if rounds < limit:
                seen.add(tuple(np.flatnonzero(held)))
                continue
            x = np.asarray(fit(x, held), dtype=float)  # last round: hold them and stop
            rounds += 1
            break
        if not held.any() or rounds >= limit:
            break
        z = np.where(held, kkt(x, held), -np.inf)
        i = int(np.argmax(z))
        if not z[i] > RELEASE_Z:
            break
        trial = held.copy()
        trial[i] = False
        key = tuple(np.flatnonzero(trial))
        if key in seen:
            break
        seen.add(key)
        held = trial
    x = np.where(bounded & (x < lower), lower, x)  # rounding: never below a bound
    return x, held, rounds


class HeldProblem:
    """A :class:`~calib.identify.problem.Problem` with some parameters held at fixed values:
    the free parameters (P_free,) are what the methods see; the held ones keep their
    values in ``x_full``. Offers what the identification methods use (linearise,
    triangular_factor, residual, summaries); everything else comes from the problem."""

    def __init__(self, problem, held: np.ndarray, x_full: np.ndarray):
        self.problem = problem
        self.held = np.asarray(held, bool)
        self.free = ~self.held
        self.x_full = np.array(x_full, dtype=float)
        self.n_params = int(self.free.sum())
        self.groups = problem.groups[self.free]

    def __getattr__(self, name):  # data, n_obs, sigma, summary_from_residual, ...
        return getattr(self.problem, name)

    def full(self, x_free: np.ndarray) -> np.ndarray:
        """The whole parameter vector (P,) of free values ``x_free``."""
        x = self.x_full.copy()
        x[self.free] = x_free
        return x

    def linearise(self, p, chunk_mb=None, keep_jacobian=None):
        kw = {} if chunk_mb is None else {"chunk_mb": chunk_mb}
        lin = self.problem.linearise(self.full(p), keep_jacobian=keep_jacobian, **kw)
        f = self.free
        return Linearisation(r=lin.r, N=lin.N[np.ix_(f, f)], g=lin.g[f],
                             J=None if lin.J is None else lin.J[:, f])

    def triangular_factor(self, p, chunk_mb=None):
        kw = {} if chunk_mb is None else {"chunk_mb": chunk_mb}
        R, c = self.problem.triangular_factor(self.full(p), **kw)
        return R[:, self.free], c  # |R x - c| is still the cost (up to a constant)

    def residual(self, p):
        return self.problem.residual(self.full(p))

    def residual_and_jacobian(self, p, exact: bool = True):
        r, J = self.problem.residual_and_jacobian(self.full(p), exact)
        return r, J[:, self.free]

    def errors(self, p):
        return self.problem.errors(self.full(p))

    def summary(self, p):
        return self.problem.summary(self.full(p))


def solve_bounded(problem, solver, x0, lower, **options) -> SolverResult:
    """``solver(problem, x0, **options)`` (a registered method) with the bounds ``lower``
    (P,) by the active-set rule; the result's ``extra["bounds"]`` lists the parameters held
    at their bound (:func:`held_entries`) and the rounds."""
    results: list[SolverResult] = []
    views: list[HeldProblem] = []

    def fit(x_start, held):
        if not held.any():
            res = solver(problem, x_start, **options)
            results.append(res)
            return res.params
        view = HeldProblem(problem, held, x_start)
        res = solver(view, x_start[~held], **options)
        results.append(res)
        views.append(view)
        return view.full(res.params)

    def kkt(x, held):
        lin = problem.linearise(x)
        return profiled(lin.N, lin.g, held)[0]

    x, held, rounds = active_set(fit, x0, lower, kkt)
    entries = []
    if held.any():
        lin = problem.linearise(x)
        entries = held_entries(problem.model.param_names, x, held, profiled(lin.N, lin.g, held)[1])
    last = results[-1]
    message = last.message + (f" ({len(entries)} parameter(s) held at their bound)" if entries else "")
    first = results[0].first_step
    if first is not None and first.size != x.size:
        first = views[0].full(first)  # the first fit held parameters: it was views[0]'s
    return SolverResult(
        params=x, history=tuple(h for r in results for h in r.history), converged=last.converged,
        message=message, n_iter=sum(r.n_iter for r in results),
        elapsed_s=sum(r.elapsed_s for r in results), first_step=first,
        extra={**last.extra, "bounds": {"rounds": rounds, "held": entries}},
    )


def with_bounds(solver, lower):
    """``solver`` (a registered method) honouring the bounds ``lower`` (P,); ``solver``
    itself when no parameter is bounded."""
    lower = np.asarray(lower, dtype=float)
    if not np.isfinite(lower).any():
        return solver

    def solve(problem, x0, **options):
        return solve_bounded(problem, solver, x0, lower, **options)

    return solve


def held_entries(names, x, held, dx) -> list[dict]:
    """One dict per held parameter: ``name``, ``bound`` (its value), ``preferred`` (the
    linearised unconstrained optimum the data would give, parameter units)."""
    return [{"name": names[i], "bound": float(x[i]), "preferred": float(x[i] + dx[i])}
            for i in np.flatnonzero(held)]


@dataclass(frozen=True)
class AtBound:
    """A parameter held at its bound: ``name``, ``unit``, ``bound``; ``preferred`` the value
    the data would give without it; ``upper_95`` the one-sided 95 % upper limit (bound
    + 1.645 sigma, sigma the parameter's standard deviation as if it were free: a
    conservative limit, the true value lies between the bound and it)."""

    name: str
    unit: str
    bound: float
    preferred: float
    upper_95: float

    def words(self) -> str:
        return (f"{self.name} held at {self.bound:g} {self.unit} (bound): the data prefer a lower value "
                f"({self.preferred:.3g}), not physical; one-sided: below {self.upper_95:.3g} at 95 %")

    def to_dict(self) -> dict:
        return {"name": self.name, "unit": self.unit, "bound": self.bound, "preferred": self.preferred,
                "upper_95": self.upper_95}


def at_bound_records(entries: list[dict], names: list[str], units: list[str],
                     std: np.ndarray) -> list[AtBound]:
    """:class:`AtBound` records of :func:`held_entries` with the standard deviations ``std``
    (P,) of the parameters ``names``."""
    out = []
    for e in entries:
        i = names.index(e["name"])
        s = float(std[i]) if np.isfinite(std[i]) else float("nan")
        out.append(AtBound(e["name"], units[i], e["bound"], e["preferred"], e["bound"] + ONE_SIDED_Z95 * s))
    return out
