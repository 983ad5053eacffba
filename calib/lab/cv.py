"""Stable model choice on small sets: repeated grouped cross-validation, one-standard-error rule.

    >>> from calib.lab.cv import select_by_cv
    >>> sel = select_by_cv(robot, poses)                        # doctest: +SKIP
    >>> print("\\n".join(sel.lines()))

With 30 to 60 configurations a single 5-fold split decides by chance: the TALOS chain's five
row folds chose five different models, and the chosen ones predicted no better than plain
full geometry. Here every model is scored by ``repeats`` x ``folds`` grouped
cross-validation (the rows of one configuration stay together; the same seeded splits for
every model, so the comparisons are paired) with a real refit per fold (warm-started from
the full-data fit, plain least squares so that every model sees the same rows), and

1. the rigid geometry level is the simplest (fewest parameters) whose CV error is within
   one standard error of the best level's (the one-standard-error rule);
2. greedily, the change with the lowest CV error (an effect added, or the current effects
   on another geometry level: a level that looked worst without the effects may be best
   with them) is made only when the current model is *not* within one standard error of
   it; a level with fewer parameters within one standard error of the current model is
   taken too (the simpler of two equally good models); otherwise the lab stops.

"Within one standard error" compares paired figures: every model is scored on the same
splits, so the standard error is that of the fold-by-fold difference (:func:`paired_se_mm`),
not of either model's error alone (which carries the folds' common spread).

So the chosen model's CV error is below its starting model's by more than a standard error
at every step that adds parameters: the lab does not return a model measurably worse than where it started.
Each choice also records how often each model wins fold by fold (the lowest held-out
error of that fold, over every fold of every repeat): a choice that wins 3 folds of 10 is
not a stable one, and the report says so.

The CV error is the mean over folds and repeats of each fold's held-out position RMS (mm;
a mean of RMS rather than the pooled RMS, so that one fold that extrapolates badly weighs
as one fold); its standard error is the spread of the fold RMS within a repeat over
sqrt(folds), averaged over repeats (repeats share data, so they do not shrink it).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, fields

import numpy as np
from scipy import stats

from calib.calibration import build_model, calibrate
from calib.geometry_levels import GEOMETRY_LEVELS
from calib.tables.posetable import PoseTable
from calib.utils.errors import ElastocalError

log = logging.getLogger(__name__)

#: iterations of the warm-started refits (folds, screening): from the full-data fit (or the
#: current model's, the new parameters at zero) a few Gauss-Newton steps reach the optimum
QUICK_ITER = 4

#: the widest model label of a score line (the rest of the line takes 55 characters, so a
#: line stays within 160); a longer label ends in "..." and its whole spec is in lab.json
LABEL_COLUMN = 100


@dataclass(frozen=True)
class _SessionOrder(PoseTable):
    """A pose table whose rows keep the session's visiting order: a subset's approach
    directions (backlash, friction) are those of the whole session, not of its own rows."""

    def previous_commands(self) -> np.ndarray:
        return self.extra["_previous_q"]


def keep_session_order(table: PoseTable) -> PoseTable:
    prev = table.previous_commands()
    kw = {f.name: getattr(table, f.name) for f in fields(table)}
    kw["extra"] = {**table.extra, "_previous_q": prev}
    return _SessionOrder(**kw)


def config_folds(table: PoseTable, n_folds: int, repeats: int, seed: int) -> list[list[np.ndarray]]:
    """Held-out row indices per repeat and fold; a configuration's rows (same ``seq``) stay
    together; repeat r deals the configurations with ``default_rng(seed + r)``."""
    _, group = np.unique(table.seq, return_inverse=True)
    n_groups = int(group.max()) + 1
    k = int(max(2, min(n_folds, n_groups)))
    out = []
    for r in range(repeats):
        perm = np.random.default_rng(seed + r).permutation(n_groups)
        fold_of = np.empty(n_groups, dtype=int)
        fold_of[perm] = np.arange(n_groups) % k
        out.append([np.flatnonzero(fold_of[group] == f) for f in range(k)])
    return out


@dataclass(frozen=True)
class CVScore:
    """One model's repeated cross-validation.

    geometry : rigid level; effects : effect specs; n_params : parameters (full-data fit)
    fold_mse_mm2 : (repeats, folds) mean squared held-out position error of each fold (mm^2)
    fit_rms_mm : in-sample position RMS of the full-data fit (mm)
    """

    geometry: str
    effects: tuple[str, ...]
    n_params: int
    fold_mse_mm2: np.ndarray
    fit_rms_mm: float

    @property
    def fold_rms_mm(self) -> np.ndarray:
        """(repeats, folds) held-out position RMS of each fold (mm)."""
        return np.sqrt(self.fold_mse_mm2)

    @property
    def cv_rms_mm(self) -> float:
        """The CV error: mean of the folds' held-out RMS (mm)."""
        return float(np.mean(self.fold_rms_mm))

    @property
    def pooled_rms_mm(self) -> float:
        """sqrt of the mean fold MSE (mm): the pooled held-out RMS."""
        return float(np.sqrt(np.mean(self.fold_mse_mm2)))

    @property
    def se_mm(self) -> float:
        """Standard error of :attr:`cv_rms_mm` (mm; module docstring)."""
        f = self.fold_rms_mm
        return float(np.mean(np.std(f, axis=1, ddof=1))) / np.sqrt(f.shape[1])

    @property
    def label(self) -> str:
        return model_label(self.geometry, self.effects)

    def to_dict(self) -> dict:
        return {"geometry": self.geometry, "effects": list(self.effects), "n_params": self.n_params,
                "cv_rms_mm": self.cv_rms_mm, "se_mm": self.se_mm, "pooled_rms_mm": self.pooled_rms_mm,
                "fit_rms_mm": self.fit_rms_mm,
                "fold_rms_mm": np.sqrt(self.fold_mse_mm2).tolist()}


