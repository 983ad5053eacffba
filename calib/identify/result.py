"""Result records of identification methods (frozen dataclasses, documented fields)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np


@dataclass(frozen=True)
class Iteration:
    """One iteration of an identification method.

    step_norm : ||dU_q||, Euclidean norm of the parameter step (mixed units, as the paper)
    pos_rms_mm : RMS position residual after the step
    rot_rms_rad : RMS rotation residual after the step
    cost : half the sum of squared whitened residuals after the step
    weights : method-specific weights (M1: w1, w2, w3), or () when not used
    damping : Levenberg-Marquardt damping used (0 for a plain Gauss-Newton step)
    elapsed_s : wall time since the method started
    accepted : whether the step was kept
    """

    step_norm: float
    pos_rms_mm: float
    rot_rms_rad: float
    cost: float
    weights: tuple = ()
    damping: float = 0.0
    elapsed_s: float = 0.0
    accepted: bool = True

    def to_dict(self) -> dict:
        d = asdict(self)
        d["weights"] = list(self.weights)
        return d


@dataclass(frozen=True)
class SolverResult:
    """What an identification method returns.

    params : estimate (P,) of the error parameters
    history : per-iteration records (the first is the start, step_norm 0)
    converged : whether the method's own stopping rule was met
    message : why it stopped, in words
    n_iter : number of iterations (accepted or not)
    elapsed_s : wall time
    first_step : estimate after one linear step (paper's "after one step"), if recorded
    """

    params: np.ndarray
    history: tuple[Iteration, ...]
    converged: bool
    message: str
    n_iter: int
    elapsed_s: float
    first_step: np.ndarray | None = None
    extra: dict = field(default_factory=dict)
