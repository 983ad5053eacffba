"""Step 0 of a diagnosis: outliers first.

A gross row (a flipped marker, a wrong configuration) is neither noise nor a missing
effect, but left in, it makes the residual look like one: a 20 mm row inflates the
residual-based noise, a flipped row looks like a hand-eye error. So the diagnosis screens
the rows the same way the identification does (:func:`calib.identify.robust.robust_solve`
with the default method, from the model's parameters; the sigmas count as independent where
the table has columns, they are given, or repeated configurations give them) and diagnoses
the other rows; the text names the outliers before anything else.
"""

from __future__ import annotations

import numpy as np

from calib.identify import Problem, get_method
from calib.identify.outliers import OutlierReport, outlier_report
from calib.identify.robust import robust_settings, robust_solve
from calib.lab.diagnose.noise import independent_noise


def screen_outliers(model, data, p0, sigma_pos_mm=None, sigma_rot_rad=None, calobj=None,
                    loss: str = "huber", threshold_sigma: float = 5.0):
    """``(report, keep (n,) bool, params)``: the flagged rows, the rows to diagnose, and
    the robust estimate on them (warm start of the diagnosis' own fit)."""
    noise = independent_noise(data, sigma_pos_mm, sigma_rot_rad)
    sp, sr = sigma_pos_mm, sigma_rot_rad
    if noise is not None and noise.source == "repeats":
        sp = noise.sigma_pos_mm
    if noise is not None and noise.rotation_source == "repeats":
        sr = noise.sigma_rot_rad
    settings = robust_settings(data, sp, sr, loss, threshold_sigma)
    fallback = (calobj.sigma_pos_mm, calobj.sigma_rot_rad) if calobj is not None else (None, None)
    problem = Problem(model, data, sp if sp is not None else fallback[0],
                      sr if sr is not None else fallback[1])
    outcome = robust_solve(problem, get_method("default"), p0, settings)
    report: OutlierReport = outlier_report(outcome, problem)
    keep = np.ones(data.n, bool)
    keep[report.excluded] = False
    return report, keep, outcome.result.params


def outlier_words(report: OutlierReport | None) -> str:
    """The diagnosis' first words about outliers ("" when no row was flagged)."""
    if report is None or not report.rows:
        return ""
    left_out = [r for r in report.rows if r.reason != "kept"]
    rows = left_out or list(report.rows)
    names = ", ".join(f"{r.config} (row {r.row + 1})" for r in rows[:6])
    more = f" and {len(rows) - 6} more" if len(rows) > 6 else ""
    be = "is an outlier" if len(rows) == 1 else "are outliers"
    what = ("left out of this diagnosis" if left_out else
            "kept in this diagnosis (loss linear): what follows may describe them, not the arm")
    word = "Row" if len(rows) == 1 else "Rows"
    return (f"{word} {names}{more} {be} ({what}; together they would move the predictions by "
            f"{report.shift_all_rms_mm:.3g} mm RMS): check those measurements (a flipped or "
            "misidentified marker, a wrong configuration) before reading what follows.")
