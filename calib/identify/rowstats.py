"""Is a measurement row consistent with the model fitted to the other rows? Per-row
statistics of a (weighted) fit, for the robust identification.

A measurement row ``i`` is one block of the whitened residual: a pose (6 components), or
a point (3; the components a row does not measure, ``problem.observed``, are zero). With
row weights ``w`` and the weighted normal matrix ``N = sum_j w_j J_j^T J_j``, the row's
leverage block is ``H_i = J_i N^+ J_i^T`` (6, 6). The fit *without* row ``i`` predicts it
with the deletion residual ``e_(i) = (I - w_i H_i)^-1 r_i``, whose covariance, were the row
as good as the others, is ``s^2 (I + P_i)`` with ``P_i = H_i (I - w_i H_i)^-1`` (the
prediction variance of the fit without it). The statistic

    D_i = e_(i)^T (I + P_i)^-1 e_(i) / s^2        (chi-square with d_i dof)

is the squared length of what the other rows cannot explain, in noise units. Being a
leave-one-out quantity, a gross row cannot hide by pulling the fit towards itself, however
large its leverage. ``z_i`` is the one-sided normal deviate as unlikely as ``D_i`` (from
the chi-square survival function, or from ``F(d_i, nu_i)`` when the row's sigma comes from
the table with ``nu_i`` degrees of freedom, ``sigma_dof``): a threshold in "sigma" means
the same for poses, points and estimated sigmas.

The scale ``s`` (one for the position components, one for the rotations; in units of the
problem's sigma) is robust: the median over rows of the leverage-corrected variance
``|r_i,g|^2 / tr_g(I - w_i H_i)`` divided by the median of ``chi2_3 / 3``. When the sigmas
are independent (table columns or given), ``s = max(1, robust)``: the stated noise, but
never below what the bulk of the rows shows, since a model that misses an effect leaves
its misfit in every row, and that is not an outlier. Otherwise ``s`` is the robust value
(floored at :data:`SCALE_FLOOR`, so that noise-free data stay noise-free).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import special, stats

from calib.identify.linalg import RANK_RTOL, decompose
from calib.identify.problem import CHUNK_MB, Linearisation
from calib.utils.threads import blas_threads_for_size

#: the components of the two groups of a row: positions (mm), rotations (rad)
GROUPS = (slice(0, 3), slice(3, 6))
#: smallest scale, in units of the problem's sigma
SCALE_FLOOR = 1e-3
#: a row whose ``1 - w lambda`` is below this alone determines a direction: not testable
UNTESTABLE = 1e-8
#: Huber's corner: the chi-square quantile of a row's dof (1 % of good rows reach it)
HUBER_QUANTILE = 0.99
#: Cauchy's scale over Huber's corner (2.385 / 1.345: the 95 % efficiency constants of a
#: single normal residual)
CAUCHY_RATIO = 2.385 / 1.345
LOSSES = ("linear", "huber", "cauchy")


@dataclass(frozen=True)
class RowStats:
    """Per-row statistics of a fit at ``p`` with row weights.

    chi2 : (n,) deletion statistic ``D_i`` in noise units (NaN: not testable)
    dof : (n,) measured components of each row
    z : (n,) normal-equivalent score of ``D_i`` (sigma); NaN where not testable
    scale : (2,) noise scale of positions and rotations in units of the problem's sigma
    err : (n, 6) pose errors at ``p`` (mm, rad); deletion_err : (n, 6) ``e_(i)`` (mm, rad)
    weights : (n,) the row weights of the fit
    """

    chi2: np.ndarray
    dof: np.ndarray
    z: np.ndarray
    scale: np.ndarray
    err: np.ndarray
    deletion_err: np.ndarray
    weights: np.ndarray


def observed(problem) -> np.ndarray:
    """(n, 6) bool: the components each row measures (a point row: no rotation)."""
    return np.asarray(problem.observed, bool)


def _row_blocks(problem, p):
    """A function returning fresh ``problem.blocks(p)``: cached when the whole Jacobian is
    small, recomputed (bounded memory) otherwise."""
    mb = 6 * problem.data.n * problem.n_params * 8 / 1e6
    if mb <= 4 * CHUNK_MB:
        cached = list(problem.blocks(p, chunk_mb=max(mb, 1.0) * 2))
        return lambda: cached
    return lambda: problem.blocks(p)


def parameter_cov(problem, p, weights, blocks) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(N^+ (P, P), r (n, 6), err (n, 6))`` of the weighted fit at ``p``: the
    pseudo-inverse of the weighted normal matrix (truncated like the identification)."""
    P = problem.n_params
    N, g = np.zeros((P, P)), np.zeros(P)
    r_all, err_all, J_parts = np.zeros((problem.data.n, 6)), np.zeros((problem.data.n, 6)), []
    for idx, err, r, J in blocks():
        sw = np.sqrt(weights[idx])
        Jw = (J * sw[:, None, None]).reshape(-1, P)
        rw = (r * sw[:, None]).ravel()
        N += Jw.T @ Jw
        g += Jw.T @ rw
        r_all[idx], err_all[idx] = r, err
        J_parts.append(Jw)
    whole = np.vstack(J_parts) if len(J_parts) == 1 else None
    rw_all = (r_all * np.sqrt(weights)[:, None]).ravel()
    lin = Linearisation(r=rw_all, N=N, g=g, J=whole)
    dec = decompose(lin, RANK_RTOL, problem=problem.with_row_weights(weights), p=p)
    return dec.covariance_scaled() / np.outer(dec.D, dec.D), r_all, err_all


