"""Identifiability of a model on a data set: rank, conditioning, inseparable combinations,
and parameter standard deviations, from the column-scaled Jacobian."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: a singular value below RANK_RTOL * s_max counts as zero (column-scaled Jacobian)
RANK_RTOL = 1e-9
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
    """

    rank: int
    n_params: int
    condition_number: float
    singular_values: np.ndarray
    combinations: tuple
    std: np.ndarray
    noise_scale: float
    std_from: str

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
        }

    def describe(self, max_combinations: int = 5) -> str:
        """Sentences for people."""
        lines = [
            f"rank {self.rank} of {self.n_params} parameters, condition number "
            f"{self.condition_number:.3g} (column-scaled)"
        ]
        for s, terms in self.combinations[:max_combinations]:
            kind = "cannot be separated" if s < RANK_RTOL else "are hardly separated"
            combo = " ".join(f"{c:+.2f}*{n}" for c, n in terms[:4])
            lines.append(f"  {kind} (s/s_max = {s:.1e}): {combo}")
        if len(self.combinations) > max_combinations:
            lines.append(f"  ... and {len(self.combinations) - max_combinations} more")
        return "\n".join(lines)


def column_scale(J: np.ndarray) -> np.ndarray:
    """Column norms of J (zero columns get 1 so that they stay visible as rank loss)."""
    s = np.linalg.norm(J, axis=0)
    return np.where(s > 0, s, 1.0)


def analyse(J: np.ndarray, r: np.ndarray, names, noise_known: bool = False) -> Identifiability:
    """Identifiability of the whitened Jacobian ``J`` (m, P) with residual ``r`` (m,).

    With ``noise_known`` the sigmas used for whitening are taken as true; otherwise the
    standard deviations are scaled by the residual's ``sqrt(chi^2 / dof)``.
    """
    m, P = J.shape
    D = column_scale(J)
    Js = J / D
    U, s, Vt = np.linalg.svd(Js, full_matrices=False)
    s_max = s[0] if s.size else 0.0
    rank = int(np.sum(s > RANK_RTOL * s_max))
    cond = float(s_max / s[-1]) if s[-1] > 0 and rank == P else float("inf")
    combos = []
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
    chi2 = float(r @ r)
    noise_scale = float(np.sqrt(chi2 / dof))
    inv_s2 = np.zeros_like(s)
    inv_s2[:rank] = 1.0 / s[:rank] ** 2
    var_scaled = np.einsum("ij,i,ij->j", Vt, inv_s2, Vt)
    std = np.sqrt(var_scaled) / D
    if not noise_known:
        std = std * noise_scale
    if rank < P:
        null = Vt[rank:]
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
    )
