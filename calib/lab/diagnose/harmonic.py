"""The harmonic number as a fitted option: its standard error from the refit's covariance.

The model lab fits a harmonic term's number of cycles per revolution by Gauss-Newton on the
residual, jointly with its amplitudes (:meth:`calib.effects.Harmonic.shape_columns`, the
fitted shapes of :mod:`calib.lab.diagnose.expand`), from the best value of its grid. Its
uncertainty is that of a parameter of the refit: the whitened Jacobian of the model with the
term, at the refitted parameters, with the term's harmonic-number columns appended; the
standard error is the square root of the diagonal of ``(J^T J)^-1`` (the sigmas of the fit
taken as the noise), like every other parameter's.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import optimize

from calib.effects.harmonic import Harmonic
from calib.lab.diagnose.linalg import col_norms, standard_errors
from calib.lab.diagnose.noise import estimate_sigmas, sigma_table
from calib.lab.diagnose.scoring import RANK_TOL, Scorer


def harmonic_stderr(term, model, f2, factory) -> tuple[float, ...] | None:
    """Standard errors (cycles per revolution, one per harmonic number of ``term``) of a
    harmonic term's numbers in the refit ``f2`` of ``model`` (the model with ``term``;
    ``f2.J`` whitened); ``factory`` (:class:`~calib.lab.diagnose.columns.ColumnFactory`) makes
    the whitened columns. None when ``term`` is not a harmonic term."""
    if not isinstance(term, Harmonic):
        return None
    S = term.shape_columns(model.robot, f2.p[model.slice_of(term.label)])
    A, _ = factory.whitened([S])
    J = np.hstack([f2.J, A])
    idx = np.arange(f2.J.shape[1], J.shape[1])
    return tuple(float(x) for x in standard_errors(J, idx))


def harmonic_words(h: float, stderr: float | None) -> str:
    """``2.013 +/- 0.004 cycles per revolution`` (the standard error with two digits)."""
    if stderr is None or not np.isfinite(stderr):
        return f"{h:g} cycles per revolution"
    return f"{h:g} +/- {stderr:.2g} cycles per revolution"


# -- the profile of the cost over the harmonic number --------------------------------------
#: the profile's grid (cycles per revolution): from, to, step. The step is well below the
#: width of a minimum (about 1 / the joint's range in rad: 0.5 cycles/rev on a +/-60 deg
#: joint, 0.16 on a full turn)
PROFILE_GRID = (0.25, 32.0, 0.05)
#: the 95 % profile-likelihood threshold (chi-square, 1 dof) in units of the noise variance
PROFILE_LR = 3.84
#: grid values per block of columns (memory: whitened rows x block x 2 floats)
PROFILE_BLOCK = 128


@dataclass
class HarmonicProfile:
    """The whitened residual sum of squares a single harmonic on ``joint`` removes, over a
    grid of harmonic numbers, every other term of the model refitted linearly (its columns
    projected out: Chebyshev, geometry, the other effects).

    grid : (H,) cycles per revolution; ss : (H,) whitened sum of squares removed
    best : the number that removes the most (grid best refined by a bounded 1-D search),
        ``ss_best`` what it removes
    scale : variance of the whitened residual once the harmonic is in (1 when the noise is
        known; else the residual's own, so the interval does not inherit the inflation of a
        noise estimated with the harmonic still missing)
    interval : (lo, hi) 95 % profile-likelihood interval around ``best`` (asymmetric;
        the grid's end when it reaches it)
    others : ((h, delta_chi2), ...) other local minima of the cost outside ``interval``
        within the threshold: numbers the data cannot exclude
    """

    joint: int
    grid: np.ndarray
    ss: np.ndarray
    best: float
    ss_best: float
    scale: float
    interval: tuple
    others: tuple

    def delta_chi2(self, h) -> np.ndarray:
        """Increase of the cost (chi-square units) at the grid values ``h`` over the best."""
        return (self.ss_best - np.interp(h, self.grid, self.ss)) / self.scale


class _ProfileColumns:
    """What the profile of one joint needs: the whitened column of a unit angle error of the
    joint (m,), the joint's angle per whitened row (m,), and the model's projector."""

    def __init__(self, scorer, model, data, joint: int):
        robot = model.robot
        A, _ = scorer.factory.whitened([Harmonic(joints=joint, harmonics=1.0).bind(robot, data)])
        q = np.repeat(data.q_rad[:, joint - 1], A.shape[0] // data.n)  # rows are (config, 6)
        # sin^2 + cos^2 = 1: the two columns of any harmonic give the unit-offset column back
        self.g = A[:, 0] * np.sin(q) + A[:, 1] * np.cos(q)
        self.q, self.Q, self.r = q, scorer.proj.Q, scorer.r_perp

    def ss(self, h: np.ndarray) -> np.ndarray:
        """Whitened sum of squares (H,) a harmonic of numbers ``h`` (H,) removes, to first
        order (the score test's SS, :func:`calib.lab.diagnose.scoring.score_block`)."""
        out = np.empty(h.size)
        for i in range(0, h.size, PROFILE_BLOCK):
            hq = self.q[:, None] * h[None, i:i + PROFILE_BLOCK]
            C = np.stack([self.g[:, None] * np.sin(hq), self.g[:, None] * np.cos(hq)], axis=-1)  # (m, b, 2)
            a = np.einsum("mbk,m->bk", C, self.r)  # r is off the model: C^T r = C_perp^T r
            QC = np.einsum("mr,mbk->rbk", self.Q, C)
            M = np.einsum("mbk,mbl->bkl", C, C) - np.einsum("rbk,rbl->bkl", QC, QC)
            d = np.sqrt(np.maximum(np.einsum("mbk,mbk->bk", C, C), 1e-300))  # full column norms
            w, V = np.linalg.eigh(M / (d[:, :, None] * d[:, None, :]))
            an = np.einsum("bkl,bk->bl", V, a / d)
            keep = w > RANK_TOL**2  # the score test's separable directions
            out[i:i + PROFILE_BLOCK] = np.sum(np.where(keep, an**2 / np.where(keep, w, 1.0), 0.0), axis=1)
        return out


def harmonic_profile(scorer, model, data, joint: int, known: bool, grid=None) -> HarmonicProfile:
    """The profile (:class:`HarmonicProfile`) of a single harmonic on ``joint`` (1-based)
    against the fit of ``scorer`` (:class:`~calib.lab.diagnose.scoring.Scorer`); ``known``:
    the fit's noise is independent (else the interval is scaled by the residual variance
    left once the harmonic is in). ``grid`` : cycles per revolution (default
    :data:`PROFILE_GRID`)."""
    if grid is None:
        lo, hi, step = PROFILE_GRID
        grid = np.round(np.arange(lo, hi + step / 2, step), 6)
    grid = np.asarray(grid, dtype=float)
    cols = _ProfileColumns(scorer, model, data, joint)
    ss = cols.ss(grid)
    i = int(np.argmax(ss))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    res = optimize.minimize_scalar(lambda h: -cols.ss(np.array([h]))[0], bounds=(a, b), method="bounded",
                                   options={"xatol": 1e-4})
    best, ss_best = (float(res.x), float(-res.fun)) if -res.fun > ss[i] else (float(grid[i]), float(ss[i]))
    scale = 1.0 if known else max((scorer.rss - ss_best) / max(scorer.dof - 3, 1), 1e-12)
    lo, hi, others = _interval(grid, ss, ss_best, scale, i)
    return HarmonicProfile(joint, grid, ss, best, ss_best, scale, (lo, hi), others)


def _interval(grid, ss, ss_best, scale, i):
    """(lo, hi, others): the connected range around grid index ``i`` where the cost is within
    :data:`PROFILE_LR` of the best (ends interpolated linearly between grid values), and
    the other local minima within it."""
    ok = (ss_best - ss) / scale <= PROFILE_LR
    ends = []
    for step in (-1, 1):
        j = i
        while 0 <= j + step < grid.size and ok[j + step]:
            j += step
        k = j + step
        if 0 <= k < grid.size:  # the crossing between j (inside) and k (outside)
            t = ss_best - PROFILE_LR * scale
            ends.append(float(grid[j] + (grid[k] - grid[j]) * (ss[j] - t) / (ss[j] - ss[k])))
        else:
            ends.append(float(grid[j]))
    lo, hi = ends
    loc = [j for j in range(grid.size) if (j == 0 or ss[j] >= ss[j - 1])
           and (j == grid.size - 1 or ss[j] >= ss[j + 1])]
    others = tuple((float(grid[j]), float((ss_best - ss[j]) / scale)) for j in loc
                   if ok[j] and not lo <= grid[j] <= hi)
    return lo, hi, others


def reweighted_scorer(scorer, model, data, prof: HarmonicProfile):
    """The scorer of the same fit, whitened with the noise left once the harmonic at
    ``prof.best`` is in (positions and rotations apart, leverage-corrected, as
    :func:`~calib.lab.diagnose.noise.estimate_sigmas`): without an independent noise the
    first whitening comes from a residual that still holds the harmonic, and weighs
    positions against rotations by it."""
    cols = _ProfileColumns(scorer, model, data, prof.joint)
    hq = cols.q * prof.best
    C = np.column_stack([cols.g * np.sin(hq), cols.g * np.cos(hq)])
    U, s, _ = np.linalg.svd(scorer.proj.perp(C) / col_norms(C), full_matrices=False)
    U = U[:, s > RANK_TOL]
    left = scorer.r_perp - U @ (U.T @ scorer.r_perp)
    lev = scorer.proj.leverage() + np.sum(U**2, axis=1)
    f = scorer.fit
    sp, sr = estimate_sigmas(left.reshape(data.n, 6) * f.sigma, lev.reshape(data.n, 6), data.observed,
                             float(f.sigma[:, 3:].mean()))
    sigma = sigma_table(data, sp, sr)
    w = (f.sigma / sigma).reshape(-1)
    return Scorer(replace(f, sigma=sigma, r=f.r * w, J=f.J * w[:, None]))
