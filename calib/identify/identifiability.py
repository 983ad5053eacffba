"""Identifiability of a model on a data set: rank, conditioning, inseparable combinations,
and parameter standard deviations, from the column-scaled Jacobian."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calib.identify.linalg import RANK_RTOL, column_scale, decompose
from calib.identify.problem import Linearisation
from calib.utils.threads import blas_threads_for_size

__all__ = [
    "RANK_RTOL",
    "WEAK_RTOL",
    "Identifiability",
    "analyse",
    "analyse_linearisation",
    "column_scale",
    "parameter_covariance",
]

#: a singular value below WEAK_RTOL * s_max is reported as weakly determined
WEAK_RTOL = 1e-5


@dataclass(frozen=True)
class Identifiability:
    """Report of what the data can determine.

    rank, n_params : numerical rank of the column-scaled Jacobian and its column count
    condition_number : s_max / s_min of the column-scaled Jacobian (inf when rank-deficient)
    singular_values : of the column-scaled Jacobian, descending
    combinations : for each (near-)null direction, ``(relative singular value,
        [(coefficient, parameter name), ...])`` -- parameter combinations the data cannot
        separate (rank-deficient) or hardly separate (weak)
    std : 1-sigma of every parameter (units of the parameter); inf where not identifiable
    noise_scale : sqrt(chi^2 / dof) with the assumed sigmas (1 = noise as assumed)
    std_from : "residual" (sigmas scaled by noise_scale) or "given noise"
    gauge : parameters left out before the fit because the data cannot separate them from
        the kept ones, with what absorbs each (:class:`calib.identify.reduce.Gauge` items)
    """

    rank: int
    n_params: int
    condition_number: float
    singular_values: np.ndarray
    combinations: tuple
    std: np.ndarray
    noise_scale: float
    std_from: str
    covariance_factor: tuple | None = field(default=None, repr=False, compare=False)
    gauge: tuple = ()

    @property
    def full_rank(self) -> bool:
        return self.rank == self.n_params

    def to_dict(self, names) -> dict:
        return {
            "rank": self.rank,
            "n_params": self.n_params,
            "condition_number": self.condition_number,
            "noise_scale": self.noise_scale,
            "std_from": self.std_from,
            "singular_values_min_max": [
                float(self.singular_values[-1]),
                float(self.singular_values[0]),
            ],
            "combinations": [
                {"relative_singular_value": s, "terms": [[c, n] for c, n in terms]}
                for s, terms in self.combinations
            ],
            "std": dict(zip(names, self.std.tolist())),
            "gauge": [{"parameter": name, "absorbed_by": [[c, n] for c, n in terms]}
                      for name, terms in self.gauge],
        }

    def describe(self, max_combinations: int = 5) -> str:
        """Sentences for people."""
        lines = [
            f"rank {self.rank} of {self.n_params} parameters, condition number "
            f"{self.condition_number:.3g} (column-scaled)"
        ]
        for s, terms in self.combinations[:max_combinations]:
            kind = "not determined" if s < RANK_RTOL else "hardly determined"
            combo = " ".join(f"{c:+.3g}*{n}" for c, n in terms[:4])
            lines.append(
                f"  {kind} (s/s_max = {s:.1e}): changing {combo} together leaves the "
                "predictions (almost) unchanged"
            )
        if len(self.combinations) > max_combinations:
            lines.append(f"  ... and {len(self.combinations) - max_combinations} more")
        if self.gauge:
            lines.append(f"gauge: {len(self.gauge)} parameter(s) left out, the data cannot "
                         "separate them from the kept ones (they stay at zero):")
            for name, terms in self.gauge:
                combo = " ".join(f"{c:+.3g}*{n}" for c, n in terms[:3])
                lines.append(f"  {name}: absorbed by {combo}" if terms else
                             f"  {name}: does not act on these measurements")
        return "\n".join(lines)


def analyse(J: np.ndarray, r: np.ndarray, names, noise_known: bool = False) -> Identifiability:
    """Identifiability of the whitened Jacobian ``J`` (m, P) with residual ``r`` (m,).

    With ``noise_known`` the sigmas used for whitening are taken as true; otherwise the
    standard deviations are scaled by the residual's ``sqrt(chi^2 / dof)``.
    """
    J = np.asarray(J, dtype=float)
    r = np.asarray(r, dtype=float)
    with blas_threads_for_size(*J.shape):
        return analyse_linearisation(Linearisation(r=r, N=J.T @ J, g=J.T @ r, J=J), names,
                                     noise_known)


def analyse_linearisation(lin, names, noise_known: bool = False, problem=None, p=None,
                          decomposition=None) -> Identifiability:
    """:func:`analyse` from a :class:`~calib.identify.problem.Linearisation` (normal
    equations, optionally chunk-assembled). Well-conditioned problems are analysed from
    the normal equations; ill-conditioned ones from an SVD of the Jacobian (or of its QR
    factor, recomputed through ``problem`` at ``p`` when the Jacobian was not kept). Only
    measured components of rows with a positive weight count as observations (a robust
    fit's outliers have weight 0)."""
    m = problem.n_obs_used if problem is not None else lin.r.size
    dec = decomposition or decompose(lin, RANK_RTOL, problem=problem, p=p)
    D, s = dec.D, dec.s
    P = D.size
    s_max = s[0] if s.size else 0.0
    rank = dec.rank
    cond = dec.condition_number
    combos = []
    if s.size and s_max > 0 and s[-1] < WEAK_RTOL * s_max:
        if dec.route == "svd":
            Vt = dec.Vt
        else:  # weak but positive definite: eigenvectors of the scaled normal matrix
            lam, V = np.linalg.eigh(dec.Ns)
            Vt = V[:, ::-1].T
        for i in range(P - 1, -1, -1):
            rel = s[i] / s_max
            if rel >= WEAK_RTOL:
                break
            v = Vt[i] / D  # direction in unscaled parameters
            v = v / np.max(np.abs(v))
            order = np.argsort(-np.abs(Vt[i]))
            terms = [(float(v[j]), names[j]) for j in order if abs(Vt[i][j]) > 0.1][:8]
            combos.append((float(rel), terms))
    dof = max(m - rank, 1)
    chi2 = float(lin.r @ lin.r)
    noise_scale = float(np.sqrt(chi2 / dof))
    cov_scaled = dec.covariance_scaled()
    std = np.sqrt(np.clip(np.diag(cov_scaled), 0.0, None)) / D
    if not noise_known:
        std = std * noise_scale
    if rank < P:
        null = dec.Vt[~dec.keep]
        touched = np.max(np.abs(null), axis=0) > 1e-6
        std = np.where(touched, np.inf, std)
    return Identifiability(
        rank=rank,
        n_params=P,
        condition_number=cond,
        singular_values=s,
        combinations=tuple(combos),
        std=std,
        noise_scale=noise_scale,
        std_from="given noise" if noise_known else "residual",
        covariance_factor=(cov_scaled, D),
    )


def parameter_covariance(ident: Identifiability) -> np.ndarray:
    """Covariance (P, P) of the estimate (units of the parameters squared), with the same
    noise assumption as ``ident.std``; rank-deficient directions are left out."""
    if ident.covariance_factor is None:
        raise ValueError("this report carries no covariance (loaded from a file?)")
    cov_scaled, D = ident.covariance_factor
    C = cov_scaled / np.outer(D, D)
    if ident.std_from == "residual":
        C = C * ident.noise_scale**2
    return C