def model_label(geometry: str, effects) -> str:
    """``full + gravity + load-friction:joints=7``: short names only."""
    from calib.effects.spec_text import short_spec

    return " + ".join([geometry] + [short_spec(e, max_chars=80) for e in effects])


@dataclass(frozen=True)
class CVChoice:
    """One decision: the models compared, the one kept, and fold-by-fold win shares.

    kind : "geometry" or "effect"; scores : the models compared (the current one first for
    an effect step); chosen : index into ``scores``; wins : label -> share of the
    repeats x folds in which that model had the lowest held-out error
    """

    kind: str
    scores: tuple[CVScore, ...]
    chosen: int
    wins: dict
    reason: str
    keys: tuple[str, ...] = ()

    def key(self, i: int) -> str:
        """The name of model ``i`` in :attr:`wins` (the change it makes, "(none)": keep)."""
        return self.keys[i] if self.keys else self.scores[i].label

    def to_dict(self) -> dict:
        return {"kind": self.kind, "chosen": self.scores[self.chosen].label, "reason": self.reason,
                "fold_wins": self.wins,
                "models": [{"change": self.key(i), **s.to_dict()} for i, s in enumerate(self.scores)]}


@dataclass
class CVSelection:
    """What :func:`select_by_cv` chose: the decisions in order, the final calibration (full
    data, plain least squares) and the CV settings."""

    choices: list[CVChoice]
    final: object
    repeats: int
    n_folds: int
    seed: int
    chebyshev: bool = False
    screened: dict = field(default_factory=dict)

    @property
    def start(self) -> CVScore:
        return self.choices[0].scores[self.choices[0].chosen]

    @property
    def chosen(self) -> CVScore:
        c = self.choices[-1]
        return c.scores[c.chosen]

    @property
    def spec(self) -> str:
        """The chosen model as ``calibrate`` options (short; lab.json has the same)."""
        s = self.chosen
        return (f"--geometry {s.geometry}" + ("" if self.chebyshev else " --no-chebyshev")
                + (f" --effects {','.join(s.effects)}" if s.effects else ""))

    def effect_frequencies(self) -> dict:
        """Effect -> share of folds x repeats in which it was the best addition at the step
        where it was added (or, for a candidate never added, its best share at any step)."""
        out: dict = {}
        for c in self.choices:
            if c.kind != "effect":
                continue
            for label, share in c.wins.items():
                if label != "(none)":
                    out[label] = max(out.get(label, 0.0), share)
        return dict(sorted(out.items(), key=lambda kv: -kv[1]))

    def to_dict(self) -> dict:
        return {"method": f"repeated grouped cross-validation, {self.repeats} x {self.n_folds} folds, "
                          f"seed {self.seed}, one-standard-error rule",
                "start": self.start.to_dict(), "chosen": self.chosen.to_dict(),
                "calibrate_options": self.spec, "effect_fold_wins": self.effect_frequencies(),
                "screened_p_values": self.screened, "choices": [c.to_dict() for c in self.choices]}

    def lines(self) -> list[str]:
        """Console/markdown lines, each well under 160 characters."""
        out = [f"repeated cross-validation: {self.repeats} x {self.n_folds} folds (seed {self.seed}), "
               "one-standard-error rule"]
        for c in self.choices:
            cur = c.scores[c.chosen]
            out.append(f"{c.kind} step: kept {cut_label(cur.label, 70)} ({c.reason})")
            order = sorted(range(len(c.scores)), key=lambda i: c.scores[i].cv_rms_mm)[:6]
            width = min(LABEL_COLUMN, max(len(c.scores[i].label) for i in order))
            for i in order:
                s, share = c.scores[i], c.wins.get(c.key(i), 0.0)
                mark = "*" if i == c.chosen else " "
                out.append(f"  {mark} {cut_label(s.label, width):<{width}s} {s.n_params:3d} par  CV "
                           f"{s.cv_rms_mm:7.3f} +- {s.se_mm:.3f} mm  best in {100 * share:3.0f} % of folds")
        ch, st = self.chosen, self.start
        out.append(f"chosen: {cut_label(ch.label, 90)}; CV {ch.cv_rms_mm:.3f} mm against "
                   f"{st.cv_rms_mm:.3f} mm for the starting model")
        return out


