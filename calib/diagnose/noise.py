"""Measurement-noise estimates from the residual of a fit (when the sigmas are not known).

A fitted model leaves ``E[e_i^2] = sigma_i^2 (1 - h_i)`` on each whitened observation, with
``h_i`` the leverage (hat-matrix diagonal): the fit eats ``P`` of the ``m`` degrees of
freedom. Dividing the squared errors of each group (positions, rotations) by the sum of
``1 - h`` therefore estimates the group's variance without the optimism of the raw RMS.
Unexplained structure inflates the estimate; the diagnosis therefore takes it from the
most complete supported model (the current one plus what it finds), see engine.py.
"""

from __future__ import annotations

import numpy as np


def estimate_sigmas(err: np.ndarray, leverage: np.ndarray, observed=None,
                    unobserved_rot_rad: float = 1e-4) -> tuple[float, float]:
    """1-sigma of each position (mm) and rotation (rad) component.

    ``err`` (n, 6) pose errors of the fit, ``leverage`` (n, 6) its hat-matrix diagonal in
    the metric the fit used; ``observed`` (n, 6) bool, the measured components (point rows
    measure no rotation). Without any measured rotation the rotation sigma is
    ``unobserved_rot_rad`` (it weighs nothing then).
    """
    obs = np.ones(err.shape, dtype=bool) if observed is None else np.asarray(observed, bool)
    free = np.where(obs, np.clip(1.0 - leverage, 1e-6, None), 0.0)
    pos = float(np.sqrt(np.sum(err[:, :3] ** 2) / np.sum(free[:, :3])))
    if not obs[:, 3:].any():
        return pos, float(unobserved_rot_rad)
    rot = float(np.sqrt(np.sum(err[:, 3:] ** 2) / np.sum(free[:, 3:])))
    return pos, rot


def sigma_table(data, sigma_pos_mm: float, sigma_rot_rad: float) -> np.ndarray:
    """(n, 6) sigmas: the table's per-row columns where present, else the given values."""
    pos = data.sigma_pos_mm if data.sigma_pos_mm is not None else np.full(data.n, sigma_pos_mm)
    rot = data.sigma_rot_rad if data.sigma_rot_rad is not None else np.full(data.n, sigma_rot_rad)
    return np.column_stack([pos, pos, pos, rot, rot, rot]).astype(float)
