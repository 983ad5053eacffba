"""Score (Lagrange-multiplier) tests of candidate columns, absorption, and false-discovery control.

For a candidate with whitened columns ``C`` added to a fitted model with Jacobian ``J`` and
residual ``r``, the score test needs no refit: project both onto the complement of the
model's columns, ``C_perp = C - P_J C`` and ``r_perp``; the reduction of the residual sum of
squares the candidate would give (to first order) is ``SS = r_perp^T P_{C_perp} r_perp``.
With ``q`` separable directions and ``RSS = |r_perp|^2`` on ``dof`` degrees of freedom,
``F = (SS / q) / ((RSS - SS) / (dof - q))`` follows an F(q, dof - q) distribution when the
candidate is absent (whatever the true noise level: it cancels). Absorption is how much
of the candidate the model already mimics: ``1 - |C_perp b|^2 / |C b|^2`` for the fitted
direction ``b``, 1 for a candidate the model fully contains.

Sign-constrained parameters (``Param.lower``, a compliance): when the fitted direction
would put one below its bound, the candidate is fitted with it held there (the active set
of :mod:`calib.identify.bounds` on the projected columns), so a candidate is never credited
with what only a non-physical value explains; ``q`` stays that of the free fit (the test
is then conservative).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import special, stats

from calib.identify.bounds import active_set, profiled
from calib.lab.diagnose.candidates import Candidate
from calib.lab.diagnose.columns import ColumnFactory
from calib.lab.diagnose.linalg import Projector, col_norms

#: a direction of a candidate counts as present when more than this fraction of it (in
#: amplitude) is not mimicked by the model
RANK_TOL = 1e-3


@dataclass(frozen=True)
class Score:
    """Score test of one candidate on the current residual.

    q : separable directions (numerator dof); dof_res : residual dof of the current fit
    ss : whitened residual sum of squares the candidate removes (first order)
    f_stat, log10_p : F statistic and log10 of its p-value
    absorption : fraction of the fitted candidate the model already mimics (0..1)
    absorption_best : the same for the candidate's least-mimicked direction
    column_free : (q_total,) unmimicked fraction of each column alone
    coef : (q_total,) first-order estimate of the candidate's parameters (param units)
    """

    q: int
    dof_res: int
    ss: float
    f_stat: float
    log10_p: float
    absorption: float
    absorption_best: float
    column_free: np.ndarray
    coef: np.ndarray

    @property
    def p_value(self) -> float:
        return float(10.0**self.log10_p)


def score_block(C, C_perp, r_perp, rss, dof_res, extra_dof: int = 0, lower=None) -> Score:
    """Score test of whitened columns ``C`` (m, q) with projections ``C_perp``.

    ``extra_dof`` adds degrees of freedom for shape options that were searched on this
    residual (e.g. an estimated camera axis), keeping the p-value honest. ``lower`` (q,)
    or None: lower bounds of the coefficients (param units, -inf where none; see the
    module docstring).
    """
    D = col_norms(C)
    Cn, Cpn = C / D, C_perp / D
    col_free = np.linalg.norm(Cpn, axis=0) ** 2
    if not np.any(np.linalg.norm(C, axis=0) > 0):
        return _empty(C.shape[1], dof_res)
    U, s, Vt = np.linalg.svd(Cpn, full_matrices=False)
    keep = s > RANK_TOL
    q = int(keep.sum())
    if q == 0:
        return Score(0, dof_res, 0.0, 0.0, 0.0, 1.0, 1.0 - float(s.max(initial=0.0) ** 2), col_free,
                     np.zeros(C.shape[1]))
    b = U[:, keep].T @ r_perp
    ss = float(b @ b)
    beta = Vt[keep].T @ (b / s[keep])  # normalised-column coefficients
    if lower is not None and np.any(beta < np.asarray(lower, float) * D):
        beta = bounded_coefficients(Cpn, r_perp, np.asarray(lower, float) * D, beta)
        left = r_perp - Cpn @ beta
        ss = max(float(r_perp @ r_perp - left @ left), 0.0)
    fitted = Cn @ beta
    full = float(fitted @ fitted)
    absorption = 1.0 - ss / full if full > 0 else 1.0
    q_test = q + extra_dof
    den_dof = max(dof_res - q_test, 1)
    resid = max(rss - ss, 1e-300)
    f = (ss / q_test) / (resid / den_dof)
    log10_p = f_log10_sf(f, q_test, den_dof)
    return Score(q, dof_res, ss, float(f), log10_p, float(np.clip(absorption, 0.0, 1.0)),
                 float(np.clip(1.0 - s[0] ** 2, 0.0, 1.0)), col_free, beta / D)


def bounded_coefficients(A: np.ndarray, r: np.ndarray, lower: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Least squares ``A x ~= r`` (m, q) with ``x >= lower`` (-inf where none) by the active
    set of :mod:`calib.identify.bounds` from the free solution ``start``; free
    coefficients by a truncated solve (singular values below :data:`RANK_TOL`)."""
    def fit(x, held):
        out = np.where(held, x, 0.0)
        free = ~held
        if free.any():
            U, s, Vt = np.linalg.svd(A[:, free], full_matrices=False)
            k = s > RANK_TOL
            out[free] = Vt[k].T @ ((U[:, k].T @ (r - A[:, held] @ x[held])) / s[k])
        return out

    def kkt(x, held):
        return profiled(A.T @ A, A.T @ (r - A @ x), held)[0]

    first = {"done": False}

    def fit_first(x, held):  # the free solution is known: the first round reuses it
        if not first["done"] and not held.any():
            first["done"] = True
            return start
        return fit(x, held)

    return active_set(fit_first, np.zeros(A.shape[1]), lower, kkt)[0]