def cut_label(text: str, width: int) -> str:
    """``text``, or its first ``width - 3`` characters and "..." when it is longer."""
    return text if len(text) <= width else text[: width - 3] + "..."


def _fit_full(robot, poses, geometry, effects, shape, fit_options, prev=None):
    """Full-data fit (reduced to what the data determine), warm-started from ``prev``."""
    from calib.identify.reduce import reduce_model

    model = build_model(robot, ",".join(effects) or None, geometry=geometry, data=poses, **shape)
    model = reduce_model(model, poses)[0]
    x0 = model.expand(prev.params, prev.model) if prev is not None else None
    return calibrate(robot, poses, model=model, x0=x0, **fit_options)


def _score(robot, poses, cal, geometry, effects, folds, fit_options) -> CVScore:
    """CV score of the model of ``cal``: one warm-started refit per fold."""
    mse = np.empty((len(folds), len(folds[0])))
    for r, split in enumerate(folds):
        for f, test in enumerate(split):
            train = np.setdiff1d(np.arange(poses.n), test)
            try:
                c = calibrate(robot, poses.subset(train), model=cal.model, x0=cal.params, **fit_options)
                p = c.params
            except (ElastocalError, ValueError, np.linalg.LinAlgError) as e:
                log.debug("fold fit failed (%s): %s", model_label(geometry, effects), e)
                p = cal.params
            e2 = np.sum(cal.model.residuals(p, poses.subset(test))[:, :3] ** 2, axis=1)
            mse[r, f] = float(np.mean(e2))
    fit = float(np.sqrt(np.mean(np.sum(cal.residuals(poses)[:, :3] ** 2, axis=1))))
    return CVScore(geometry=geometry, effects=tuple(effects), n_params=cal.model.n_params,
                   fold_mse_mm2=mse, fit_rms_mm=fit)


def _wins(scores, labels) -> dict:
    """Share of folds in which each model has the lowest held-out MSE."""
    stack = np.stack([s.fold_mse_mm2.ravel() for s in scores])
    best = np.argmin(stack, axis=0)
    return {lab: float(np.mean(best == i)) for i, lab in enumerate(labels)}


def paired_se_mm(a: CVScore, b: CVScore) -> float:
    """Standard error (mm) of ``a.cv_rms_mm - b.cv_rms_mm``: the spread of the fold-by-fold
    RMS differences within a repeat over sqrt(folds), averaged over repeats (both models
    are scored on the same splits)."""
    d = a.fold_rms_mm - b.fold_rms_mm
    return float(np.mean(np.std(d, axis=1, ddof=1))) / np.sqrt(d.shape[1])


def within_one_se(a: CVScore, b: CVScore) -> bool:
    """Whether ``a``'s CV error is at most one (paired) standard error above ``b``'s."""
    return a.cv_rms_mm <= b.cv_rms_mm + paired_se_mm(a, b)


def _one_se_geometry(scores: list[CVScore]) -> tuple[int, str]:
    best = int(np.argmin([s.cv_rms_mm for s in scores]))
    ok = [i for i, s in enumerate(scores) if within_one_se(s, scores[best])]
    pick = min(ok, key=lambda i: (scores[i].n_params, scores[i].cv_rms_mm))
    why = (f"lowest CV error, {scores[best].cv_rms_mm:.3f} mm" if pick == best else
           f"simplest within one SE of {scores[best].label} ({scores[best].cv_rms_mm:.3f} mm, "
           f"SE of the difference {paired_se_mm(scores[pick], scores[best]):.3f} mm)")
    return pick, why


