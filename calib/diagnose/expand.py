"""Candidates built from the first scores: joint sets, and shape options fitted to the residual.

Three kinds, all scored like every other candidate (and counted in the false-discovery
control):

- **joint sets**: when one effect is significant on several joints on its own (compliance
  of joints 2, 3 and 5, backlash of joints 4 and 6), the term on the best 2, 3, ... of
  them together (same options, ``joints=2+3+5``);
- **re-estimated shapes**: a term of the model with shape options (a gravity term whose
  inertials were estimated before another effect was modelled) has them moved by one
  Gauss-Newton step on the current residual; the candidate's columns are the shape
  directions (off the model's columns), and it replaces the term when it passes the
  held-out check;
- **fitted shapes**: an effect with :meth:`~calib.effects.Effect.shape_columns` (the link
  inertials of ``gravity``) has its shape options estimated from the residual by
  Gauss-Newton jointly with its parameters, from the best of its scanned variants (a
  variable projection: the parameters are linear, the options enter through the columns).
  The directions the fit used count as searched degrees of freedom in its test.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from calib.effects import Effect
from calib.lab.diagnose.candidates import Candidate, make_candidate
from calib.lab.diagnose.linalg import col_norms
from calib.lab.diagnose.scoring import RANK_TOL, score_block

log = logging.getLogger(__name__)

#: largest joint set proposed for one effect
MAX_SET = 8
#: joint sets only of effects with at most this many parameters per joint (a set of
#: payload terms, 25 parameters per joint on 12 joints, would cost more than it tells)
MAX_SET_PARAMS_PER_JOINT = 3
#: Gauss-Newton rounds of a shape fit
SHAPE_ROUNDS = 8
#: damping of a shape step, as a fraction of the largest singular value of the unit-norm
#: [parameters, shape] columns: directions the data determine less well move less, and
#: those below it count as not used
SHAPE_DAMPING = 3e-3
#: a shape round must remove at least this much more whitened sum of squares to go on
SHAPE_MIN_GAIN = 1.0


def expanded_candidates(model, data, scorer, results, log10_p_max: float) -> list:
    """``(candidate, score, whitened columns)`` of the joint sets and fitted shapes built from
    ``results`` (scored candidates, one per key, with ``.cand`` and ``.score``); only
    candidates at least as significant as ``log10_p_max`` seed them."""
    strong = [r for r in results if r.cand.kind == "library" and r.score.q > 0
              and r.score.log10_p <= log10_p_max]
    out = []
    for c in joint_sets(model, data, strong):
        (s, C), = scorer.score([c])
        out.append((c, s, C))
    seeds = _best_per_name([r for r in strong if _has_shape(r.cand)]
                           + [_Scored(c, s) for c, s, _ in out if _has_shape(c)])
    for r in seeds:
        try:
            fitted = fit_shape(model, data, scorer, r.cand, r.score)
        except (ValueError, np.linalg.LinAlgError) as e:
            log.debug("shape fit of %s failed: %s", r.cand.term.spec(), e)
            continue
        if fitted is not None:
            out.append(fitted)
    for c in reestimated_shapes(model, data, scorer):
        # a re-estimate lies by construction almost in the span of the term it adjusts:
        # only what it adds beyond the model counts, so its columns are given projected off
        # the model (the same tests, held-out errors and refit; absorption zero)
        C = scorer.proj.perp(scorer.columns([c])[0])
        out.append((c, score_block(C, C, scorer.r_perp, scorer.rss, scorer.dof), C))
    return out


def reestimated_shapes(model, data, scorer) -> list[Candidate]:
    """Candidates that move the shape options of the model's own terms by one Gauss-Newton
    step on the current residual (columns: the shape directions at the fitted parameters;
    term: the term with the moved options). Variable ``"shape"`` keeps them apart."""
    robot, f = model.robot, scorer.fit
    out = []
    for t in model.effects:
        if type(t).shape_columns is Effect.shape_columns:
            continue
        S = t.shape_columns(robot, f.p[model.slice_of(t.label)])
        if S is None:
            continue
        A, _ = scorer.factory.whitened([S])
        step, _ = damped_solve(scorer.proj.perp(A), scorer.r_perp)
        try:
            term = t.shape_step(robot, step).bind(robot, data)
        except ValueError as e:
            log.debug("shape step of %s failed: %s", t.spec(), e)
            continue
        if term != t:
            out.append(Candidate(S.retarget(term), term, t.name, tuple(t.joints_of(robot)),
                                 variable="shape"))
    return out


@dataclass
class _Scored:
    """A scored candidate (the fields of the engine's results this module reads)."""

    cand: Candidate
    score: object


def _has_shape(cand: Candidate) -> bool:
    return type(cand.effect).shape_columns is not Effect.shape_columns


def _best_per_name(results) -> list:
    best: dict = {}
    for r in results:
        if r.cand.name not in best or r.score.log10_p < best[r.cand.name].score.log10_p:
            best[r.cand.name] = r
    return list(best.values())


def joint_sets(model, data, strong) -> list[Candidate]:
    """Terms on the best 2, 3, ... joints of an effect significant on several single joints
    (same options otherwise), best joint first."""
    groups: dict = {}
    for r in sorted(strong, key=lambda x: x.score.log10_p):
        e = r.cand.effect
        if len(r.cand.joints) != 1 or "joints" not in e.get_params() or r.score.column_free.size > \
                MAX_SET_PARAMS_PER_JOINT:
            continue
        rest = {k: v for k, v in e.get_params().items() if k != "joints"}
        groups.setdefault((r.cand.name, repr(rest)), []).append(r)
    out = []
    for rs in groups.values():
        merged = rs[0].cand.effect
        for r in rs[1:MAX_SET]:
            try:
                merged = merged.merge(r.cand.effect)
            except ValueError:
                break
            c = make_candidate(model, data, merged)
            if c is not None:
                out.append(c)
    return out


def fit_shape(model, data, scorer, cand: Candidate, score):
    """Gauss-Newton fit of ``cand``'s shape options on the current residual, jointly with
    its parameters (first-order estimates from the score test). Returns ``(candidate,
    score, columns)`` of the fitted variant (its test counts the shape directions used),
    or None when the fit does not explain clearly more."""
    robot = model.robot
    cur, sc = cand, score
    used = 0
    for _ in range(SHAPE_ROUNDS):
        step, dof = _shape_step(scorer, cur, sc, robot)
        if step is None:
            break
        used = max(used, dof)
        moved = False
        for t in (1.0, 0.5, 0.25):
            c2 = make_candidate(model, data, cur.effect.shape_step(robot, t * step), cur.kind)
            if c2 is None:
                continue
            s2 = scorer.score_one(c2)
            if s2.ss > sc.ss + SHAPE_MIN_GAIN:
                cur, sc, moved = c2, s2, True
                break
        if not moved:
            break
    if cur is cand:
        return None
    final = make_candidate(model, data, cur.effect, cur.kind, extra_dof=used)
    (s, C), = scorer.score([final])
    return final, s, C


def _shape_step(scorer, cand: Candidate, sc, robot):
    """One Gauss-Newton step of the shape options and the number of shape directions it
    used: least squares of the residual the candidate leaves on its columns and its shape
    columns together (off the model's columns, truncated)."""
    S = cand.effect.shape_columns(robot, sc.coef)
    if S is None:
        return None, 0
    A, (sl_c, sl_s) = scorer.factory.whitened([cand.effect, S])
    Ap = scorer.proj.perp(A)
    x, used = damped_solve(Ap, scorer.r_perp - Ap[:, sl_c] @ sc.coef)
    return x[sl_s], max(used - sc.q, 0)


def damped_solve(A: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, int]:
    """Damped least squares ``A x ~= r`` on unit-norm columns (damping
    :data:`SHAPE_DAMPING` of the largest singular value) and the number of directions above
    the damping."""
    D = col_norms(A)
    U, s, Vt = np.linalg.svd(A / D, full_matrices=False)
    lam = SHAPE_DAMPING * s[0]
    x = (Vt.T @ ((U.T @ r) * s / (s**2 + lam**2))) / D
    return x, int(np.sum(s > max(lam, RANK_TOL)))
