"""The whitened least-squares problem at the current fit, its projector, and a warm-started fit.

Everything in the model lab is linear algebra on the whitened Jacobian of the current fit:
``r`` (m,) are the pose errors divided by their 1-sigma, ``J`` (m, P) the derivative of the
model's prediction (sign as in ``calib.identify.Problem``: a step ``dp`` with ``J dp ~= r``
reduces the error), ``m = 6 n``. Columns are scaled to unit norm before any factorisation
so that millimetre and radian parameters weigh alike.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from calib.identify.bounds import active_set, profiled

#: eigenvalues of the column-scaled Gram matrix below this fraction of the largest count
#: as zero (singular values below ~1e-6 of the largest)
GRAM_RTOL = 1e-12


def whitened(model, p, data, sigma):
    """Pose errors (n, 6), whitened residual r (m,) and Jacobian J (m, P) at ``p``."""
    err, dE = model.residuals_and_jacobian(p, data)
    r = (err / sigma).ravel()
    J = (-dE / sigma[:, :, None]).reshape(6 * data.n, -1)
    return err, r, J


def col_norms(A: np.ndarray) -> np.ndarray:
    s = np.linalg.norm(A, axis=0)
    return np.where(s > 0, s, 1.0)


class Projector:
    """Orthonormal basis ``Q`` (m, rank) of the column space of ``J`` and projections.

    ``perp(A) = A - Q (Q^T A)`` removes what the model's columns can already mimic.
    """

    def __init__(self, J: np.ndarray):
        D = col_norms(J)
        Js = J / D
        w, V = np.linalg.eigh(Js.T @ Js)
        keep = w > GRAM_RTOL * max(w[-1], 1e-300)
        self.rank = int(keep.sum())
        self.Q = Js @ (V[:, keep] / np.sqrt(w[keep]))
        # one re-orthogonalisation keeps Q orthonormal to rounding for ill-conditioned J
        self.Q, _ = np.linalg.qr(self.Q)

    def perp(self, A: np.ndarray) -> np.ndarray:
        return A - self.Q @ (self.Q.T @ A)

    def leverage(self) -> np.ndarray:
        """Hat-matrix diagonal (m,)."""
        return np.einsum("ij,ij->i", self.Q, self.Q)

    def extended(self, C: np.ndarray) -> Projector:
        """Projector of ``[J, C]`` from this one (C's new directions appended)."""
        out = Projector.__new__(Projector)
        Cp = self.perp(C)
        D = col_norms(C)
        U, s, _ = np.linalg.svd(Cp / D, full_matrices=False)
        keep = s > 1e-6
        out.Q = np.hstack([self.Q, U[:, keep]])
        out.rank = self.rank + int(keep.sum())
        return out


@dataclass
class Fit:
    """A fit of ``model`` on ``data``: parameters, errors, whitened r and J, and sigmas."""

    model: object
    data: object
    p: np.ndarray
    sigma: np.ndarray
    err: np.ndarray
    r: np.ndarray
    J: np.ndarray
    n_iter: int
    #: (P,) bool: parameters held at their physical lower bound (None: no bounded parameter)
    held: np.ndarray | None = None

    @property
    def m(self) -> int:
        return self.r.size


def _solve_scaled(J, r, lam=0.0):
    D = col_norms(J)
    Js = J / D
    G = Js.T @ Js
    g = Js.T @ r
    w, V = np.linalg.eigh(G)
    keep = w > GRAM_RTOL * max(w[-1], 1e-300)
    f = np.zeros_like(w)
    f[keep] = 1.0 / (w[keep] + lam)
    return (V @ (f * (V.T @ g))) / D, w[-1]


def fit(model, data, p0, sigma, max_iter: int = 12, xtol: float = 1e-10) -> Fit:
    """Warm-started Gauss-Newton with Levenberg-Marquardt safeguarding (column-scaled,
    truncated) from ``p0``; returns the :class:`Fit` at the solution. Parameters with a
    physical lower bound (``Param.lower``, a compliance) are held at it when the data would
    put them below (the active set of :mod:`calib.identify.bounds`); ``Fit.held`` names
    them."""
    lower = model.lower_bounds()
    if not np.isfinite(lower).any():
        return _fit_held(model, data, p0, sigma, max_iter, xtol, None)
    last: list[Fit] = []

    def run(x, held):
        last.append(_fit_held(model, data, x, sigma, max_iter, xtol, held if held.any() else None))
        return last[-1].p

    def kkt(x, held):
        f = last[-1]
        return profiled(f.J.T @ f.J, f.J.T @ f.r, held)[0]

    p, held, _ = active_set(run, p0, lower, kkt)
    f = last[-1]
    if not np.array_equal(p, f.p):  # rounding put one a hair below its bound: re-evaluate there
        err, r, J = whitened(model, p, data, sigma)
        f = Fit(model, data, p, sigma, err, r, J, f.n_iter)
    f.held = held
    return f


def _fit_held(model, data, p0, sigma, max_iter, xtol, held) -> Fit:
    """:func:`fit` with the parameters ``held`` (P,) bool (or None) kept at their start."""
    p = np.array(p0, dtype=float)
    err, r, J = whitened(model, p, data, sigma)
    free = slice(None) if held is None else ~held

    def step(J, r, lam=0.0):
        if held is None:
            return _solve_scaled(J, r, lam)
        dp = np.zeros(p.size)
        dp[free], wmax = _solve_scaled(J[:, free], r, lam)
        return dp, wmax

    cost = float(r @ r)
    lam = 0.0
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007
        dp, wmax = step(J, r, lam)
        p_new = p + dp
        err_n, r_n, J_n = whitened(model, p_new, data, sigma)
        cost_n = float(r_n @ r_n)
        tries = 0
        while not (np.isfinite(cost_n) and cost_n <= cost * (1 + 1e-12)) and tries < 8:
            lam = max(10 * lam, 1e-6 * wmax)
            dp, _ = step(J, r, lam)
            p_new = p + dp
            err_n, r_n, J_n = whitened(model, p_new, data, sigma)
            cost_n = float(r_n @ r_n)
            tries += 1
        if not (np.isfinite(cost_n) and cost_n <= cost * (1 + 1e-12)):
            break
        rel = np.linalg.norm(dp * col_norms(J)) / max(np.sqrt(cost), 1e-300)
        p, err, r, J, cost = p_new, err_n, r_n, J_n, cost_n
        lam = lam / 10 if lam > 1e-9 * wmax else 0.0
        if rel < xtol or cost_n <= 1e-24 * r.size:
            break
    return Fit(model, data, p, sigma, err, r, J, it)


def standard_errors(J: np.ndarray, idx) -> np.ndarray:
    """Standard errors of the parameters ``idx`` of a fit with whitened Jacobian ``J``
    (m, P): square roots of the diagonal of ``(J^T J)^-1`` (pseudo-inverse over the
    directions the data determine), in parameter units."""
    D = col_norms(J)
    w, V = np.linalg.eigh((J / D).T @ (J / D))
    keep = w > GRAM_RTOL * max(w[-1], 1e-300)
    Vi = V[np.asarray(idx, dtype=int)][:, keep]
    return np.sqrt(np.sum(Vi**2 / w[keep], axis=1)) / D[np.asarray(idx, dtype=int)]


def cholesky_solver(G: np.ndarray):
    """Solver for ``G x = b`` (column-scaled Gram matrix), robust to near-singularity by a
    tiny ridge (relative 1e-11), which acts like the truncation of the fit."""
    ridge = 1e-11 * max(float(np.trace(G)) / G.shape[0], 1e-300)
    c = sla.cho_factor(G + ridge * np.eye(G.shape[0]), check_finite=False)
    return lambda b: sla.cho_solve(c, b, check_finite=False)