def leverage_blocks(cov: np.ndarray, blocks) -> np.ndarray:
    """(n, 6, 6) ``H_i = J_i cov J_i^T`` of every row."""
    out = []
    for _, _, _, J in blocks():
        out.append(np.einsum("kap,kbp->kab", J @ cov, J))
    return np.concatenate(out, axis=0)


def robust_scale(r, H, weights, obs) -> np.ndarray:
    """(2,) robust noise scale of positions and rotations (units of the problem's sigma)
    from the leverage-corrected per-row variances (module docstring); 1 for a group no
    row measures."""
    diag = np.einsum("kaa->ka", H)
    w = weights[:, None]
    free = np.where(w > 0, 1.0 - w * diag, 1.0 + diag) * obs
    out = np.ones(2)
    for gi, g in enumerate(GROUPS):
        d = obs[:, g].sum(axis=1)
        tr = free[:, g].sum(axis=1)
        ok = (d > 0) & (tr > 0.05 * np.maximum(d, 1))
        if not ok.any():
            continue
        v = np.sum(r[ok, g] ** 2, axis=1) / tr[ok]
        median_chi2 = stats.chi2.median(d[ok]) / d[ok]
        out[gi] = float(np.sqrt(np.median(v / median_chi2)))
    return out


def deletion_statistics(r, H, weights, comp_scale) -> tuple[np.ndarray, np.ndarray]:
    """``(D (n,), e_(i) (n, 6))``: the deletion statistic with per-component noise scale
    ``comp_scale`` (n, 6), and the deletion residual (whitened, problem units)."""
    lam, V = np.linalg.eigh(H)
    lam = np.clip(lam, 0.0, None)
    a = 1.0 - weights[:, None] * lam
    testable = np.all(a > UNTESTABLE, axis=1)
    a = np.where(a > UNTESTABLE, a, 1.0)
    y = np.einsum("kab,ka->kb", V, r) / a
    e = np.einsum("kab,kb->ka", V, y)
    u = np.einsum("kab,ka->kb", V, e / comp_scale)
    D = np.sum(u**2 * a / (a + lam), axis=1)
    return np.where(testable, D, np.nan), e


