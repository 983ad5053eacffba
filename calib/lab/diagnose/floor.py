"""Is the held-out error at the noise floor? The ratio, its interval, and the rule.

"At the noise floor" is said only for an *independent* floor (noise.py) and a held-out
error within :data:`AT_FLOOR_RATIO` of it. The ratio's 95 % interval comes from the two
estimates behind it: the floor's variance has ``dof`` degrees of freedom (inf when the
sigmas are given or stated without dof), the held-out mean square about ``3 n`` (the
position components of the n held-out rows), so at the floor ``ratio^2 ~ F(3n, dof)``.
The held-out error is *measurably above* the floor when the interval's lower end is above
1: the lab keeps adding effects only then.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from scipy import stats

#: "at the noise floor" when held-out / floor is at most this (and at least its inverse)
AT_FLOOR_RATIO = 1.3
#: two-sided confidence of the intervals
CONFIDENCE = 0.95

KINDS = ("at floor", "above floor", "below floor", "no independent floor")


@dataclass(frozen=True)
class FloorCheck:
    """held-out / floor with its interval, and what it means.

    ratio : held-out RMS over the floor; interval : (lo, hi) 95 % interval of the ratio
    floor_interval_mm : (lo, hi) of the floor from its dof; dof : the floor's dof
    kind : one of :data:`KINDS`; measurably_above : the interval's lower end is above 1
    """

    ratio: float
    interval: tuple[float, float]
    floor_mm: float
    floor_interval_mm: tuple[float, float]
    dof: float
    kind: str
    measurably_above: bool

    @property
    def independent(self) -> bool:
        return self.kind != "no independent floor"

    def interval_words(self) -> str:
        lo, hi = self.interval
        dof = "exact sigmas" if math.isinf(self.dof) else f"floor dof {self.dof:.0f}"
        return f"95 % interval {lo:.2f}-{hi:.2f} ({dof})"

    def to_dict(self) -> dict:
        return {"ratio": self.ratio, "interval": list(self.interval), "kind": self.kind,
                "floor_interval_mm": list(self.floor_interval_mm),
                "dof": None if math.isinf(self.dof) else self.dof,
                "measurably_above": self.measurably_above}


def _f_quantiles(d1: float, d2: float) -> tuple[float, float]:
    a = (1.0 - CONFIDENCE) / 2.0
    if math.isinf(d2):
        return stats.chi2.ppf(a, d1) / d1, stats.chi2.ppf(1 - a, d1) / d1
    return stats.f.ppf(a, d1, d2), stats.f.ppf(1 - a, d1, d2)


def check_floor(heldout_mm: float, floor_mm: float, dof: float, independent: bool,
                n_rows: int) -> FloorCheck:
    """The floor check of a held-out RMS against a floor with ``dof`` (inf: exact)."""
    ratio = heldout_mm / floor_mm if floor_mm > 0 else math.inf
    lo_f, hi_f = _f_quantiles(3.0 * n_rows, dof)
    interval = (ratio / math.sqrt(hi_f), ratio / math.sqrt(lo_f))
    if math.isinf(dof):
        floor_iv = (floor_mm, floor_mm)
    else:
        a = (1.0 - CONFIDENCE) / 2.0
        floor_iv = (floor_mm * math.sqrt(dof / stats.chi2.ppf(1 - a, dof)),
                    floor_mm * math.sqrt(dof / stats.chi2.ppf(a, dof)))
    if not independent:
        kind = "no independent floor"
    elif ratio > AT_FLOOR_RATIO:
        kind = "above floor"
    elif ratio < 1.0 / AT_FLOOR_RATIO:
        kind = "below floor"
    else:
        kind = "at floor"
    return FloorCheck(float(ratio), (float(interval[0]), float(interval[1])), float(floor_mm),
                      (float(floor_iv[0]), float(floor_iv[1])), float(dof), kind,
                      bool(independent and interval[0] > 1.0))
