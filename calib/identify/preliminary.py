"""The robust preliminary fit: which rows are grossly inconsistent with the others?

Least squares cannot be the starting point for finding them. With a model this rich (the
paper's arm: 160 parameters from 60 poses) a few gross rows pull the fit so far that their
error is spread over every row: the robust scale of the residual grows with it and no row
stands out any more (masking and swamping). So the preliminary fit starts from the start
model ``x0`` and never gives a gross row full weight: Cauchy IRLS on the rows' deletion
statistics (:mod:`.rowstats`) with the robust scale re-estimated at every iteration. At
``x0`` the scale is what the uncalibrated model leaves, and a gross row is already far
beyond it; as the fit improves the scale shrinks, and so does the gross rows' weight
(graduated: a row is not judged against a scale it has not yet been fitted to).

It works on linearisations: at each of at most :data:`MAX_LINEARISATIONS` points the model
is linearised once and weights and step are iterated on the linear model until the
weights settle (no model evaluation), then the step is taken (halved while it raises the
weighted cost). Its Cauchy scale is Huber's corner (firmer than the main loss: resisting
the gross rows matters more here than efficiency). When the whole Jacobian would take more
than :data:`MAX_JACOBIAN_MB`, it iterates on the default method's weighted fits instead
(one model evaluation per step; bounded memory).
"""

from __future__ import annotations

import numpy as np

from calib.identify.linalg import RANK_RTOL, decompose
from calib.identify.methods import get_method
from calib.identify.problem import Linearisation
from calib.identify.rowstats import (
    SCALE_FLOOR,
    deletion_statistics,
    loss_weights,
    observed,
    robust_scale,
    row_statistics,
)
from calib.utils.threads import blas_threads_for_size

MAX_LINEARISATIONS = 8
#: weight iterations on the first linearisation (from the start model) and on later ones
MAX_INNER = (10, 5)
#: the weights have settled when none moved by more than this
WEIGHT_TOL = 0.02
#: the iteration ends when a step moves no prediction by this much (noise units): the
#: screen needs no more
MOVE_TOL = 0.1
#: largest whole Jacobian (MB) the linearised iteration keeps in memory
MAX_JACOBIAN_MB = 256.0
#: rounds and iterations per round of the fallback (default method) iteration
FALLBACK_ROUNDS = 12
FALLBACK_MAX_ITER = 3


def _weighted_dec(J, r0, w):
    """Scaled decomposition of the weighted linear problem ``sqrt(w) (J dx ~= r0)``."""
    sw = np.sqrt(w)[:, None, None]
    Jw = (J * sw).reshape(-1, J.shape[-1])
    rw = (r0 * sw[:, :, 0]).ravel()
    return decompose(Linearisation(r=rw, N=Jw.T @ Jw, g=Jw.T @ rw, J=Jw), RANK_RTOL)


def _cauchy_weights(r, J, dec, w, obs, base) -> np.ndarray:
    """Cauchy weights (n,) of rows with residual ``r`` (n, 6) under the fit ``dec``, or
    (``dec`` None) of a residual that is not a fit's: the plain row norms."""
    if dec is None:
        H = np.zeros((r.shape[0], 6, 6))
    else:
        cov = dec.covariance_scaled() / np.outer(dec.D, dec.D)
        H = np.einsum("kap,kbp->kab", J @ cov, J)
    scale = np.maximum(robust_scale(r, H, w, obs), SCALE_FLOOR)
    D, _ = deletion_statistics(r, H, w, np.repeat(scale, 3)[None, :])
    return loss_weights("cauchy", D, obs.sum(axis=1), cauchy_ratio=1.0) * base


def _linear_irls(J, r0, w, obs, base, fitted: bool):
    """Weights and step iterated on the linear model ``r = r0 - J dx`` until the weights
    settle: ``(dx, w, iterations)``. The first weights come from ``r0`` itself: as a fit's
    residual with weights ``w`` when ``fitted``, else (at the start model) as plain row
    norms (a least-squares step would already have been pulled by the gross rows)."""
    dec, dx = (_weighted_dec(J, r0, w) if fitted else None), np.zeros(J.shape[-1])
    k = 0
    for k in range(1, MAX_INNER[fitted] + 1):  # noqa: B007 (kept after the loop)
        r = r0 - np.einsum("kap,p->ka", J, dx)
        w_new = _cauchy_weights(r, J, dec, w, obs, base)
        moved = float(np.max(np.abs(w_new - w)))
        w = w_new
        dec = _weighted_dec(J, r0, w)
        dx = dec.step(0.0)[0]
        if moved < WEIGHT_TOL:
            break
    return dx, w, k


def _accepted_step(problem, x, dx, w, r0) -> np.ndarray:
    """``x + dx``, halved while the weighted cost of the model rises (at most 5 times)."""
    cost0 = float(np.sum(w[:, None] * r0**2))
    for _ in range(5):
        r = problem.whiten(problem.errors(x + dx))[0]
        if np.all(np.isfinite(r)) and float(np.sum(w[:, None] * r**2)) <= cost0:
            return x + dx
        dx = dx / 2.0
    return x


def _linearised(problem, x0, base):
    x, w = np.array(x0, dtype=float), base.copy()
    obs = observed(problem)
    rounds = 0
    for rounds in range(1, MAX_LINEARISATIONS + 1):  # noqa: B007 (kept after the loop)
        blocks = list(problem.blocks(x, chunk_mb=MAX_JACOBIAN_MB))
        r0 = np.concatenate([b[2] for b in blocks])
        J = np.concatenate([b[3] for b in blocks])
        dx, w, _ = _linear_irls(J, r0, w, obs, base, fitted=rounds > 1)
        move = np.sqrt(w) * np.linalg.norm(np.einsum("kap,p->ka", J, dx), axis=1)
        x_new = _accepted_step(problem, x, dx, w, r0)
        done = float(np.max(move, initial=0.0)) < MOVE_TOL or np.array_equal(x_new, x)
        x = x_new
        if done:
            break
    return x, w, rounds


def _fallback(problem, x0, base, table_dof):
    """The same with the default method as inner solver (one evaluation per step)."""
    solve = get_method("default")
    x, w = np.array(x0, dtype=float), base.copy()
    rounds = 0
    for rounds in range(1, FALLBACK_ROUNDS + 1):  # noqa: B007 (kept after the loop)
        st = row_statistics(problem, x, w, table_dof=table_dof)
        w_new = loss_weights("cauchy", st.chi2, st.dof, cauchy_ratio=1.0) * base
        settled = rounds > 1 and float(np.max(np.abs(w_new - w))) < WEIGHT_TOL
        w = w_new
        if settled:
            break
        res = solve(problem.with_row_weights(w), x, max_iter=FALLBACK_MAX_ITER)
        if not np.all(np.isfinite(res.params)):
            break
        x = res.params
    return x, w, rounds


def preliminary_fit(problem, x0, base: np.ndarray, table_dof=None):
    """The robust preliminary fit from ``x0`` with rows of ``base`` weight 0 left out:
    ``(row statistics at its end against the robust scale, rounds)``."""
    mb = 6 * problem.data.n * problem.n_params * 8 / 1e6
    if mb <= MAX_JACOBIAN_MB:
        with blas_threads_for_size(problem.n_obs, problem.n_params):
            x, w, rounds = _linearised(problem, x0, base)
    else:
        x, w, rounds = _fallback(problem, x0, base, table_dof)
    return row_statistics(problem, x, w, table_dof=table_dof), rounds
