"""The model lab's diagnosis: residual views, candidate ranking, noise floor, verdict.

    >>> from calib.lab.diagnose import diagnose
    >>> d = diagnose(calibration, poses)      # doctest: +SKIP
    >>> print(d.table())

Modules: linalg (whitened problem, projector, warm-started fit), columns (candidate
Jacobian columns), scoring (score tests, absorption, Benjamini-Hochberg), noise (sigma
estimates), crossval (grouped folds, linear cross-validation, noise floor), candidates
(library candidates and lookup probes), expand (joint sets and shape options fitted to the
residual, physical inertials), harmonic (the harmonic number as a fitted option, its
profile), screen (step 0: outliers first), engine (the diagnosis), text (words and JSON),
views (residual plots for the report folder).
"""

from calib.lab.diagnose.engine import Diagnosis, Result, diagnose, extend_model

__all__ = ["Diagnosis", "Result", "diagnose", "extend_model"]