def _screen(robot, poses, cur, cal, candidates, shape, fit_options, keep: int):
    """Full-data fits of every candidate added to ``cur``; the ``keep`` best by the F-test
    p-value of their in-sample drop (position residual). Returns [(effects, cal)], {spec: p}."""
    rss0 = float(np.sum(cal.residuals(poses)[:, :3] ** 2))
    n_obs = int(poses.observed.sum())  # a ranking only: position RSS, all measured components
    trials, pvals = [], {}
    for spec in candidates:
        effects = _with(cur.effects, spec)
        if effects is None:
            continue
        try:
            c = _fit_full(robot, poses, cur.geometry, effects, shape, fit_options, prev=cal)
        except (ElastocalError, ValueError, np.linalg.LinAlgError) as e:
            log.debug("could not fit %s: %s", spec, e)
            continue
        q = c.model.n_params - cal.model.n_params
        rss1 = float(np.sum(c.residuals(poses)[:, :3] ** 2))
        dof = max(n_obs - c.model.n_params, 1)
        if q <= 0 or rss1 >= rss0:
            continue
        p = float(stats.f.sf((rss0 - rss1) / q / (rss1 / dof), q, dof))
        pvals[spec] = p
        trials.append((p, spec, effects, c))
    trials.sort(key=lambda t: t[0])
    return [(t[2], t[3], t[1], cur.geometry) for t in trials[:keep]], pvals


def _simpler_levels(cur: CVScore, levels) -> bool:
    return any(lv != cur.geometry for lv in levels)


def _level_moves(robot, poses, cur, cal, levels, shape, fit_options):
    """The current effects on every other geometry level: [(effects, cal, change, level)]."""
    out = []
    for level in levels:
        if level == cur.geometry:
            continue
        try:
            c = _fit_full(robot, poses, level, cur.effects, shape, fit_options)
        except (ElastocalError, ValueError, np.linalg.LinAlgError) as e:
            log.debug("could not fit geometry=%s: %s", level, e)
            continue
        out.append((cur.effects, c, f"geometry={level}", level))
    return out


def _move(cur: CVScore, scores: list[CVScore], keys) -> tuple[int | None, str]:
    """The one-standard-error rule between the current model and its neighbours: the best
    neighbour is taken when the current model is not within one SE of it; a neighbour with
    fewer parameters is taken when it is within one SE of the current model's error (the
    simpler of two equally good models). None: keep the current model."""
    b = int(np.argmin([s.cv_rms_mm for s in scores]))
    best = scores[b]
    se = paired_se_mm(cur, best)
    if not within_one_se(cur, best):
        return b, (f"{keys[b]}: {cur.cv_rms_mm:.3f} -> {best.cv_rms_mm:.3f} mm, more than one SE "
                   f"({se:.3f} mm) better")
    simpler = [i for i, s in enumerate(scores) if s.n_params < cur.n_params
               and within_one_se(s, cur) and keys[i].startswith("geometry=")]
    if simpler:
        i = min(simpler, key=lambda i: (scores[i].n_params, scores[i].cv_rms_mm))
        return i, (f"{keys[i]}: simpler, {scores[i].cv_rms_mm:.3f} mm within one SE of "
                   f"{cur.cv_rms_mm:.3f} mm")
    if best.cv_rms_mm >= cur.cv_rms_mm:
        return None, f"no change lowers the CV error (best: {keys[b]}, {best.cv_rms_mm:.3f} mm): kept"
    return None, (f"best change {keys[b]} {best.cv_rms_mm:.3f} mm is within one SE ({se:.3f} mm) "
                  f"of {cur.cv_rms_mm:.3f} mm: kept")


def _with(effects, spec):
    from calib.lab.select import with_candidate

    return with_candidate(tuple(effects), spec)


