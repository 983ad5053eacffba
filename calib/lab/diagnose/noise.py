"""The measurement noise of a diagnosis, and where it comes from.

The noise floor must come from a source independent of the fit's residual: a residual
counts every misfit as noise. In order of preference (:func:`independent_noise`):

1. ``table``: the pose table's per-row ``sigma_pos_mm`` / ``sigma_rot_rad`` columns (vision
   writes them from its per-configuration frame spread; a point table's ``sigma_mm``). Their
   degrees of freedom come from the optional ``sigma_dof`` column: a 3-frame spread has
   only 2 per component, so no row's sigma is trusted alone; the floor uses the mean of
   the rows' variances, whose degrees of freedom are pooled by Welch-Satterthwaite
   (``(sum s_i^2)^2 / sum (s_i^4 / nu_i)``). Without ``sigma_dof`` the columns are taken as
   exact (and the report says so).
2. ``given``: ``--sigma-pos-mm`` / ``--sigma-rot-rad`` (taken as exact).
3. ``repeats``: configurations measured more than once (same joint angles and payload):
   the scatter of their measured poses about each group's mean, ``sum (m_g - 1)`` degrees
   of freedom per component. Measured from different sides or at different times, the
   scatter also holds backlash or drift: an upper bound of the noise then.

A row whose stated position sigma is more than :data:`BOUND_SIGMA_FACTOR` times the
median is taken as a *bound* (a row the measuring side could not pin down), not as noise:
it keeps its sigma as the weight of its row, but the floor and the pooled degrees of
freedom come from the other rows (:func:`noise_rows`), so that three such rows in a hundred
do not raise the floor of all. Without such rows nothing changes.

The residual estimate (:func:`estimate_sigmas`) stays as the fallback that whitens the fit
when none of these exists; it is labelled ``residual`` and the verdict never calls a
residual-based floor "the noise floor".

A fitted model leaves ``E[e_i^2] = sigma_i^2 (1 - h_i)`` on each whitened observation, with
``h_i`` the leverage (hat-matrix diagonal): the fit eats ``P`` of the ``m`` degrees of
freedom. Dividing the squared errors of each group (positions, rotations) by the sum of
``1 - h`` therefore estimates the group's variance without the optimism of the raw RMS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from calib.utils import se3

#: the provenance kinds, independent ones first
SOURCES = ("table", "given", "repeats", "residual")
#: fewest pooled degrees of freedom (position components) repeats must give to be used
MIN_REPEAT_DOF = 6
#: a row whose position sigma exceeds this multiple of the median sigma is a bound, not
#: noise: the floor leaves it out (module docstring)
BOUND_SIGMA_FACTOR = 10.0


def noise_rows(sigma_pos_mm) -> np.ndarray:
    """(n,) bool: the rows whose position 1-sigma (n,) mm counts as noise for the floor,
    those at most :data:`BOUND_SIGMA_FACTOR` times the median (all rows when the median
    is not positive)."""
    s = np.asarray(sigma_pos_mm, dtype=float)
    med = float(np.median(s)) if s.size else 0.0
    if not med > 0:
        return np.ones(s.shape, bool)
    return s <= BOUND_SIGMA_FACTOR * med


def row_sigma_pos(sigma: np.ndarray) -> np.ndarray:
    """(n,) RMS position 1-sigma (mm) of each row of a sigma table (n, 6)."""
    return np.sqrt(np.mean(np.asarray(sigma, float)[:, :3] ** 2, axis=1))


@dataclass(frozen=True)
class NoiseEstimate:
    """Measurement noise with its provenance.

    sigma : (n, 6) 1-sigma per row and component [x, y, z mm, rx, ry, rz rad]
    source : one of :data:`SOURCES`; ``independent`` is False only for "residual"
    dof_pos : degrees of freedom of the mean position variance (inf: taken as exact)
    rotation_source : where the rotation sigmas come from (can be "residual" while the
        positions, which make the floor, are independent)
    provenance : one line for people
    """

    sigma: np.ndarray
    source: str
    dof_pos: float
    rotation_source: str
    provenance: str

    @property
    def independent(self) -> bool:
        return self.source != "residual"

    @property
    def sigma_pos_mm(self) -> float:
        """RMS position sigma over the rows that count as noise (mm, :func:`noise_rows`)."""
        keep = noise_rows(row_sigma_pos(self.sigma))
        return float(np.sqrt(np.mean(self.sigma[keep, :3] ** 2)))

    @property
    def sigma_rot_rad(self) -> float:
        return float(np.sqrt(np.mean(self.sigma[:, 3:] ** 2)))

    def with_sigma(self, sigma: np.ndarray) -> NoiseEstimate:
        return NoiseEstimate(np.asarray(sigma, float), self.source, self.dof_pos, self.rotation_source,
                             self.provenance)

    def to_dict(self) -> dict:
        return {"source": self.source, "independent": self.independent,
                "sigma_pos_mm": self.sigma_pos_mm, "sigma_rot_rad": self.sigma_rot_rad,
                "dof": None if math.isinf(self.dof_pos) else self.dof_pos,
                "rotation_source": self.rotation_source, "provenance": self.provenance}


def estimate_sigmas(err: np.ndarray, leverage: np.ndarray, observed=None,
                    unobserved_rot_rad: float = 1e-4) -> tuple[float, float]:
    """1-sigma of each position (mm) and rotation (rad) component from a fit's residual.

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


