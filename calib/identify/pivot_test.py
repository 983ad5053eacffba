"""A significance test for pose errors that turn about a pivot, on a fitted model.

:func:`calib.identify.pose_noise.estimate_pivot` fits ``e_pos ~= c x e_rot`` to a fit's
residuals; the share of the position error it explains,

    T = 1 - RMS(at the pivot)^2 / RMS(at the tool frame)^2,

is the test statistic. Residuals of a least-squares fit are not the noise: the fit's
projection mixes position and rotation components (a tool-frame rotation moves the camera),
so even independent noise gives residuals whose position and rotation correlate, and a
naive F-test of the 3 pivot coordinates alarms too often on a fit with many parameters.

:func:`pivot_test` therefore takes T's null distribution from the fit itself: independent
Gaussian noise (position and rotation at the residuals' own scales, whitened by the fit's
sigmas) is projected by the linearised fit, ``r = (I - J J^+) z``, and T is computed on each
draw exactly as on the data. The p-value is the share of draws with T at least the observed
one. The same draws give how much the fit shrinks each block's residual, so that the sizes
reported (orientation noise, the held-out cost) are those of the noise, not of the training
residuals.

The null is "independent position and rotation noise, what the model leaves being noise";
robot structure the model lacks also turns the camera about points (a joint's axis), so the
test belongs on the richest model tried (:mod:`calib.lab.pose_noise_check`).
"""

from __future__ import annotations

import numpy as np

from calib.identify.pose_noise import estimate_pivot
from calib.identify.problem import Problem
from calib.utils import se3

#: a pivot is named when the test's p-value is below this (with N_DRAWS draws the smallest
#: p-value is 1 / (N_DRAWS + 1))
P_THRESHOLD = 1e-3
N_DRAWS = 4000
#: fewest rows with a measured rotation for the test
MIN_ROWS = 8


def explained_share(errors) -> np.ndarray:
    """T (d,) of pose errors (d, m, 6) (mm, rad): the share of the position errors' sum of
    squares that ``e_pos ~= c x e_rot`` (c fitted per draw by least squares) explains."""
    e = np.asarray(errors, dtype=float)
    A = -se3.hat(e[..., 3:].reshape(-1, 3)).reshape(e.shape[0], -1, 3)  # (d, 3m, 3)
    b = e[..., :3].reshape(e.shape[0], -1)
    N = np.einsum("dki,dkj->dij", A, A)
    g = np.einsum("dki,dk->di", A, b)
    c = np.linalg.solve(N + 1e-300 * np.eye(3), g[..., None])[..., 0]
    rss0 = np.sum(b**2, axis=1)
    rss1 = rss0 - np.einsum("di,di->d", c, g)
    return 1.0 - rss1 / np.maximum(rss0, 1e-300)


def pivot_test(cal, poses, sigma_pos_mm=None, sigma_rot_rad=None, n_draws: int = N_DRAWS,
               seed: int = 0) -> dict | None:
    """Test the residuals of calibration ``cal`` (a plain least-squares fit of ``poses``
    with the sigmas ``sigma_pos_mm`` mm / ``sigma_rot_rad`` rad it was weighted by) for
    errors that turn about a pivot.

    Returns None with fewer than ``MIN_ROWS`` rows with a rotation, else the estimate of
    :func:`estimate_pivot` plus ``share`` (T), ``p_value``, ``significant`` (p below
    ``P_THRESHOLD``), ``deflation_pos`` / ``deflation_rot`` (the fit's expected shrinking of
    each block's residual RMS, <= 1), ``sigma_turn_noise_rad`` and ``sigma_pos_noise_mm``
    (the estimate's sigmas divided by them), ``turn_mm`` (``sqrt(2) sigma_turn |c|``: the
    RMS the turn alone puts on a held-out tool position) and ``floor_mm`` (with the noise at
    the pivot too, ``sqrt(turn^2 + 3 sigma_pos^2)``).
    """
    model = cal.model.bind(poses)
    problem = Problem(model, poses, sigma_pos_mm, sigma_rot_rad)
    obs = np.asarray(problem.observed, bool)
    rows = obs[:, 3:].all(axis=1) & obs[:, :3].all(axis=1)
    if rows.sum() < MIN_ROWS:
        return None
    e = cal.residuals(poses)
    est = estimate_pivot(e, rows)
    _, J = problem.residual_and_jacobian(cal.params)
    mask = obs.reshape(-1).astype(float)
    U, s, _ = np.linalg.svd(J * mask[:, None], full_matrices=False)
    U = U[:, s > s[0] * 1e-10] if s.size else U[:, :0]
    rw = (e / problem.sigma)[rows]
    k = np.sqrt(np.mean(rw**2, axis=0))  # (6,) per component: anisotropic noise stays null
    rng = np.random.default_rng(seed)
    z0 = rng.standard_normal((n_draws, 6 * poses.n)) * mask
    for _ in range(2):  # the second pass takes the noise scale the fit shrinks to k
        z = z0 * np.tile(k, poses.n)
        r = (z - (z @ U) @ U.T).reshape(n_draws, poses.n, 6)[:, rows]
        shrink = np.sqrt(np.mean(r**2, axis=(0, 1)) / np.mean(z.reshape(n_draws, poses.n, 6)[:, rows] ** 2,
                                                           axis=(0, 1)))
        k = np.sqrt(np.mean(rw**2, axis=0)) / shrink
    r = r * problem.sigma[rows]
    null = explained_share(r)
    share = float(explained_share(e[rows][None])[0])
    p = float((1 + np.sum(null >= share)) / (1 + n_draws))
    zr = z.reshape(n_draws, poses.n, 6)[:, rows] * problem.sigma[rows]
    defl = [float(np.sqrt(np.sum(r[..., sl] ** 2) / np.sum(zr[..., sl] ** 2)))
            for sl in (slice(0, 3), slice(3, 6))]
    turn = est["sigma_turn_rad"] / defl[1]
    spos = est["sigma_pos_mm"] / defl[0]
    turn_mm = float(np.sqrt(2) * turn * est["distance_mm"])
    return {**est, "share": share, "p_value": p, "significant": p < P_THRESHOLD,
            "null_share_p99": float(np.quantile(null, 0.99)), "draws": int(n_draws),
            "deflation_pos": defl[0], "deflation_rot": defl[1],
            "sigma_turn_noise_rad": float(turn), "sigma_pos_noise_mm": float(spos),
            "turn_mm": turn_mm, "floor_mm": float(np.sqrt(turn_mm**2 + 3 * spos**2))}