def select_by_cv(robot, poses, *, geometry_levels=GEOMETRY_LEVELS, candidates=None, start_effects=(),
                 max_steps: int = 4, repeats: int = 3, n_folds: int = 5, seed: int = 0, screen: int = 4,
                 chebyshev: bool = False, order: int = 2, **fit_options) -> CVSelection:
    """Choose the geometry level and the added effects by repeated grouped CV + 1-SE rule.

    Parameters
    ----------
    robot : Robot; poses : PoseTable (points and/or poses)
    geometry_levels : rigid levels to choose from (one level: fixed)
    candidates : effect specs to try (default :func:`calib.lab.select.default_candidates`)
    start_effects : specs every model has; max_steps : at most this many effects added
    repeats, n_folds, seed : the CV (deterministic for a fixed seed)
    screen : per step, only the ``screen`` candidates with the smallest in-sample F-test
        p-value are cross-validated (each CV costs repeats x folds refits)
    chebyshev, order : the Chebyshev joint-angle term of every model
    fit_options : passed to :func:`calib.calibration.calibrate`; the default loss here is
        plain least squares (a robust loss would leave out different rows per model)
    """
    from calib.lab.select import default_candidates

    fit_options = {"loss": "linear", **fit_options}
    quick = {**fit_options, "max_iter": QUICK_ITER}
    poses = keep_session_order(poses)
    candidates = list(candidates) if candidates is not None else default_candidates(robot)
    shape = {"chebyshev": chebyshev, "order": order}
    folds = config_folds(poses, n_folds, repeats, seed)
    fixed = tuple(start_effects)
    fits, scores = [], []
    for level in geometry_levels:
        try:
            cal = _fit_full(robot, poses, level, fixed, shape, fit_options)
        except (ElastocalError, ValueError, np.linalg.LinAlgError) as e:
            log.debug("could not fit geometry=%s: %s", level, e)
            continue
        fits.append(cal)
        scores.append(_score(robot, poses, cal, level, fixed, folds, quick))
    if not scores:
        raise ElastocalError("no geometry level could be fitted")
    pick, why = _one_se_geometry(scores)
    labels = tuple(s.label for s in scores)
    choices = [CVChoice("geometry", tuple(scores), pick, _wins(scores, labels), why, labels)]
    cal, cur = fits[pick], scores[pick]
    screened: dict = {}
    for _ in range(max_steps + len(geometry_levels)):
        if len(cur.effects) - len(fixed) >= max_steps and not _simpler_levels(cur, geometry_levels):
            break
        trials, pvals = ([], {}) if len(cur.effects) - len(fixed) >= max_steps else _screen(
            robot, poses, cur, cal, candidates, shape, quick, screen)
        screened.update({f"{cur.label} + {k}": v for k, v in pvals.items()})
        trials += _level_moves(robot, poses, cur, cal, geometry_levels, shape, fit_options)
        if not trials:
            choices.append(CVChoice("effect", (cur,), 0, {"(none)": 1.0}, "no candidate improves the fit",
                                    ("(none)",)))
            break
        sc = [_score(robot, poses, c, c_level, eff, folds, quick) for eff, c, _, c_level in trials]
        keys = ("(none)",) + tuple(t[2] for t in trials)
        allsc = [cur] + sc
        wins = _wins(allsc, keys)
        b, why = _move(cur, sc, keys[1:])
        choices.append(CVChoice("effect", tuple(allsc), 0 if b is None else b + 1, wins, why, keys))
        if b is None:
            break
        cal, cur = trials[b][1], sc[b]
    cal = calibrate(robot, poses, model=cal.model, x0=cal.params, **fit_options)
    return CVSelection(choices=choices, final=cal, repeats=repeats, n_folds=len(folds[0]), seed=seed,
                       chebyshev=chebyshev, screened=screened)


#: sets of at most this many configurations are small: the lab's diagnosis loop checks its
#: final model against its start by repeated cross-validation (:func:`not_worse_than_start`)
SMALL_SET = 80


def not_worse_than_start(robot, poses, start, final, *, repeats: int = 3, n_folds: int = 5, seed: int = 0,
                         **fit_options) -> tuple[bool, CVScore, CVScore]:
    """Whether calibration ``final`` is not measurably worse than ``start`` on ``poses``:
    its repeated-CV error at most one paired standard error above the start's. Returns
    (ok, start score, final score); both refitted per fold as in :func:`select_by_cv`."""
    fit_options = {"loss": "linear", **fit_options, "max_iter": QUICK_ITER}
    poses = keep_session_order(poses)
    folds = config_folds(poses, n_folds, repeats, seed)
    a = _score(robot, poses, start, "start", tuple(e.spec() for e in start.model.effects), folds, fit_options)
    b = _score(robot, poses, final, "final", tuple(e.spec() for e in final.model.effects), folds, fit_options)
    return b.cv_rms_mm <= a.cv_rms_mm + paired_se_mm(b, a), a, b