def coef_lower(effect, robot) -> np.ndarray | None:
    """Lower bounds (q,) of a candidate's coefficients (its parameters start at zero: the
    bounds themselves), or None when it has no bounded parameter."""
    lo = np.array([-np.inf if p.lower is None else float(p.lower) for p in effect.parameters(robot)])
    return lo if np.isfinite(lo).any() else None


def f_log10_sf(f: float, d1: float, d2: float) -> float:
    """log10 of the F(d1, d2) survival function, finite far into the tail (where SciPy
    underflows, the leading term of the incomplete-beta expansion is used)."""
    v = float(stats.f.logsf(f, d1, d2))
    if not np.isfinite(v) or v < -600:
        a, b = d2 / 2.0, d1 / 2.0
        x = d2 / (d2 + d1 * f)
        v = a * np.log(x) + b * np.log1p(-x) - np.log(a) - special.betaln(a, b)
    return float(v / np.log(10.0))


def _empty(q, dof_res) -> Score:
    return Score(0, dof_res, 0.0, 0.0, 0.0, 1.0, 1.0, np.zeros(q), np.zeros(q))


def benjamini_hochberg(log10_p: np.ndarray) -> np.ndarray:
    """Benjamini-Hochberg adjusted p-values (q-values), from log10 p-values (any order)."""
    lp = np.asarray(log10_p, dtype=float)
    m = lp.size
    if m == 0:
        return lp
    order = np.argsort(lp)
    ranked = lp[order] + np.log10(m) - np.log10(np.arange(1, m + 1))
    ranked = np.minimum.accumulate(ranked[::-1])[::-1]
    out = np.empty(m)
    out[order] = np.minimum(ranked, 0.0)
    return 10.0**out


class Scorer:
    """Score tests of any number of candidates against one fit ``f``
    (:class:`~calib.lab.diagnose.linalg.Fit`):
    the projector off the model's columns, the projected residual and its degrees of freedom,
    and the candidates' whitened columns (:class:`~calib.lab.diagnose.columns.ColumnFactory`)."""

    def __init__(self, f):
        self.fit = f
        self.proj = Projector(f.J)
        self.r_perp = self.proj.perp(f.r)
        self.rss = float(self.r_perp @ self.r_perp)
        self.dof = f.m - self.proj.rank
        self.factory = ColumnFactory(f.model, f.p, f.data, f.err, f.sigma)

    def columns(self, cands: list[Candidate]):
        return self.factory.whitened([c.effect for c in cands])

    def score(self, cands: list[Candidate], chunk: int = 1500) -> list[tuple[Score, np.ndarray]]:
        """Scores and whitened columns of candidates (columns kept for the best ones)."""
        out = []
        i = 0
        while i < len(cands):
            # chunks of about ``chunk`` columns keep memory bounded
            j, ncol = i, 0
            while j < len(cands) and (ncol == 0 or ncol < chunk):
                ncol += max(len(cands[j].effect.parameters(self.fit.model.robot)), 1)
                j += 1
            A, slices = self.columns(cands[i:j])
            Ap = self.proj.perp(A)
            robot = self.fit.model.robot
            for c, s in zip(cands[i:j], slices):
                sc = score_block(A[:, s], Ap[:, s], self.r_perp, self.rss, self.dof, c.extra_dof,
                                 coef_lower(c.effect, robot))
                out.append((sc, A[:, s].copy()))  # a copy: the chunk itself is freed
            i = j
        return out

    def score_one(self, c: Candidate) -> Score:
        return self.score([c])[0][0]
