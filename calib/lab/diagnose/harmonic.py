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

import numpy as np

from calib.effects.harmonic import Harmonic
from calib.lab.diagnose.linalg import standard_errors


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
