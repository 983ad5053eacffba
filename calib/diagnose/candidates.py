"""The candidates the lab tries: library effects (per joint and variant) and the probes.

A *candidate* is one bound effect instance plus the term it would become in the model
(merged with a term of the same effect already there: ``backlash:joints=6`` next to an
existing ``backlash:joints=2`` becomes ``backlash:joints=2+6``). A *probe* is an empirical
lookup table of one joint's angle error against one variable (every joint angle, and the
joint's own move from the previous configuration): probes are never suggested, they tell
where structure that no library effect explains sits.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from calib.effects import LIBRARY, Effect, Lookup, available_effects
from calib.effects.gravity import InertialModel
from calib.utils.errors import InputError

log = logging.getLogger(__name__)

#: registered effects the lab never proposes by itself
NOT_CANDIDATES = ("mdh", "chebyshev", "lookup")


@dataclass
class Candidate:
    """effect : bound instance on its own; term : what goes into the model (merged);
    name : effect name; joints : 1-based joints; kind : "library" or "probe";
    extra_dof : shape options estimated on this residual (counted in the test)."""

    effect: Effect
    term: Effect
    name: str
    joints: tuple
    kind: str = "library"
    extra_dof: int = 0
    variable: str = ""

    @property
    def key(self) -> tuple:
        return (self.name, self.joints, self.variable)


def default_effect_names() -> list[str]:
    """The library plus every registered user or plugin effect."""
    names = list(LIBRARY)
    names += [n for n in available_effects() if n not in names and n not in NOT_CANDIDATES]
    return names


def term_for(model, effect: Effect) -> Effect | None:
    """The model term ``effect`` becomes (merged with a same-label term), or None when the
    model already contains it or the two cannot be merged."""
    for t in model.effects:
        if t.label == effect.label:
            try:
                merged = t.merge(effect)
            except ValueError:
                return None
            return None if merged == t else merged
    return effect


def make_candidate(model, data, effect: Effect, kind="library", extra_dof=0, variable="") -> Candidate | None:
    """Bind ``effect`` to ``data`` and wrap it; None when it does not apply to these data."""
    robot = model.robot
    try:
        b = effect.bind(robot, data)
        b.check_data(data)
        if not b.parameters(robot):
            return None
        term = term_for(model, b)
        if term is None:
            return None
        term = term.bind(robot, data)
        joints = tuple(b.joints_of(robot))
    except (ValueError, TypeError, InputError) as e:
        log.debug("candidate %s skipped: %s", effect, e)
        return None
    return Candidate(b, term, b.name, joints, kind, max(extra_dof, int(getattr(b, "search_dof", 0))),
                     variable)


def library_candidates(model, data, names=None) -> list[Candidate]:
    """Every applicable candidate of the named effects (default: library + plugins)."""
    names = default_effect_names() if names is None else list(names)
    reg = available_effects()
    out = []
    for name in names:
        if name not in reg:
            raise InputError(f"unknown effect '{name}' (available: {', '.join(reg)})")
        cls = reg[name]
        try:
            insts = cls.candidates(model.robot, data)
        except Exception as e:  # a user's hook must not break the diagnosis
            log.warning("effect '%s': candidates() failed (%s); skipped", name, e)
            continue
        for e in insts:
            c = make_candidate(model, data, with_model_inertials(model, e))
            if c is not None:
                out.append(c)
    return out


def with_model_inertials(model, effect: Effect) -> Effect:
    """An effect driven by gravity torques with default inertials takes those of the model's
    gravity-driven term that has its own (fitted or given): friction growing with the load
    then uses the torques the gravity term found."""
    if not isinstance(effect, InertialModel) or effect.link_kg is not None or effect.com_mm is not None:
        return effect
    for t in sorted(model.effects, key=lambda t: t.name != "gravity"):
        if isinstance(t, InertialModel) and t.com_mm is not None:
            return effect._with(**t.inertial_options())
    return effect


def probe_candidates(model, data, n_knots: int = 8, n_hinges: int = 7) -> list[Candidate]:
    """Lookup-table probes: every joint's angle error against every joint angle and
    against its own move from the previous configuration (piecewise linear, ``n_knots``
    knots), and *hinges* in the joint's own angle (a change of slope at one of ``n_hinges``
    angles: a two-knot table, the kink of a cable slipping over an edge or a soft stop)."""
    k = model.robot.k
    out = []
    for j in range(1, k + 1):
        for v in [f"q{i}" for i in range(1, k + 1)] + [f"dq{j}"]:
            e = Lookup(joints=j, variable=v, n_knots=n_knots)
            c = make_candidate(model, data, e, kind="probe", variable=v)
            if c is not None:
                out.append(c)
        u = data.q_rad[:, j - 1]
        hi = float(u.max())
        for q0 in np.quantile(u, np.arange(1, n_hinges + 1) / (n_hinges + 1)):
            if q0 < hi:
                e = Lookup(joints=j, variable=f"q{j}", knots=(float(np.round(q0, 6)), hi), n_knots=2)
                c = make_candidate(model, data, e, kind="probe", extra_dof=1, variable=f"q{j}")
                if c is not None:
                    out.append(c)
    return out