def pooled_dof(variances: np.ndarray, dof: np.ndarray) -> float:
    """Welch-Satterthwaite degrees of freedom of the mean of estimated variances (n,)
    with ``dof`` (n,) each."""
    v = np.asarray(variances, float)
    return float(np.sum(v) ** 2 / np.sum(v**2 / np.asarray(dof, float)))


def repeat_groups(data) -> list[np.ndarray]:
    """Row indices of every configuration measured more than once (same joint angles to
    1e-9 rad, same payload and, in a point table, the same point), each group an array of
    two or more rows. The points of one configuration are not repeats of each other."""
    ids = {p: i for i, p in enumerate(sorted(set(data.point or ())))}
    point = np.array([ids[p] for p in data.point], float) if data.point else np.zeros(data.n)
    keys = np.column_stack([np.round(data.q_rad, 9), np.round(data.load_kg, 9), point])
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = np.asarray(inverse).reshape(-1)
    return [np.flatnonzero(inverse == g) for g in np.flatnonzero(counts > 1)]


def repeat_scatter(data) -> tuple[float, float, int] | None:
    """Pooled 1-sigma (position mm, rotation rad) of repeated configurations and the dof
    per component, or None without repeats. Deviations are body twists of each measured
    pose from its group's first, less the group mean (so no model is involved)."""
    groups = repeat_groups(data)
    if not groups:
        return None
    ss = np.zeros(6)
    dof = 0
    for g in groups:
        T = data.T_0_K[g]
        dev = se3.pose_error(np.broadcast_to(T[0], T.shape), T)  # (m, 6) [v mm, w rad]
        ss += np.sum((dev - dev.mean(axis=0)) ** 2, axis=0)
        dof += g.size - 1
    return float(np.sqrt(ss[:3].sum() / (3 * dof))), float(np.sqrt(ss[3:].sum() / (3 * dof))), dof


def independent_noise(data, sigma_pos_mm=None, sigma_rot_rad=None) -> NoiseEstimate | None:
    """The first independent noise estimate available (see the module docstring), None when
    there is none. A missing rotation sigma is left at NaN for the caller to estimate."""
    rep = repeat_scatter(data) if data.T_0_K is not None else None
    rep_ok = rep is not None and 3 * rep[2] >= MIN_REPEAT_DOF
    rot, rot_src = _rotation(data, sigma_rot_rad, rep if rep_ok else None)
    if data.sigma_pos_mm is not None:
        sp = np.asarray(data.sigma_pos_mm, float)
        if data.sigma_dof is not None:
            keep = noise_rows(sp)
            dof = pooled_dof(sp[keep] ** 2, np.asarray(data.sigma_dof, float)[keep])
            how = (f"pooled over {int(keep.sum())} rows (their own dof {_fmt_dof(np.median(data.sigma_dof))} "
                   f"each, {dof:.0f} together)")
        else:
            dof, how = math.inf, "taken as exact (the table states no sigma_dof)"
        return _estimate(data, sp, rot, "table", dof, rot_src,
                         f"the pose table's per-row sigma columns, {how}")
    if sigma_pos_mm is not None:
        return _estimate(data, np.full(data.n, float(sigma_pos_mm)), rot, "given", math.inf, rot_src,
                         f"given: {sigma_pos_mm:.3g} mm per component (taken as exact)")
    if rep_ok:
        sp, _, dof = rep
        n_groups = len(repeat_groups(data))
        return _estimate(data, np.full(data.n, sp), rot, "repeats", 3.0 * dof, rot_src,
                         f"scatter of {n_groups} repeated configurations ({3 * dof} dof; an upper "
                         "bound if they were approached from different sides or times)")
    return None


def _rotation(data, sigma_rot_rad, rep):
    """Rotation sigmas (n,) and their source, NaN where none is independent."""
    if data.sigma_rot_rad is not None:
        return np.asarray(data.sigma_rot_rad, float), "table"
    if sigma_rot_rad is not None:
        return np.full(data.n, float(sigma_rot_rad)), "given"
    if rep is not None:
        return np.full(data.n, rep[1]), "repeats"
    return np.full(data.n, np.nan), "residual"


def _estimate(data, sp, sr, source, dof, rot_src, provenance) -> NoiseEstimate:
    sigma = np.column_stack([sp, sp, sp, sr, sr, sr]).astype(float)
    return NoiseEstimate(sigma, source, float(dof), rot_src, provenance)


def _fmt_dof(v: float) -> str:
    return f"{v:g}"


def residual_noise(sigma: np.ndarray) -> NoiseEstimate:
    """The fallback: sigmas (n, 6) estimated from the residual."""
    return NoiseEstimate(np.asarray(sigma, float), "residual", math.inf, "residual",
                         "estimated from the residuals (no independent source: not a noise floor)")
