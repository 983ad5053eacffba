"""Identification: methods selectable by name, and the identifiability report.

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
