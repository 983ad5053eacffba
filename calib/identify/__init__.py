"""Identification: methods selectable by name, and the identifiability report."""

from .identifiability import Identifiability, analyse
from .methods import available_methods, get_method, register_method
from .problem import DEFAULT_SIGMA_POS_MM, DEFAULT_SIGMA_ROT_RAD, Problem
from .result import Iteration, SolverResult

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
