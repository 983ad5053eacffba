"""Model selection on a second session: the lab's choice when within-session CV cannot judge.

    >>> from calib.lab.select import select_on_validation
    >>> sel = select_on_validation(robot, train, validation)      # doctest: +SKIP
    >>> print("\\n".join(sel.lines()))

With few configurations (the TIAGo's 37 postures against 33 geometric parameters) grouped
cross-validation within one session misjudges how many geometric parameters the data
support: every fold leaves out postures the fit needed. Another session of the same protocol
measures what matters to a user, the error on another day. This module chooses on it:

1. the rigid geometry level (``registration``, ``offsets``, ``full``) whose fit on the
   training table predicts the validation table best;
2. greedily, while one helps, the physical effect whose addition lowers the validation
   error most, among the candidates of :func:`default_candidates` (approach-direction
   backlash per joint, gravity compliance of the whole arm from the robot's link inertials,
   gravity compliance per joint, load-dependent friction per joint). A change is kept only when it lowers the
   per-configuration RMS of the validation session consistently: one-sided Wilcoxon
   signed-rank test over configurations, p below ``alpha`` (a rank test, because a few
   postures far off dominate a mean of squared errors; scipy.stats.wilcoxon).

Every model is fitted on the training table only; the validation table chooses, so its
error after selection is optimistic (a third session tells the honest figure). It is the
product (the lab's selection rule), so it is written here rather than taken from a library.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import wilcoxon

from calib.calibration import Calibration, build_model, calibrate
from calib.geometry_levels import GEOMETRY_LEVELS
from calib.utils.errors import ElastocalError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SelectionStep:
    """One accepted change.

    change : "geometry=<level>" at step 0, else the candidate spec added
    effects : the model's effect specs (candidates of one effect merged); geometry : the rigid level
    n_params : parameters of the model; fit_rms_mm : position RMS on the training table
    validation_rms_mm : position RMS on the validation table (all rows)
    gain_mm : drop of the validation RMS against the previous step (0 at step 0)
    gain_p : one-sided Wilcoxon signed-rank p-value of that drop, paired over the
        validation configurations (1 at step 0)
    words : the added effect's parameters in words (value +- 1-sigma, unit)
    """

    change: str
    effects: tuple[str, ...]
    geometry: str
    n_params: int
    fit_rms_mm: float
    validation_rms_mm: float
    gain_mm: float = 0.0
    gain_p: float = 1.0
    words: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        return {"change": self.change, "effects": list(self.effects), "geometry": self.geometry,
                "n_params": self.n_params, "fit_rms_mm": self.fit_rms_mm,
                "validation_rms_mm": self.validation_rms_mm, "gain_mm": self.gain_mm,
                "gain_p": self.gain_p, "words": list(self.words)}


@dataclass
class ValidationSelection:
    """What :func:`select_on_validation` chose: the steps, the final calibration, the
    candidates tried at the last step (spec -> validation RMS, mm) and why it stopped."""

    steps: list[SelectionStep]
    final: Calibration
    stop_reason: str
    last_tried: dict = field(default_factory=dict)
    chebyshev: bool = False

    @property
    def spec(self) -> str:
        """The chosen model as ``calibrate`` options:
        ``--geometry G [--no-chebyshev] [--effects A,B]``."""
        s = self.steps[-1]
        return (f"--geometry {s.geometry}" + ("" if self.chebyshev else " --no-chebyshev")
                + (f" --effects {','.join(s.effects)}" if s.effects else ""))

    def to_dict(self) -> dict:
        return {"steps": [s.to_dict() for s in self.steps], "stop_reason": self.stop_reason,
                "chosen": self.spec, "last_tried_validation_rms_mm": self.last_tried}

    def lines(self) -> list[str]:
        out = []
        for i, s in enumerate(self.steps):
            gain = f", {s.gain_mm:.3f} mm better (p {s.gain_p:.1e})" if i else ""
            out.append(f"step {i}: {s.change:<28s} {s.n_params:3d} parameters, training "
                       f"{s.fit_rms_mm:.3f} mm, validation {s.validation_rms_mm:.3f} mm{gain}")
            out += [f"    {w}" for w in s.words]
        out.append(f"stopped: {self.stop_reason}")
        return out


def default_candidates(robot) -> list[str]:
    """Physical effects real arms need, few parameters each: approach-direction backlash
    per joint (from the row order), gravity compliance of every joint from the robot's link
    inertials (or the effect's default inertials), gravity compliance per joint, and
    load-dependent friction per joint (lost motion against the approach direction that grows
    with the joint's gravity torque: play in a drive that the load presses shut)."""
    joints = range(1, robot.k + 1)
    return ([f"backlash:joints={j}" for j in joints] + ["gravity"]
            + [f"gravity:joints={j}" for j in joints]
            + [f"load-friction:joints={j}" for j in joints])


def select_on_validation(robot, poses, validation, *, geometry_levels=GEOMETRY_LEVELS,
                         candidates=None, start_effects=(), max_steps: int = 4, alpha: float = 0.01,
                         chebyshev: bool = False, order: int = 2, **fit_options) -> ValidationSelection:
    """Choose geometry level and effects by the error on ``validation`` (another session).

    Parameters
    ----------
    robot : Robot; poses : training PoseTable (points and/or poses); validation : PoseTable
        of another session (same robot, same tool points, no re-registration)
    geometry_levels : the rigid levels to choose from; candidates : effect specs to try
        (default :func:`default_candidates`); start_effects : specs every model has
        (the user's ``--effects``); max_steps : at most this many effects added
    alpha : a change must lower the per-configuration validation RMS with a one-sided
        Wilcoxon signed-rank p-value below alpha
    chebyshev, order : whether every model has the Chebyshev joint-angle term (of ``order``)
    fit_options : passed to :func:`calib.calibration.calibrate` (``loss``, ...)
    """
    candidates = list(candidates) if candidates is not None else default_candidates(robot)
    start, fixed = None, tuple(start_effects)
    shape = {"chebyshev": chebyshev, "order": order}
    for level in geometry_levels:
        trial = _fit(robot, poses, validation, level, fixed, shape, fit_options)
        if trial is not None and (start is None or trial[1].mean() < start[1].mean()):
            start = trial
    if start is None:
        raise ElastocalError("no geometry level could be fitted on the training table")
    cal, e2, level = start[0], start[1], start[2]
    steps = [_record(f"geometry={level}", fixed, level, cal, e2, poses)]
    stop, tried = f"step limit ({max_steps}) reached", {}
    while len(steps) <= max_steps:
        best, tried = None, {}
        for spec in candidates:
            effects = with_candidate(steps[-1].effects, spec)
            if effects is None:
                continue
            trial = _fit(robot, poses, validation, level, effects, shape, fit_options)
            if trial is None:
                continue
            tried[spec] = float(np.sqrt(trial[1].mean()))
            if best is None or trial[1].mean() < best[1].mean():
                best = trial + (spec, effects)
        if best is None:
            stop = "no candidate could be fitted (see the log)"
            break
        gain_p = paired_p(e2, best[1])
        if not gain_p < alpha:
            stop = (f"no candidate lowers the validation error significantly (best: {best[3]}, "
                    f"{np.sqrt(best[1].mean()):.3f} mm, p {gain_p:.2g} >= {alpha:g})")
            break
        prev = steps[-1].validation_rms_mm
        cal, e2 = best[0], best[1]
        steps.append(_record(best[3], best[4], level, cal, e2, poses,
                             gain_mm=prev - float(np.sqrt(e2.mean())), gain_p=gain_p))
    return ValidationSelection(steps=steps, final=cal, stop_reason=stop, last_tried=tried,
                               chebyshev=chebyshev)


def with_candidate(effects: tuple[str, ...], spec: str) -> tuple[str, ...] | None:
    """``effects`` with candidate ``spec`` added: a new term, or its joints merged into the
    term of the same effect (``backlash:joints=7`` + ``backlash:joints=4`` ->
    ``backlash:joints=4+7``; ``gravity`` replaces ``gravity:joints=7``); None when the model
    has it already (the same joints, or the term covers every joint)."""
    name, joints = _name_joints(spec)
    out = list(effects)
    for i, e in enumerate(effects):
        e_name, e_joints = _name_joints(e)
        if e_name != name:
            continue
        if e_joints is None or (joints is not None and set(joints) <= set(e_joints)):
            return None
        if e.count(":") > 1:  # other options: leave that term alone
            return None
        if joints is None:  # the candidate covers every joint
            out[i] = spec
            return tuple(out)
        merged = sorted(set(e_joints) | set(joints), key=int)
        out[i] = f"{name}:joints={'+'.join(merged)}"
        return tuple(out)
    return tuple(out) + (spec,)


def _name_joints(spec: str) -> tuple[str, list[str] | None]:
    parts = spec.split(":")
    joints = [p.split("=", 1)[1].split("+") for p in parts[1:] if p.startswith("joints=")]
    return parts[0], (joints[0] if joints else None)


def _fit(robot, poses, validation, level, effects, shape, fit_options):
    """(calibration, per-configuration mean squared validation error (mm^2), level), or
    None when the model cannot be fitted (logged)."""
    try:
        model = build_model(robot, ",".join(effects) or None, geometry=level, data=poses, **shape)
        cal = calibrate(robot, poses, model=model, reduce=True, **fit_options)
    except (ElastocalError, ValueError) as e:
        log.debug("could not fit geometry=%s effects=%s: %s", level, ",".join(effects), e)
        return None
    return cal, per_configuration_mse(cal, validation), level


def per_configuration_mse(cal, table) -> np.ndarray:
    """Mean squared position error (mm^2) of each configuration of ``table`` (rows of a
    configuration pooled: its points), shape (n_configurations,)."""
    e2 = np.sum(cal.residuals(table)[:, :3] ** 2, axis=1)
    ids, inverse = np.unique(np.asarray(table.config), return_inverse=True)
    return np.bincount(inverse, weights=e2) / np.bincount(inverse)


def paired_p(before_mse: np.ndarray, after_mse: np.ndarray) -> float:
    """One-sided p-value that the per-configuration RMS fell from ``before_mse`` to
    ``after_mse`` (mm^2 each, paired over configurations): Wilcoxon signed-rank test; 1
    when nothing changed."""
    d = np.sqrt(before_mse) - np.sqrt(after_mse)
    if not np.any(d != 0):
        return 1.0
    return float(wilcoxon(d, alternative="greater").pvalue)


def _record(change, effects, level, cal, e2, poses, gain_mm=0.0, gain_p=1.0) -> SelectionStep:
    fit = float(np.sqrt(np.mean(np.sum(cal.residuals(poses)[:, :3] ** 2, axis=1))))
    return SelectionStep(change=change, effects=tuple(effects), geometry=level,
                         n_params=cal.model.n_params, fit_rms_mm=fit,
                         validation_rms_mm=float(np.sqrt(e2.mean())), gain_mm=gain_mm,
                         gain_p=gain_p, words=effect_words(cal, change))


def effect_words(cal, spec: str) -> tuple[str, ...]:
    """The parameters of the effect added by ``spec`` in words: which joint, size and
    standard error (1-sigma from the identification), e.g. ``backlash on joint 7 (arm_6_joint):
    offset 0.0123 rad +- 0.0011 rad (11.2 sigma)``."""
    name = spec.split(":")[0]
    std = cal.identifiability.std if cal.identifiability else np.full(cal.params.size, np.nan)
    names = getattr(cal.robot, "joint_names", None)
    out = []
    for i, p in enumerate(cal.model.params):
        if not p.name.startswith(name + "."):
            continue
        if spec.split(":")[1:] and not _same_joints(p.name, spec):
            continue
        where = _joint_words(p.name, names)
        sig = abs(cal.params[i]) / std[i] if std[i] > 0 else np.inf
        out.append(f"{name} {where}: {p.name.split('.')[-1]} {cal.params[i]:.4g} +- {std[i]:.2g} "
                   f"{p.unit} ({sig:.1f} sigma)")
    return tuple(out)


def _same_joints(param_name: str, spec: str) -> bool:
    """Whether parameter ``param_name`` belongs to the joints named in ``spec``."""
    joints = [o.split("=")[1].split("+") for o in spec.split(":")[1:] if o.startswith("joints=")]
    part = param_name.split(".")[1] if param_name.count(".") >= 2 else ""
    return not joints or not part.startswith("j") or part[1:] in joints[0]


def _joint_words(param_name: str, joint_names) -> str:
    part = param_name.split(".")[1] if param_name.count(".") >= 2 else ""
    if part.startswith("j") and part[1:].isdigit():
        j = int(part[1:])
        label = f" ({joint_names[j - 1]})" if joint_names and j <= len(joint_names) else ""
        return f"on joint {j}{label}"
    return "of the whole arm"
