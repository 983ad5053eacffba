"""Held-out evaluation: grouped folds and exact linear cross-validation at the current fit.

Every fold is refitted from the full-data fit by one Gauss-Newton step on its training
rows (a warm start: the fold's estimate differs from the full-data one by the noise only,
so the step is exact to second order), done for all folds at once by downdating the
column-scaled Gram matrix. Held-out errors are the position errors (mm) of the rows left
out. The same algebra gives the noise floor: the held-out RMS a model with nothing missing
would show, measurement noise plus the fold estimates' own uncertainty.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.lab.diagnose.linalg import cholesky_solver, col_norms
from calib.lab.diagnose.noise import noise_rows, row_sigma_pos


def make_folds(data, n_folds: int = 5, kind: str = "configuration", seed: int = 0) -> list[np.ndarray]:
    """Row indices of the held-out part of each fold.

    ``kind="configuration"``: rows with the same joint angles (one configuration measured
    at several loads or times) stay together, groups are dealt to folds at random
    (seeded). ``kind="time"``: contiguous blocks of the session (``time_s``, else ``seq``),
    so that a drift must be extrapolated, not interpolated.
    """
    n = data.n
    n_folds = int(max(2, min(n_folds, n)))
    if kind == "time":
        t = data.time_s if data.time_s is not None else data.seq
        order = np.argsort(np.asarray(t, dtype=float), kind="stable")
        return [np.sort(b) for b in np.array_split(order, n_folds)]
    if kind != "configuration":
        raise ValueError(f"unknown fold kind {kind!r}")
    keys = np.round(data.q_rad, 9)
    _, group = np.unique(keys, axis=0, return_inverse=True)
    group = np.asarray(group).reshape(-1)
    rng = np.random.default_rng(seed)
    perm = rng.permutation(group.max() + 1)
    fold_of_group = np.empty_like(perm)
    fold_of_group[perm] = np.arange(perm.size) % n_folds
    fold = fold_of_group[group]
    return [np.flatnonzero(fold == f) for f in range(n_folds)]


@dataclass(frozen=True)
class HeldOut:
    """Held-out position errors and the matching noise floor.

    errors_mm : (n,) held-out position error of every row (mm)
    rms_mm : RMS of errors_mm
    floor_mm : expected held-out RMS if only measurement noise were left (sigmas as given),
        over the rows whose sigma counts as noise (a sigma far above the median is a bound:
        :func:`calib.lab.diagnose.noise.noise_rows`)
    floor_noise_mm : its measurement part alone (sqrt of the mean sum of position variances)
    chi2_rows : (n,) held-out squared error of every row over all six components, in noise
        units (orientation counts too: an effect of the last joints may show only there)
    """

    errors_mm: np.ndarray
    rms_mm: float
    floor_mm: float
    floor_noise_mm: float
    chi2_rows: np.ndarray


def _rows(idx: np.ndarray) -> np.ndarray:
    return (6 * idx[:, None] + np.arange(6)[None, :]).ravel()


def linear_cv(J: np.ndarray, r: np.ndarray, sigma: np.ndarray, folds, C: np.ndarray | None = None) -> HeldOut:
    """Held-out errors of the model with whitened Jacobian ``J`` (m, P) at residual ``r``,
    optionally extended by candidate columns ``C`` (m, q) at zero; ``sigma`` (n, 6)."""
    A = J if C is None or C.shape[1] == 0 else np.hstack([J, C])
    D = col_norms(A)
    As = A / D
    G = As.T @ As
    g = As.T @ r
    n = sigma.shape[0]
    err_pos = np.zeros((n, 3))
    chi2 = np.zeros(n)
    lev_var = np.zeros(n)
    for idx in folds:
        rows = _rows(idx)
        At, rt = As[rows], r[rows]
        solve = cholesky_solver(G - At.T @ At)
        delta = solve(g - At.T @ rt)
        e = (rt - At @ delta).reshape(idx.size, 6)
        err_pos[idx] = e[:, :3] * sigma[idx, :3]
        chi2[idx] = np.sum(e**2, axis=1)
        # predicted-error variance of the held-out positions from the fold's estimate
        H = np.einsum("ij,ji->i", At, solve(At.T)).reshape(idx.size, 6)
        lev_var[idx] = np.sum(H[:, :3] * sigma[idx, :3] ** 2, axis=1)
    errs = np.linalg.norm(err_pos, axis=1)
    noise_var = np.sum(sigma[:, :3] ** 2, axis=1)
    keep = noise_rows(row_sigma_pos(sigma))  # a row whose sigma is a bound is no noise (noise.py)
    floor, noise = np.sqrt(np.mean((noise_var + lev_var)[keep])), np.sqrt(np.mean(noise_var[keep]))
    return HeldOut(errs, float(np.sqrt(np.mean(errs**2))), float(floor), float(noise), chi2)


def paired_improvement(before: np.ndarray, after: np.ndarray) -> float:
    """z-score of the mean drop of per-row held-out squared errors (positive = better)."""
    d = before - after
    s = d.std(ddof=1) / np.sqrt(d.size) if d.size > 1 else 0.0
    return float(d.mean() / s) if s > 0 else (np.inf if d.mean() > 0 else 0.0)
