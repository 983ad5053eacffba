"""Is a row a gross error, or part of a smooth misfit the model does not have?

A model that misses an effect (a harmonic, a coupling, ...) leaves a residual that varies
smoothly over the configuration space; the rows where it is largest disagree with the
model, but they agree with their neighbours. A gross error (a flipped marker, a row 20 mm
off) disagrees with both. So a row is tested against the model *plus a smooth misfit*:

- ``y_i`` (n, 6): the row's deletion residual (:mod:`.rowstats`, whitened: noise units),
  what the model fitted to the other rows cannot explain of it;
- a Gaussian process over the joint angles (standardised per joint; RBF kernel; rows of
  different tool points are independent) predicts ``y_i`` from the *other* rows (leave one
  out, closed form: ``y_i - mu_-i = [A^-1 y]_i / [A^-1]_ii``, predictive variance
  ``tau^2 / [A^-1]_ii`` with ``A = K + lambda I``); rows outside the training set are
  predicted from it, with the out-of-sample variance;
- the length scale and ``lambda`` (noise over signal variance) are the grid values with
  the least robust (median) leave-one-out error; the grid includes "no misfit" (a long
  length scale and a large ``lambda``: the prediction is 0, the test the model-only one);
- the signal scale ``tau^2`` (per group: positions, rotations) is the spread of the
  standardised leave-one-out errors (the misfit's own scale): their mean square over the
  rows within :data:`SCALE_GAP` times it, iterated upwards from the median (the misfit's
  own tails, which a median would cut off, count; rows that far beyond the rest, the gross
  ones, do not); where the sigmas are
  independent noise, the noise part ``tau^2 lambda`` is never below it (1 in noise units);
- ``D_i = sum_g |y_i,g - mu_-i,g|^2 / var_i,g`` and its normal deviate ``z_i``. The
  misfit's own errors are not normal: where the model misses an effect, the smoother's
  leave-one-out errors have heavy tails (rows 3 to 6 times the misfit's per-component
  scale, where a normal tail ends near 2), while a gross error is 50 to 5000 times it.
  So ``D_i / d_i`` is taken as ``F(d_i, TAIL_DOF)`` (a multivariate Student-t row error
  with :data:`TAIL_DOF` degrees of freedom), not ``chi2(d_i) / d_i``: at the default
  5 sigma a row must be about 14 times the misfit's scale (RMS per component) to be a
  gross error. ``z_normal`` keeps the chi-square deviate (for rows an upstream check
  flagged, whose flag is evidence of its own).

Gross rows must not teach the smoother: three passes, each training it on the rows the
previous one did not find beyond the threshold (a fixed number of passes: deterministic).
Above :data:`MAX_ROWS` rows the test is not made (``None``): the model-only test decides.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from calib.identify.rowstats import GROUPS, z_scores

#: length scales squared, as fractions of the median squared distance between rows
LENGTH2_GRID = (0.03, 0.1, 0.3, 1.0, 3.0)
#: noise over signal variance
RIDGE_GRID = (1e-3, 1e-2, 0.1, 1.0, 10.0)
#: passes of the robust training (module docstring)
PASSES = 3
#: iterations of the trimmed scale (``_trimmed_scale2``), at most
SCALE_ITERATIONS = 20
#: a row counts in the misfit's scale unless its error is this many times the scale (RMS)
SCALE_GAP = 10.0
#: degrees of freedom of the misfit's heavy tail (module docstring): at 5 sigma the threshold is
#: 14.7 (3 dof) / 13.2 (6 dof) times the misfit's scale per component; measured, the misfit's
#: own rows reach 5.8 and a row 20 mm off on a 1 mm misfit is 29 or more (docs/identification.md)
TAIL_DOF = 7
#: the test is made up to this many rows (eigen-decompositions of n x n kernels)
MAX_ROWS = 1500


@dataclass(frozen=True)
class MisfitStats:
    """The misfit-aware test of every row.

    chi2 : (n,) ``D_i`` (NaN: not testable); z : (n,) its normal deviate (sigma) with the
    heavy tail (``F(d_i, TAIL_DOF)``); z_normal : (n,) the chi-square one
    tau : (2,) the misfit's signal scale (positions, rotations; noise units)
    length2, ridge : the chosen length scale squared (standardised joint units) and lambda
    trained : (n,) bool rows the last pass trained on
    """

    chi2: np.ndarray
    z: np.ndarray
    z_normal: np.ndarray
    tau: np.ndarray
    length2: float
    ridge: float
    trained: np.ndarray

    def summary(self) -> dict:
        return {"length2": self.length2, "ridge": self.ridge, "tau_pos": float(self.tau[0]),
                "tau_rot": float(self.tau[1]), "n_trained": int(self.trained.sum())}


def _features(data) -> tuple[np.ndarray, np.ndarray]:
    """(n, k) standardised joint angles and (n,) tool-point group labels."""
    q = np.asarray(data.q_rad, float)
    sd = q.std(axis=0)
    moving = sd > 1e-9
    X = (q[:, moving] - q[:, moving].mean(axis=0)) / sd[moving]
    point = data.point if data.point is not None else ("",) * len(q)
    _, label = np.unique(np.asarray(point, dtype=str), return_inverse=True)
    return X, label


def _kernel(X, label, length2):
    d2 = np.sum((X[:, None, :] - X[None, :, :]) ** 2, axis=-1)
    return np.exp(-0.5 * d2 / length2) * (label[:, None] == label[None, :])


def _loo(eig, y, ridge):
    """Leave-one-out errors (t, d) and ``[A^-1]_ii`` (t,) of the training rows."""
    s, U = eig
    inv = 1.0 / (s + ridge)
    alpha = U @ ((U.T @ y) * inv[:, None])
    diag = (U**2) @ inv
    return alpha / diag[:, None], diag


def _select(K, train, y, obs):
    """(length index, ridge) with the least robust leave-one-out error."""
    best, arg = np.inf, (0, RIDGE_GRID[-1])
    for li, Kl in enumerate(K):
        eig = np.linalg.eigh(Kl[np.ix_(train, train)])
        for ridge in RIDGE_GRID:
            e, _ = _loo(eig, y[train], ridge)
            crit = 0.0
            for g in GROUPS:
                m = obs[train][:, g].all(axis=1)
                if m.any():
                    ref = np.median(np.sum(y[train][m][:, g] ** 2, axis=1))
                    crit += np.median(np.sum(e[m, g] ** 2, axis=1)) / max(ref, 1e-300)
            if crit < best - 1e-12:
                best, arg = crit, (li, ridge)
    return arg


def _trimmed_scale2(u, d) -> float:
    """The misfit's variance (per component) from the squared standardised errors ``u``
    (m,) of rows with ``d`` (m,) components: the mean over the rows whose error is within
    :data:`SCALE_GAP` times the scale (RMS), iterated upwards from the median estimate. A
    continuous tail (the misfit's own, which a median would cut off) is climbed; a row
    that far beyond the rest (a gross error) does not count."""
    s2 = max(float(np.median(u / d) / np.median(stats.chi2.median(d) / d)), 1e-300)
    for _ in range(SCALE_ITERATIONS):
        inside = u / d <= SCALE_GAP**2 * s2
        new = max(float(np.sum(u[inside]) / np.sum(d[inside])), 1e-300)
        if abs(new - s2) <= 1e-6 * s2:
            break
        s2 = new
    return s2


def _pass(Kl, ridge, train, counted, y, obs, known):
    """(n,) D_i, (2,) tau of one pass trained on ``train``, the scale from the rows
    ``counted`` (every testable row but the rotation-screened ones)."""
    eig = np.linalg.eigh(Kl[np.ix_(train, train)])
    e_t, diag_t = _loo(eig, y[train], ridge)
    n = y.shape[0]
    err, var1 = np.zeros_like(y), np.ones(n)  # var1: predictive variance over tau^2
    err[train], var1[train] = e_t, 1.0 / diag_t
    rest = ~train
    if rest.any():
        s, U = eig
        B = Kl[np.ix_(rest, train)] @ U
        inv = 1.0 / (s + ridge)
        err[rest] = y[rest] - B @ ((U.T @ y[train]) * inv[:, None])
        var1[rest] = 1.0 + ridge - np.sum(B**2 * inv, axis=1)
    D, tau = np.zeros(n), np.ones(2)
    for gi, g in enumerate(GROUPS):
        m = obs[:, g]
        d = m.sum(axis=1)
        u = np.sum((err[:, g] * m) ** 2, axis=1) / var1
        fit = counted & (d > 0)
        if fit.any():
            t2 = _trimmed_scale2(u[fit], d[fit])
            tau2 = max(t2, 1.0 / ridge) if known[gi] else max(t2, 1e-12)
            tau[gi] = np.sqrt(tau2)
        D += u / tau[gi] ** 2
    return D, tau


def misfit_statistics(problem, deletion_err, testable, locked, threshold_sigma, known=(False, False)):
    """:class:`MisfitStats` of the rows (module docstring), or None above MAX_ROWS rows.

    deletion_err : (n, 6) the model's deletion residuals (mm, rad); testable : (n,) bool
    locked : (n,) bool rows never trained on (rotation-screened); threshold_sigma : the
    outlier threshold (normal deviate); known : (positions, rotations) sigmas independent
    """
    n = problem.data.n
    if n > MAX_ROWS:
        return None
    obs = np.asarray(problem.observed, bool)
    y = np.where(obs & testable[:, None], np.nan_to_num(deletion_err) / problem.sigma, 0.0)
    X, label = _features(problem.data)
    d2 = np.sum((X[:, None, :] - X[None, :, :]) ** 2, axis=-1)
    scale = float(np.median(d2[np.triu_indices(n, 1)])) if n > 1 else 1.0
    scale = scale if scale > 0 else 1.0
    Ks = [_kernel(X, label, f * scale) for f in LENGTH2_GRID]
    dof = (obs & testable[:, None]).sum(axis=1)
    train = testable & ~locked
    if train.sum() < 3:
        return None
    for _ in range(PASSES):
        used = train
        li, ridge = _select(Ks, used, y, obs)
        D, tau = _pass(Ks[li], ridge, used, testable & ~locked, y, obs, known)
        z = z_scores(np.where(testable, D, np.nan), dof, np.full(n, float(TAIL_DOF)))
        train = testable & ~locked & ~(np.nan_to_num(z) > threshold_sigma)
        if train.sum() < 3 or np.array_equal(train, used):
            break
    chi2 = np.where(testable, D, np.nan)
    return MisfitStats(chi2=chi2, z=z, z_normal=z_scores(chi2, dof), tau=tau,
                       length2=float(LENGTH2_GRID[li] * scale), ridge=float(ridge), trained=used)
