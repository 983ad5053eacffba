"""Identification: methods selectable by name, and the identifiability report.

Modules:

- ``bounds``: Sign-constrained parameters: an estimate the data would put below its
  physical bound is held there (active set);
- ``default``: The default identification method: scaled, rank-revealing Gauss-Newton with
  adaptive Levenberg-Marquardt damping;
- ``identifiability``: Identifiability of a model on a data set: rank, conditioning,
  inseparable combinations, and parameter standard deviations, from the column-scaled
  Jacobian;
- ``iteration``: What the identification methods' iterations share: the run log and the
  stopping tests;
- ``linalg``: Column-scaled, rank-revealing solves of the linearised least-squares
  problem;
- ``methods``: Registry of identification methods, selectable by name;
- ``misfit``: Is a row a gross error, or part of a smooth misfit the model does not have?;
- ``outliers``: The flagged rows of a robust identification, in words and in model.json;
- ``paper_methods``: The paper's identification methods and their baselines, selectable by
  name;
- ``pivot_test``: A significance test for pose errors that turn about a pivot, on a fitted
  model;
- ``pose_noise``: Correlated pose noise: the measured pose's error turns about a pivot point;
- ``preliminary``: The robust preliminary fit: which rows are grossly inconsistent with
  the others?;
- ``problem``: The weighted least-squares problem every identification method solves;
- ``reduce``: The identifiable reduction: leave out what the data cannot separate, in a
  stated order;
- ``result``: Result records of identification methods (frozen dataclasses, documented
  fields);
- ``robust``: Robust identification: one bad measurement must not ruin the model;
- ``rowstats``: Is a measurement row consistent with the model fitted to the other rows?
  Per-row statistics of a (weighted) fit, for the robust identification.

The imports of :mod:`.default` and :mod:`.paper_methods` register the built-in methods.
"""

from calib.identify import default, paper_methods  # noqa: F401  (register the built-in methods)
from calib.identify.identifiability import Identifiability, analyse
from calib.identify.methods import available_methods, get_method, register_method
from calib.identify.problem import DEFAULT_SIGMA_POS_MM, DEFAULT_SIGMA_ROT_RAD, Problem
from calib.identify.result import Iteration, SolverResult

__all__ = [
    "DEFAULT_SIGMA_POS_MM",
    "DEFAULT_SIGMA_ROT_RAD",
    "Identifiability",
    "Iteration",
    "Problem",
    "SolverResult",
    "analyse",
    "available_methods",
    "get_method",
    "register_method",
]
