"""When a hand-eye result is trusted: every consistency check compares what it sees with
what the noise model expects, and either lets it pass, inflates the reported uncertainty
to carry the excess, or refuses the result.

Each check reduces its evidence to a chi-square ``chi2`` with ``dof`` degrees of freedom
under the noise model (the tracker's MPE read as 2 sigma, the camera's reported spread plus
its floor), its Birge ratio ``R = sqrt(chi2 / dof)`` (observed over expected scatter) and
its p-value. Levels (:class:`TrustPolicy`):

- ``ok``: p >= ``p_warn`` (1e-3): the scatter is what the noise explains; nothing changes.
- ``inflate``: p < ``p_warn`` but not refused: a warning, and the covariance of what the
  check concerns is multiplied by R^2 (Birge ratio / PDG scale factor), so the reported
  sigma carries the excess scatter.
- ``refuse``: p < ``p_refuse`` (1e-6) or R >= ``ratio_refuse`` (10): the result is not
  trusted (InputError unless ``force``; with ``force`` it is written with
  ``"trusted": false`` and the inflated sigma).

Checks whose statistic measures the noise *level* itself (the scatter of a plate's touches
about the fitted plate) refuse only at R >= ``scatter_ratio_refuse`` (3): with ~200 touches
a p-value of 1e-6 is reached by a tracker 25 % noisier than its data sheet, which the Birge
factor carries exactly; a factor 3 is a blunder (wrong plate size or SMR radius, a
mislabelled feature, a plate that moved).

Why 1e-3 / 1e-6: on good data every check's chi-square follows its distribution (the
expectations are the first-order covariances of the same Jacobian that gives the reported
sigma, see :mod:`handeye.uncertainty`); a dataset has ~40 checks, so about 4 % of good
datasets see one check below 1e-3 (a small, harmless inflation) and 4e-5 one below 1e-6.
The independent simulation (elastocal/worlds/tracker_world.py, benchmarks/bench_handeye_trust.py)
confirms it: on 60 good-data runs (1-3x the data sheet's tracker noise) the counts below
1e-3 match n x 1e-3 per check and the smallest p of a check refused by p was 3e-4; without
nests on an elastic arm the angle check sees R = 3-30 (p ~ 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["GOALS", "Check", "TrustPolicy", "goals_verdict", "inflation", "judge",
           "quadratic_form"]

#: the measurement-chain goals of the README ("Measurement chain"): (mm, mrad) of the
#: RMS error of T_c_0 and T_K_m1
GOALS = {"T_c_0": (0.1, 0.2), "T_K_m1": (0.05, 0.2)}

LEVELS = ("ok", "inflate", "refuse")


@dataclass(frozen=True)
class TrustPolicy:
    """Thresholds of the checks (see the module docstring)."""

    p_warn: float = 1e-3
    p_refuse: float = 1e-6
    ratio_refuse: float = 10.0
    scatter_ratio_refuse: float = 3.0


@dataclass(frozen=True)
class Check:
    """One consistency check.

    name : what is checked ("marker fit", "plate size", "arc", "angles", "dual-target
        configurations", "routes"); subject : where (a configuration, a joint, ...)
    chi2, dof, p_value, ratio : the statistic, its degrees of freedom, its upper-tail
        probability and the Birge ratio sqrt(chi2 / dof)
    level : "ok", "inflate" or "refuse"; inflates : the names of the estimates whose
        covariance the check scales by ratio^2 when it is not "ok" ("T_K_m1", "axis K",
        "dual-target", "T_c_0" for every route, or "input" for the fit it checks)
    message : one sentence: what was seen against what was expected and what it suggests
    """

    name: str
    subject: str
    chi2: float
    dof: int
    p_value: float
    ratio: float
    level: str
    inflates: tuple = ()
    message: str = ""
    detail: dict = field(default_factory=dict)

    @property
    def factor(self) -> float:
        """The factor on the 1-sigma of what the check concerns (1 when it passes)."""
        return max(1.0, self.ratio) if self.level != "ok" else 1.0

    def text(self) -> str:
        """The message with what the level means."""
        if self.level == "refuse":
            return f"{self.message} -- not trusted"
        if self.level == "inflate" and self.factor > 1.0:
            return (f"{self.message} -- the 1-sigma of {', '.join(self.inflates)} is inflated "
                    f"x{self.factor:.2f}")
        return self.message

    def to_json(self) -> dict:
        return {"name": self.name, "subject": self.subject, "chi2": self.chi2,
                "dof": self.dof, "p_value": self.p_value, "ratio": self.ratio,
                "level": self.level, "sigma_factor": self.factor,
                "inflates": list(self.inflates), "message": self.message, **self.detail}


def judge(chi2: float, dof: int, policy: TrustPolicy, scatter: bool = False
          ) -> tuple[str, float, float]:
    """(level, p-value, Birge ratio) of a chi-square ``chi2`` with ``dof`` degrees of
    freedom; ``scatter``: a check of the noise level (refused by the ratio only)."""
    from scipy.stats import chi2 as chi2_dist

    if not (dof > 0 and math.isfinite(chi2)):
        return "ok", math.nan, math.nan
    p = float(chi2_dist.sf(chi2, dof))
    ratio = math.sqrt(max(chi2, 0.0) / dof)
    if scatter:
        refuse = ratio >= policy.scatter_ratio_refuse
    else:
        refuse = p < policy.p_refuse or ratio >= policy.ratio_refuse
    level = "refuse" if refuse else ("inflate" if p < policy.p_warn else "ok")
    return level, p, ratio


def quadratic_form(x: np.ndarray, S: np.ndarray, max_dof: int | None = None,
                   rel_tol: float = 1e-5) -> tuple[float, int]:
    """``x^T S^+ x`` and its degrees of freedom for a deviation ``x`` (n,) with first-order
    covariance ``S`` (n, n) that may be singular (deviations from a mean, residuals of a
    fit): S is scaled to unit diagonal (x mixes mm and rad) and restricted to its
    eigen-directions above ``rel_tol`` of the largest (numerical zeros of the finite
    differences lie 1e-7 and lower, genuine ones above 1e-4), at most the ``max_dof``
    largest. Returns (nan, 0) when S is not finite."""
    x = np.asarray(x, float)
    S = np.asarray(S, float)
    if x.size == 0 or not np.all(np.isfinite(S)) or not np.all(np.isfinite(x)):
        return math.nan, 0
    d = np.sqrt(np.clip(np.diag(S), 0.0, None))
    ok = d > 0
    if not np.any(ok):
        return math.nan, 0
    x, S, d = x[ok], S[np.ix_(ok, ok)], d[ok]
    w, V = np.linalg.eigh(S / np.outer(d, d))
    order = np.argsort(w)[::-1]
    w, V = w[order], V[:, order]
    k = int(np.sum(w > rel_tol * w[0]))
    if max_dof is not None:
        k = min(k, int(max_dof))
    y = V[:, :k].T @ (x / d)
    return float(np.sum(y * y / w[:k])), k


def inflation(checks, name: str) -> float:
    """The factor on the 1-sigma of estimate ``name``: the largest of the checks that
    concern it (they see the same excess; factors are not multiplied)."""
    return max([c.factor for c in checks if name in c.inflates] or [1.0])


def goals_verdict(T_c_0_cov: np.ndarray, T_K_m1_cov: np.ndarray, K: int,
                  goals: dict | None = None) -> dict:
    """Whether the README goals hold given the reported covariances (6, 6) of ``T_c_0``
    and ``T_K_m1``: the RMS error a covariance implies is the square root of the trace of
    its position / rotation block; a goal is met when both are within it."""
    goals = goals or GOALS
    out = {}
    for key, C in (("T_c_0", T_c_0_cov), ("T_K_m1", T_K_m1_cov)):
        g_mm, g_mrad = goals[key]
        C = np.asarray(C, float)
        if not np.all(np.isfinite(C)):
            rms_mm = rms_mrad = math.nan
        else:
            rms_mm = math.sqrt(max(float(np.trace(C[:3, :3])), 0.0))
            rms_mrad = 1e3 * math.sqrt(max(float(np.trace(C[3:, 3:])), 0.0))
        name = key
        out[name] = {"goal_mm": g_mm, "goal_mrad": g_mrad, "expected_rms_mm": rms_mm,
                     "expected_rms_mrad": rms_mrad,
                     "met": bool(rms_mm <= g_mm and rms_mrad <= g_mrad),
                     "note": "expected RMS error = sqrt(trace) of the reported covariance "
                             "block (1-sigma as a norm)"}
    return out