def z_scores(chi2, dof, table_dof=None) -> np.ndarray:
    """One-sided normal deviates as unlikely as ``chi2`` (n,) with ``dof`` (n,) (from
    ``F(dof, table_dof)`` where the row's sigma has ``table_dof`` degrees of freedom)."""
    chi2 = np.asarray(chi2, float)
    d = np.maximum(np.asarray(dof, float), 1.0)
    x = np.where(np.isfinite(chi2), chi2, 0.0)
    if table_dof is None:
        logp = np.asarray(stats.chi2.logsf(x, d), float)
        # far in the tail scipy underflows to -inf: the leading term of the upper
        # incomplete gamma function, (x/2)^(d/2-1) exp(-x/2) / Gamma(d/2)
        far = ~np.isfinite(logp)
        logp = np.where(far, (d / 2 - 1) * np.log(np.maximum(x, 1e-300) / 2) - x / 2
                        - special.gammaln(d / 2), logp)
    else:
        logp = stats.f.logsf(x / d, d, np.asarray(table_dof, float))
    z = np.maximum(-special.ndtri_exp(np.minimum(logp, 0.0)), 0.0)
    z = np.where(np.asarray(dof) > 0, z, 0.0)
    return np.where(np.isfinite(chi2), z, np.nan)


def threshold_chi2(z_sigma: float, dof) -> np.ndarray:
    """The chi-square value (per row dof) with the tail probability of ``z_sigma``."""
    return stats.chi2.isf(special.ndtr(-z_sigma), np.maximum(np.asarray(dof, float), 1.0))


def loss_weights(loss: str, chi2, dof, cauchy_ratio: float = CAUCHY_RATIO) -> np.ndarray:
    """IRLS weights (n,) of the rows: ``psi(t) / t`` of the loss at ``t = sqrt(D_i)``, with
    Huber's corner ``c`` at the :data:`HUBER_QUANTILE` chi-square quantile of the row's dof
    and Cauchy's scale ``cauchy_ratio * c``; 1 where not testable."""
    t2 = np.where(np.isfinite(chi2), chi2, 0.0)
    if loss == "linear":
        return np.ones_like(t2)
    c2 = stats.chi2.ppf(HUBER_QUANTILE, np.maximum(np.asarray(dof, float), 1.0))
    if loss == "huber":
        return np.minimum(1.0, np.sqrt(c2 / np.maximum(t2, 1e-300)))
    if loss == "cauchy":
        return 1.0 / (1.0 + t2 / (cauchy_ratio**2 * c2))
    raise ValueError(f"unknown loss {loss!r} (available: {', '.join(LOSSES)})")


def row_statistics(problem, p, weights, *, known=(False, False), table_dof=None,
                   scale=None) -> RowStats:
    """:class:`RowStats` of the fit at ``p`` with row ``weights`` (n,).

    known : (positions, rotations) whether the problem's sigmas are independent (then the
        scale is ``max(1, robust)``, else the robust value); ignored when ``scale`` (2,)
        is given. table_dof : (n,) dof of the table's sigmas (F instead of chi-square).
    """
    weights = np.asarray(weights, float)
    blocks = _row_blocks(problem, p)
    with blas_threads_for_size(problem.n_obs, problem.n_params):
        cov, r, err = parameter_cov(problem, p, weights, blocks)
        H = leverage_blocks(cov, blocks)
    obs = observed(problem)
    if scale is None:
        rob = robust_scale(r, H, weights, obs)
        scale = np.array([max(1.0, s) if k else max(s, SCALE_FLOOR) for s, k in zip(rob, known)])
    comp = np.repeat(np.asarray(scale, float), 3)[None, :]
    D, e = deletion_statistics(r, H, weights, comp)
    dof = obs.sum(axis=1)
    z = z_scores(D, dof, table_dof)
    return RowStats(chi2=D, dof=dof, z=z, scale=np.asarray(scale, float), err=err,
                    deletion_err=e * problem.sigma, weights=weights)
