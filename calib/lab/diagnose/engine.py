"""The diagnosis: which physical effect, on which joint, explains what the model leaves.

    >>> d = diagnose(cal, poses)                 # doctest: +SKIP
    >>> print(d.table())                         # the ranked table in words
    >>> d.suggestions[0].spec                    # 'backlash:joints=6'

Steps (all on the current fit's whitened Jacobian; only the chosen candidates are
refitted, warm-started):

0. outliers first: rows the model fitted to the others cannot explain are screened as the
   identification does (screen.py) and left out of everything below; the text names them
   first;
1. refit the model on the given poses (warm start from its parameters) with the noise of
   an independent source (the table's sigma columns, given sigmas, repeated
   configurations: noise.py); without one, estimate it from the leverage-corrected
   residual (positions and rotations separately) and refit with it as weights;
2. score every candidate (every library effect on every joint, every variant) with a
   score test that needs no refit, with its absorption (scoring.py); effects with a
   ``search`` hook estimate their options from the residual (the camera axis);
3. refine shape options of the best ones (``Effect.refine``: harmonic number, capstan
   coefficient, mass model, orders);
4. control false discoveries over all candidates with Benjamini-Hochberg; score the
   lookup-table probes (every joint against every angle, its own move, hinges);
5. conditional forward selection: take the most significant item, test all others again
   given it, repeat (a Benjamini-Hochberg ladder); between nested candidates keep the
   simpler unless the richer one's extra part is significant;
6. refit each chosen library candidate and measure its held-out error by grouped
   cross-validation (configurations; time blocks for drifts); suggest it if the held-out
   pose error falls significantly and no chosen probe of its joint finds clearly more
   (then the structure is reported as unexplained: the library name would be wrong);
7. the noise floor of the most complete supported model, and whether the held-out error
   is at it (floor.py): only an independent floor can say so.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace

import numpy as np

from calib.effects import available_effects
from calib.effects.base import Effect
from calib.effects.harmonic import CYCLES_DECIMALS, Harmonic
from calib.effects.lookup import DROPS, variable_words
from calib.lab.diagnose.candidates import Candidate, library_candidates, make_candidate, probe_candidates
from calib.lab.diagnose.columns import ColumnFactory
from calib.lab.diagnose.crossval import HeldOut, linear_cv, make_folds, paired_improvement
from calib.lab.diagnose.expand import expanded_candidates
from calib.lab.diagnose.floor import FloorCheck, check_floor
from calib.lab.diagnose.harmonic import harmonic_profile, harmonic_stderr, reweighted_scorer
from calib.lab.diagnose.linalg import Fit, Projector, col_norms, fit, standard_errors
from calib.lab.diagnose.noise import (
    NoiseEstimate,
    estimate_sigmas,
    independent_noise,
    residual_noise,
    sigma_table,
)
from calib.lab.diagnose.scoring import (
    RANK_TOL,
    Score,
    Scorer,
    benjamini_hochberg,
    coef_lower,
    f_log10_sf,
    score_block,
)
from calib.lab.diagnose.screen import screen_outliers
from calib.lab.diagnose.text import diagnosis_text, suggestion_dict
from calib.model import Model
from calib.utils.errors import InputError
from calib.utils.threads import blas_threads

log = logging.getLogger(__name__)

DEFAULT_FDR = 0.01
MAX_ABSORPTION = 0.99
#: a library effect must explain at least this share of what it and the best lookup table
#: of its joint explain together (when the table adds significantly), else it is "partial"
MIN_SHARE = 0.9
#: a refined shape option (finer harmonic number, ...) replaces the grid value only when it
#: removes this much more whitened residual sum of squares
REFINE_MIN_GAIN = 4.0
#: a candidate is preferred to a simpler one nested in it only if its extra directions
#: are significant at this level (log10 p)
NESTED_LOG10_P = -3.0


def max_absorption(cand: Candidate) -> float:
    """The largest share of a candidate the model may mimic for it to be taken: its
    effect's ``max_absorption`` (a harmonic's: the Chebyshev term takes most of a low one),
    else :data:`MAX_ABSORPTION`."""
    return float(getattr(cand.effect, "max_absorption", MAX_ABSORPTION))


@dataclass
class Result:
    """One candidate (or probe) and what the diagnosis found about it.

    status : "suggested", "not significant", "not separable", "no held-out gain",
        "partial" (a lookup table of the same joint explains much more), "not evaluated"
    heldout_before_mm / heldout_after_mm : held-out RMS without / with it (mm)
    floor_after_mm : noise floor of the model with it
    improvement_z : paired z-score of the held-out improvement over configurations
    values : fitted parameters of the new term (name -> value) after the refit
    stderr : their standard errors (name -> value, same units)
    tool_shift_mm : (largest, RMS) move of the measured frame's origin the new term makes
        over the configurations (mm)
    shape_range : (option, lo, hi) values of the effect's reported shape option that the
        data support as well as the chosen one (95 %, likelihood ratio), or None
    shape_stderr : standard errors of a harmonic term's fitted numbers (cycles per
        revolution, one per number; :mod:`calib.lab.diagnose.harmonic`), or None
    shape_profile : a single harmonic's profile of the cost over its number
        (:class:`~calib.lab.diagnose.harmonic.HarmonicProfile`: interval, other minima), or None
    """

    cand: Candidate
    score: Score
    q_value: float = 1.0
    status: str = "not evaluated"
    heldout_before_mm: float | None = None
    heldout_after_mm: float | None = None
    floor_after_mm: float | None = None
    improvement_z: float | None = None
    values: dict = field(default_factory=dict)
    units: dict = field(default_factory=dict)
    stderr: dict = field(default_factory=dict)
    tool_shift_mm: tuple | None = None
    note: str = ""
    heldout_errors_mm: np.ndarray | None = None
    refit: Fit | None = None
    shape_range: tuple | None = None
    shape_stderr: tuple | None = None
    shape_profile: object | None = None

    @property
    def name(self) -> str:
        return self.cand.name

    @property
    def joints(self) -> list[int]:
        return list(self.cand.joints)

    @property
    def spec(self) -> str:
        return self.cand.term.spec()

    @property
    def log10_p(self) -> float:
        return self.score.log10_p

    @property
    def separable(self) -> bool:
        return self.score.q > 0 and self.score.absorption < max_absorption(self.cand)


@dataclass
class Diagnosis:
    """Result of :func:`diagnose`.

    model, params : the model refitted on the poses; data : the poses
    sigma_pos_mm, sigma_rot_rad, sigma_known : noise used (independent, or estimated from
        the most complete supported model); noise : the same with its provenance
    floor_check : the held-out error against the floor (ratio, interval, kind)
    heldout : held-out errors of the current model (configuration folds)
    noise_floor_mm : held-out RMS a model with nothing missing would show (see crossval.py)
    results : every library candidate's best variant, most significant first
    probes : every probe, most significant first
    suggestions : what to add, best first; unexplained : probes significant after them
    """

    model: Model
    params: np.ndarray
    data: object
    sigma_pos_mm: float
    sigma_rot_rad: float
    sigma_known: bool
    heldout: HeldOut
    noise_floor_mm: float
    noise_only_mm: float
    results: list
    probes: list
    suggestions: list
    unexplained: list
    n_candidates: int
    fdr: float
    timings: dict
    fit_sigma: np.ndarray = None
    residuals: np.ndarray = None
    n_folds: int = 5
    noise: NoiseEstimate | None = None
    floor_check: FloorCheck | None = None
    outliers: object = None

    @property
    def heldout_rms_mm(self) -> float:
        return self.heldout.rms_mm

    @property
    def at_noise_floor(self) -> bool:
        """Nothing to add and the held-out error within 1.3x of an independent floor."""
        return (not self.suggestions and not self.unexplained and self.floor_check is not None
                and self.floor_check.kind == "at floor")

    def effects_spec(self, suggestion: Result) -> str:
        """The ``--effects`` list that reproduces the model with ``suggestion`` added."""
        terms = [t for t in self.model.effects if t.label != suggestion.cand.term.label]
        terms.append(suggestion.cand.term)
        return ",".join(t.spec() for t in terms)

    def to_json_dict(self) -> dict:
        fc = self.floor_check
        return {
            "noise_floor_mm": self.noise_floor_mm,
            "heldout_rms_mm": self.heldout_rms_mm,
            "suggestions": [suggestion_dict(self, s) for s in self.suggestions],
            "noise_source": self.noise.source if self.noise else None,
            "noise_independent": bool(self.noise and self.noise.independent),
            "noise_provenance": self.noise.provenance if self.noise else None,
            "noise_floor_dof": fc.to_dict()["dof"] if fc else None,
            "noise_floor_interval_mm": list(fc.floor_interval_mm) if fc else None,
            "heldout_over_floor": fc.ratio if fc else None,
            "heldout_over_floor_interval": list(fc.interval) if fc else None,
            "floor_verdict": fc.kind if fc else None,
            "at_noise_floor": self.at_noise_floor,
            "outliers": [] if self.outliers is None else [r.to_dict() for r in self.outliers.rows],
        }

    def table(self, max_rows: int = 12) -> str:
        return diagnosis_text(self, max_rows=max_rows)


# -- helpers ---------------------------------------------------------------------------------
def _as_model(cal, params):
    if isinstance(cal, Model):
        if params is None:
            raise ValueError("diagnose(model, ...) needs params")
        return cal, np.asarray(params, dtype=float), None
    p = cal.params if params is None else np.asarray(params, dtype=float)
    return cal.model, p, cal


def _with_camera(data, T_c_0):
    if T_c_0 is None:
        return data
    T = np.asarray(T_c_0, dtype=float)
    if T.shape != (4, 4):
        raise InputError(f"camera pose T_c_0 must be 4x4, got shape {T.shape}")
    return replace(data, extra={**data.extra, "T_c_0": np.broadcast_to(T, (data.n, 4, 4)).copy()})


def extend_model(model: Model, term: Effect, data) -> Model:
    """``model`` with ``term`` added (replacing a same-label term), bound to ``data``."""
    effects = [t for t in model.effects if t.label != term.label] + [term]
    return Model(model.robot, effects, geometry=model.terms[0]).bind(data)


def _best_per_key(results: list[Result]) -> list[Result]:
    best: dict = {}
    for r in results:
        k = r.cand.key
        if k not in best or r.log10_p < best[k].log10_p:
            best[k] = r
    return sorted(best.values(), key=lambda r: r.log10_p)


def _restrict_absorbed(model, data, cand: Candidate, C: np.ndarray, proj: Projector) -> Candidate:
    """Drop parameters whose columns the model (or the candidate's other columns) already
    contain, when the effect can; keeps the refit and the suggested spec full rank."""
    Cp = proj.perp(C) / col_norms(C)
    order = np.argsort(-np.linalg.norm(Cp, axis=0))
    basis = np.zeros((C.shape[0], 0))
    keep = []
    for i in order:
        v = Cp[:, i] - basis @ (basis.T @ Cp[:, i])
        nv = np.linalg.norm(v)
        if nv > RANK_TOL:
            keep.append(i)
            basis = np.hstack([basis, (v / nv)[:, None]])
    if len(keep) == C.shape[1]:
        return cand
    names = [p.name for p in cand.effect.parameters(model.robot)]
    smaller = cand.effect.restrict(model.robot, [names[i] for i in sorted(keep)])
    if smaller is None:
        return cand
    c2 = make_candidate(model, data, smaller, cand.kind, cand.extra_dof, cand.variable)
    return c2 if c2 is not None else cand


# -- the diagnosis ----------------------------------------------------------------------------
def diagnose(cal, poses, *, params=None, effects=None, sigma_pos_mm=None, sigma_rot_rad=None,
             fdr: float = DEFAULT_FDR, n_folds: int = 5, top: int = 6, seed: int = 0,
             camera_T_c_0=None, probes: bool = True, refine_rounds: int = 4,
             threads: int | None = 1, loss: str = "huber", outlier_threshold: float = 5.0) -> Diagnosis:
    """Diagnose a calibrated model on a pose table (usually its training data).

    Parameters
    ----------
    cal : Calibration (or a Model with ``params``)
    poses : PoseTable with measured poses
    effects : effect names to try (default: the library plus registered user effects)
    sigma_pos_mm, sigma_rot_rad : known measurement 1-sigma. The noise is taken from the
        table's per-row sigma columns, else these, else repeated configurations, else (not
        independent: no "at the noise floor" then) from the residual; see noise.py.
    fdr : false-discovery rate over all candidates (Benjamini-Hochberg)
    n_folds : cross-validation folds; top : candidates refitted for held-out figures
    camera_T_c_0 : camera pose ``^cT_0`` (4x4), for camera-scale (else its axis is estimated)
    threads : BLAS threads while diagnosing (1 is fastest for these sizes, see calib.utils.threads;
        None leaves the setting alone)
    loss, outlier_threshold : how outliers are screened before anything else (screen.py;
        as in :func:`calib.calibrate`); the flagged rows are left out (``loss="linear"``:
        only named)
    """
    with blas_threads(threads):
        return _diagnose(cal, poses, params, effects, sigma_pos_mm, sigma_rot_rad, fdr, n_folds, top,
                         seed, camera_T_c_0, probes, refine_rounds, (loss, outlier_threshold))


def _diagnose(cal, poses, params, effects, sigma_pos_mm, sigma_rot_rad, fdr, n_folds, top, seed,
              camera_T_c_0, probes, refine_rounds, robust) -> Diagnosis:
    watch = _Stopwatch()
    model, p0, calobj = _as_model(cal, params)
    model, data = _checked_data(model, poses, camera_T_c_0, n_folds)
    outliers, keep, p0 = screen_outliers(model, data, p0, sigma_pos_mm, sigma_rot_rad, calobj, *robust)  # 0.
    if not keep.all():
        model, data = _checked_data(model, data.subset(keep), None, n_folds)
    watch.lap("outliers_s")
    f, noise = _current_fit(model, data, p0, calobj, sigma_pos_mm, sigma_rot_rad)  # 1.
    sigma, known = noise.sigma, noise.independent
    watch.lap("fit_s")
    scorer = Scorer(f)
    results, cols = _score_library(model, data, scorer, effects)  # 2.
    profiles = _profile_harmonics(model, data, scorer, results, cols, known, fdr)
    watch.lap("score_s")
    start = [r for r in _best_per_key(results) if r.shape_profile is None]
    results += _refine(start[: 3 * top], model, data, scorer, cols, refine_rounds)
    for c, s, C in expanded_candidates(model, data, scorer,
                                       [r for r in _best_per_key(results) if r.shape_profile is None],
                                       np.log10(fdr / max(len(results), 1))):
        results.append(Result(c, s))  # joint sets, fitted inertials (expand.py)
        cols[id(c)] = C
    watch.lap("refine_s")  # 3.
    results, n_library_tests, cols = _screen(results, cols, fdr)  # 4.
    watch.lap()
    probe_res = _score_probes(model, data, scorer, cols, fdr, top, refine_rounds) if probes else []
    watch.lap("probes_s")
    # 5. conditional forward selection: the most significant structure first, every other
    #    candidate re-tested given what was taken (no refits); this keeps a strong effect
    #    from making weaker, merely correlated candidates look significant
    pool = [r for r in results + probe_res if r.status == "explained by others"]
    sel = _Selection(scorer, pool, cols, fdr, n_library_tests + len(probe_res))
    sel.run(max_steps=max(top, 1))
    _nest(sel, scorer, cols)
    watch.lap("select_s")
    # 6. refit what was selected; held-out figures; lookup tables that explain more
    folds = {kind: make_folds(data, n_folds, kind, seed) for kind in ("configuration", "time")}
    before = {kind: linear_cv(f.J, f.r, sigma, fl) for kind, fl in folds.items()}
    strict_log10_p = np.log10(fdr / max(len(probe_res), 1))
    unexplained = _evaluate_chosen(sel, model, data, f, sigma, folds, before, scorer, cols,
                                   strict_log10_p)
    unexplained = [_identifiable_probe(u, model, data, scorer) for u in unexplained]
    _label_explained(sel, pool)
    suggestions = [r for r, _ in sel.chosen if r.cand.kind == "library" and r.status == "suggested"]
    for r in suggestions + [x for x in results if x.status == "partial"]:
        r.shape_range = _shape_range(r, model, data, scorer, profiles)
    _linear_heldout(results, f, sigma, folds, before, cols)
    watch.lap("refit_s")
    sigma_floor, floor = _noise_floor(sel, suggestions, f, data, sigma, known, folds)  # 7.
    noise = noise if known else residual_noise(sigma_floor)
    floor_check = check_floor(before["configuration"].rms_mm, floor.floor_mm, noise.dof_pos, known, data.n)
    watch.lap("floor_s")
    watch.timings["total_s"] = time.perf_counter() - watch.start
    return Diagnosis(
        model=model, params=f.p, data=data,
        sigma_pos_mm=float(sigma_floor[:, :3].mean()), sigma_rot_rad=float(sigma_floor[:, 3:].mean()),
        sigma_known=known, heldout=before["configuration"], noise_floor_mm=floor.floor_mm,
        noise_only_mm=floor.floor_noise_mm, results=results, probes=probe_res,
        suggestions=suggestions, unexplained=unexplained,
        n_candidates=n_library_tests, fdr=fdr, timings=watch.timings, fit_sigma=sigma,
        residuals=f.err, n_folds=n_folds, noise=noise, floor_check=floor_check, outliers=outliers,
    )


class _Stopwatch:
    """Wall time per stage of a diagnosis (``timings``, s)."""

    def __init__(self):
        self.start = self.last = time.perf_counter()
        self.timings: dict[str, float] = {}

    def lap(self, name: str | None = None) -> None:
        """Time since the previous lap, stored under ``name`` (not stored without)."""
        now = time.perf_counter()
        if name is not None:
            self.timings[name] = now - self.last
        self.last = now


def _checked_data(model, poses, camera_T_c_0, n_folds):
    """The model bound to the poses (with the camera pose, if given), after checking that
    the table fits the model and has enough configurations for the cross-validation."""
    if not poses.has_poses:
        raise InputError("the table has no measured poses", path=poses.source)
    if poses.k != model.robot.k:
        raise InputError(f"table has {poses.k} joints but the model's robot has {model.robot.k}",
                         path=poses.source)
    data = _with_camera(poses, camera_T_c_0)
    model = model.bind(data)
    per_row = data.observed.sum() / data.n  # 6 for poses, 3 for points
    need = int(np.ceil((model.n_params + 12) / per_row * n_folds / (n_folds - 1)))
    if data.n < need:
        raise InputError(f"{data.n} configurations are too few to diagnose a model with "
                         f"{model.n_params} parameters by {n_folds}-fold cross-validation "
                         f"(at least {need} needed)", path=data.source)
    return model, data


def _current_fit(model, data, p0, calobj, sigma_pos_mm, sigma_rot_rad):
    """Step 1: the model refitted on the poses from ``p0`` with the independent noise
    (noise.py) or, when there is none, twice with the noise estimated from the
    leverage-corrected residual (a rotation sigma no source gives is estimated the same
    way). Returns ``(fit, noise)``."""
    noise = independent_noise(data, sigma_pos_mm, sigma_rot_rad)
    sp = sigma_pos_mm if sigma_pos_mm is not None else (calobj.sigma_pos_mm if calobj else 0.05)
    sr = sigma_rot_rad if sigma_rot_rad is not None else (calobj.sigma_rot_rad if calobj else 1e-4)
    sigma = sigma_table(data, sp, sr)
    if noise is not None:
        sigma = np.where(np.isnan(noise.sigma), sigma, noise.sigma)
    f = fit(model, data, p0, sigma)
    rot_free = noise is None or noise.rotation_source == "residual"
    if noise is None or rot_free:
        for _ in range(2):
            lev = Projector(f.J).leverage().reshape(data.n, 6)
            sp_r, sr_r = estimate_sigmas(f.err, lev, data.observed, sr)
            if noise is None:
                sigma = sigma_table(data, sp_r, sr_r)
            else:
                sigma[:, 3:] = sr_r
            f = fit(model, data, f.p, sigma, max_iter=4)
    noise = residual_noise(sigma) if noise is None else noise.with_sigma(sigma)
    return f, noise


def _score_library(model, data, scorer: Scorer, effects):
    """Step 2: score tests of every library candidate and of the candidates whose shape
    options the effects' ``search`` hooks estimate from this residual. Returns the results
    and ``cols`` (id of a candidate -> its whitened columns)."""
    cands = library_candidates(model, data, effects)
    scored = scorer.score(cands)
    results = [Result(c, s) for c, (s, _) in zip(cands, scored)]
    cols = {id(c): C for c, (_, C) in zip(cands, scored)}
    for c in _searched_candidates(model, data, scorer, effects):
        (s, C), = scorer.score([c])
        results.append(Result(c, s))
        cols[id(c)] = C
    return results, cols


def _profile_harmonics(model, data, scorer: Scorer, results: list, cols: dict, known: bool,
                       fdr: float) -> dict:
    """Step 2, harmonic numbers: on every joint whose best single harmonic is significant,
    the profile of the cost over the number (:func:`~calib.lab.diagnose.harmonic.harmonic_profile`:
    every other term refitted linearly at each grid value, the best refined) and a candidate
    at its global optimum, appended to ``results`` (its searched number counted in its test).
    Returns joint -> profile."""
    thr = np.log10(fdr / max(len(results), 1))
    best: dict = {}
    for r in results:
        if _single_harmonic(r) and r.score.q > 0 and r.log10_p <= thr:
            j = r.joints[0]
            best[j] = r if j not in best or r.log10_p < best[j].log10_p else best[j]
    profiles = {}
    for j in sorted(best):
        prof = harmonic_profile(scorer, model, data, j, known)
        if not known:  # once more, weighted by the noise left with the harmonic in
            prof = harmonic_profile(reweighted_scorer(scorer, model, data, prof), model, data, j, known)
        c = make_candidate(model, data, Harmonic(joints=j, harmonics=round(prof.best, CYCLES_DECIMALS)))
        if c is None:
            continue
        profiles[j] = prof
        (s, C), = scorer.score([c])
        # the profile's optimum stands for the grid's single harmonics of the joint (its
        # searched number is counted in its test); the refinements leave it alone
        results[:] = [r for r in results if r.shape_profile is not None or not _profiled(r, profiles)]
        r = Result(c, s)
        r.shape_profile = prof
        results.append(r)
        cols[id(c)] = C
    return profiles


def _single_harmonic(r: Result) -> bool:
    """A new harmonic of one number on one joint (not the re-estimate of a model's term)."""
    e = r.cand.effect
    return isinstance(e, Harmonic) and len(r.joints) == 1 and np.size(e.harmonics) == 1


def _profiled(r: Result, profiles: dict) -> bool:
    """A single harmonic on a joint whose number the profile fixed."""
    return _single_harmonic(r) and r.joints[0] in profiles


def _searched_candidates(model, data, scorer: Scorer, effects) -> list[Candidate]:
    """Candidates from the effects' ``search`` hooks (their options, e.g. the camera axis,
    estimated from the residual: two extra degrees of freedom in their tests)."""
    reg = available_effects()
    out = []
    for name in (effects if effects is not None else list(reg)):
        cls = reg.get(name)
        if cls is None or name in ("mdh", "chebyshev", "lookup"):
            continue

        def score_fn(e):
            c = make_candidate(model, data, e)
            return -scorer.score_one(c).log10_p if c is not None else 0.0

        try:
            found = cls.search(model.robot, data, score_fn)
        except Exception as e:
            log.warning("effect '%s': search() failed (%s); skipped", name, e)
            found = []
        out += [c for c in (make_candidate(model, data, e, extra_dof=2) for e in found) if c is not None]
    return out


def _screen(results: list[Result], cols: dict, fdr: float):
    """Step 4: false discoveries over everything scored (the screen shown in the table):
    q-values, the best variant per candidate key and its status. Returns those results,
    the number of tests, and the columns still needed (memory: only what is used later)."""
    qv = benjamini_hochberg(np.array([r.log10_p for r in results]))
    for r, q in zip(results, qv):
        r.q_value = float(q)
    n_tests = len(results)
    results = _best_per_key(results)
    for r in results:
        r.status = "not significant" if r.q_value > fdr else (
            "not separable" if not r.separable else "explained by others")
    keep = {id(r.cand) for r in results if r.status != "not significant"}
    keep |= {id(r.cand) for r in results[:12]}
    return results, n_tests, {key: C for key, C in cols.items() if key in keep}


def _score_probes(model, data, scorer: Scorer, cols: dict, fdr: float, top: int,
                  refine_rounds: int) -> list[Result]:
    """Step 4, probes: score every lookup-table probe, refine the best hinge of each joint,
    and screen them (Benjamini-Hochberg over the probes); most significant first."""
    pc = probe_candidates(model, data)
    ps = scorer.score(pc)
    probe_res = [Result(c, s) for c, (s, _) in zip(pc, ps)]
    for c, (_, C) in zip(pc, ps):
        cols[id(c)] = C
    hinges = {}
    for r in sorted(probe_res, key=lambda x: x.log10_p):
        if len(getattr(r.cand.effect, "knots", None) or ()) == 2 and r.joints[0] not in hinges:
            hinges[r.joints[0]] = r
    best_h = sorted(hinges.values(), key=lambda x: x.log10_p)[:top]
    probe_res += _refine(best_h, model, data, scorer, cols, refine_rounds, kind="probe")
    pq = benjamini_hochberg(np.array([r.log10_p for r in probe_res]))
    for r, q in zip(probe_res, pq):
        r.q_value = float(q)
        r.status = "not significant" if q > fdr else "explained by others"
        if q > fdr:
            cols.pop(id(r.cand), None)
    probe_res.sort(key=lambda r: r.log10_p)
    return probe_res


def _evaluate_chosen(sel, model, data, f: Fit, sigma, folds, before, scorer: Scorer, cols: dict,
                     strict_log10_p: float) -> list[Result]:
    """Step 6: refit every chosen library candidate and measure its held-out error (its
    status becomes "suggested" or not); one that a later chosen probe of its joint explains
    much better becomes "partial". Returns the chosen probes (the unexplained structure)."""
    unexplained = []
    for i, (r, sc) in enumerate(sel.chosen):
        if r.cand.kind == "probe":
            unexplained.append(replace(r, score=sc, status="unexplained"))
            continue
        _evaluate(r, model, data, f, sigma, folds, before, scorer, cols)
        later = [x for x, _ in sel.chosen[i + 1:] if x.cand.kind == "probe" and set(x.joints) & set(r.joints)]
        if r.status == "suggested" and later:
            pr = later[0]
            share, p_given = _share(scorer, cols[id(r.cand)], cols[id(pr.cand)], r.score)
            if share < MIN_SHARE and p_given < strict_log10_p:
                r.status = "partial"
                r.note = (f"it explains only {100 * share:.0f} % of the structure that a lookup table "
                          f"of joint {pr.joints[0]} against {variable_words(pr.cand.variable)} finds")
    return unexplained


def _identifiable_probe(r: Result, model, data, scorer: Scorer) -> Result:
    """The probe with the least ``drop`` (lookup.py) whose every column is separable from
    the model's, so that the spec printed for it calibrates (a table of hat functions holds
    the constant and the straight line the Chebyshev term already has)."""
    eff = r.cand.effect
    if not hasattr(eff, "with_drop"):
        return r
    for drop in DROPS:
        try:
            e2 = eff.with_drop(drop)
            n_par = len(e2.parameters(model.robot))
        except ValueError:
            continue
        c = make_candidate(model, data, e2, kind="probe", extra_dof=r.cand.extra_dof,
                           variable=r.cand.variable)
        if c is not None and scorer.score_one(c).q == n_par:
            return replace(r, cand=c)
    return r


#: a shape option value is supported when it removes at most this much less whitened sum
#: of squares than the best value (chi-square, 1 dof, 95 %)
SHAPE_LR = 3.84


def _shape_range(r: Result, model, data, scorer: Scorer, profiles: dict) -> tuple | None:
    """(option, lo, hi): the range of the effect's shape option (``Effect.shape_scan``) that
    explains the residual as well as the best value, within :data:`SHAPE_LR`; for a single
    harmonic with a profile (``profiles``: joint -> HarmonicProfile), its 95 % interval."""
    prof = profiles.get(r.joints[0]) if _profiled(r, profiles) else None
    if prof is not None:
        r.shape_profile = prof
        return "harmonics", prof.interval[0], prof.interval[1]
    scan = r.cand.effect.shape_scan(model.robot, data)
    if not scan:
        return None
    option, variants = scan
    cands = [(v, make_candidate(model, data, e)) for v, e in variants]
    cands = [(v, c) for v, c in cands if c is not None]
    if not cands:
        return None
    ss = np.array([s.ss for s, _ in scorer.score([c for _, c in cands])])
    ok = [v for (v, _), x in zip(cands, ss) if x >= ss.max() - SHAPE_LR]
    return option, float(min(ok)), float(max(ok))


def _label_explained(sel, pool: list[Result]) -> None:
    """Status and note of the significant items the selection did not take: explained by
    the last item taken (or not significant when nothing was taken)."""
    chosen_ids = {id(r) for r, _ in sel.chosen}
    for r in pool:
        if id(r) not in chosen_ids and id(r) not in sel.explained_by and r.status == "explained by others":
            if sel.chosen:
                sel.explained_by[id(r)] = (r, sel.chosen[-1][0])
            else:
                r.status = "not significant"
    for r, by in sel.explained_by.values():
        if r.status == "explained by others":
            r.note = f"explained by {by.spec if by.cand.kind == 'library' else _probe_words(by)}"
            short = (f"{by.name} j{'+'.join(map(str, by.joints))}" if by.cand.kind == "library" and by.joints
                     else by.name if by.cand.kind == "library" else f"j{by.joints[0]} vs {by.cand.variable}")
            r.status = f"explained by {short}"


def _linear_heldout(results: list[Result], f: Fit, sigma, folds, before, cols: dict) -> None:
    """Held-out figures for the other significant candidates too (one warm Gauss-Newton
    step per fold from the current fit, no nonlinear refit): the table shows them."""
    for r in [x for x in results if x.status != "not significant" and x.heldout_after_mm is None][:12]:
        kind = _fold_kind(r.cand.effect, folds)
        h = linear_cv(f.J, f.r, sigma, folds[kind], C=cols[id(r.cand)])
        r.heldout_before_mm, r.heldout_after_mm = before[kind].rms_mm, h.rms_mm


def _noise_floor(sel, suggestions: list[Result], f: Fit, data, sigma, known: bool, folds):
    """Step 7: the noise (known, or estimated from what the selection leaves) and the
    noise floor of the most complete supported model; each suggestion's held-out error
    and floor as its own diagnosis will find them (refitted with the noise that is left
    once its structure is modelled). Returns ``(sigma_floor (n, 6), HeldOut)``."""
    if known:
        sigma_floor = sigma
    else:
        sp_f, sr_f = estimate_sigmas(sel.r_perp.reshape(data.n, 6) * sigma,
                                     sel.leverage().reshape(data.n, 6), data.observed,
                                     float(sigma[:, 3:].mean()))
        sigma_floor = sigma_table(data, sp_f, sr_f)
    for s in suggestions:
        fl = folds[_fold_kind(s.cand.effect, folds)]
        if not known:
            s.refit = fit(s.refit.model, data, s.refit.p, sigma_floor, max_iter=3)
            if s.shape_stderr is not None:  # at the noise left once the term is in
                f2 = s.refit
                term = next(t for t in f2.model.terms if t.label == s.cand.term.label)
                s.shape_stderr = harmonic_stderr(term, f2.model, f2,
                                                 ColumnFactory(f2.model, f2.p, data, f2.err, f2.sigma))
        h = linear_cv(s.refit.J, s.refit.r, sigma_floor, fl)
        s.heldout_after_mm, s.floor_after_mm, s.heldout_errors_mm = h.rms_mm, h.floor_mm, h.errors_mm
    best = suggestions[0].refit if suggestions else f
    return sigma_floor, linear_cv(best.J, best.r, sigma_floor, folds["configuration"])


def _fold_kind(effect, folds) -> str:
    """The folds an effect is cross-validated on (its ``cv_groups``, if ``folds`` has them)."""
    kind = getattr(effect, "cv_groups", "configuration")
    return kind if kind in folds else "configuration"


def _nest(sel, scorer, cols) -> None:
    """When a later choice contains an earlier one (friction with its direction-dependent
    constant contains backlash of the same joint), the later, richer effect is the better
    single suggestion: it takes the earlier one's place."""
    chosen = sel.chosen
    i = 0
    while i < len(chosen):
        a = chosen[i][0]
        if a.cand.kind == "library":
            Ca = scorer.proj.perp(cols[id(a.cand)])
            for j in range(i + 1, len(chosen)):
                b = chosen[j][0]
                if b.cand.kind != "library" or b.name == a.name or not set(a.joints) <= set(b.joints):
                    continue
                Cb = scorer.proj.perp(cols[id(b.cand)])
                Ub, sv, _ = np.linalg.svd(Cb / col_norms(Cb), full_matrices=False)
                Ub = Ub[:, sv > RANK_TOL]
                left = Ca - Ub @ (Ub.T @ Ca)
                if np.sum(left**2) < 1e-3 * np.sum(Ca**2):
                    chosen[i] = chosen[j]
                    del chosen[j]
                    sel.explained_by[id(a)] = (a, b)
                    a.status = "explained by others"
                    break
        i += 1


def _refine(start: list, model, data, scorer, cols, rounds: int, kind: str = "library") -> list:
    """Hill-climb the shape options of each result in ``start`` (its ``refine`` variants);
    returns the new results (all variants tried, kept for the false-discovery count)."""
    out = []
    for r in start:
        cur = r
        for _ in range(rounds):
            variants = [make_candidate(model, data, v, kind=kind, extra_dof=cur.cand.extra_dof,
                                       variable=cur.cand.variable)
                        for v in cur.cand.effect.refine(model.robot, data)]
            variants = [v for v in variants if v is not None]
            if not variants:
                break
            sv = scorer.score(variants)
            new = [Result(v, s) for v, (s, _) in zip(variants, sv)]
            for v, (_, C) in zip(variants, sv):
                cols[id(v)] = C
            out += new

            def gain(x, cur=cur):
                return x.score.ss - cur.score.ss - REFINE_MIN_GAIN * max(1, x.score.q - cur.score.q)

            top_new = max(new, key=gain)
            # a finer shape must explain clearly more (about two sigma per extra parameter)
            if gain(top_new) <= 0:
                break
            cur = top_new
    return out


def _probe_words(r) -> str:
    return f"structure of joint {r.joints[0]} against {variable_words(r.cand.variable)}"


class _Selection:
    """Greedy conditional selection over candidates and probes on the score-test level.

    At step t the most significant remaining item (given those already taken) is taken if
    its log10 p is below ``log10(fdr * t / N)`` (a Benjamini-Hochberg-like ladder over all
    N tests); its separable directions are then projected out of the residual and of
    every other item's columns.
    """

    def __init__(self, scorer, pool, cols, fdr, n_tests):
        self.scorer, self.pool, self.fdr, self.n = scorer, list(pool), fdr, max(n_tests, 1)
        self.C = [cols[id(r.cand)] for r in self.pool]
        self.Cp = [scorer.proj.perp(C) for C in self.C]
        self.r_perp = scorer.r_perp.copy()
        self.dof = scorer.dof
        self.U = np.zeros((scorer.r_perp.size, 0))
        self.chosen: list = []
        self.explained_by: dict = {}

    def leverage(self) -> np.ndarray:
        return self.scorer.proj.leverage() + np.einsum("ij,ij->i", self.U, self.U)

    def _scores(self, idx):
        rss = float(self.r_perp @ self.r_perp)
        robot = self.scorer.fit.model.robot
        return [score_block(self.C[i], self.Cp[i], self.r_perp, rss, self.dof,
                            self.pool[i].cand.extra_dof, coef_lower(self.pool[i].cand.effect, robot))
                for i in idx]

    def _simplest(self, i, s, others):
        """Occam's razor for nested candidates: if a simpler candidate lies inside the chosen
        one's column space (backlash inside friction of the same joint) and the chosen one's
        extra directions explain no significant part of the residual, take the simpler."""
        D = col_norms(self.C[i])
        Ub, sv, _ = np.linalg.svd(self.Cp[i] / D, full_matrices=False)
        Ub = Ub[:, sv > RANK_TOL]
        best = None
        for j, sj in others:
            if sj.q >= s.q or not set(self.pool[j].joints) <= set(self.pool[i].joints):
                continue
            Cj = self.Cp[j]
            left = Cj - Ub @ (Ub.T @ Cj)
            if np.sum(left**2) < 1e-3 * np.sum(Cj**2) and (best is None or sj.ss > best[1].ss):
                best = (j, sj)
        if best is None:
            return i, s
        j, sj = best
        rss = float(self.r_perp @ self.r_perp)
        extra = s.q - sj.q
        den = max(self.dof - s.q, 1)
        f = ((s.ss - sj.ss) / extra) / (max(rss - s.ss, 1e-300) / den)
        return (i, s) if f_log10_sf(f, extra, den) < NESTED_LOG10_P else (j, sj)

    def run(self, max_steps: int):
        alive = list(range(len(self.pool)))
        taken_keys = set()
        for step in range(1, max_steps + 1):
            if not alive:
                break
            sc = self._scores(alive)
            ok = [(s.log10_p, i, s) for i, s in zip(alive, sc)
                  if s.q > 0 and s.absorption < max_absorption(self.pool[i].cand)]
            thr = np.log10(self.fdr * step / self.n)
            loose = np.log10(self.fdr * max_steps / self.n)
            still = {i for lp, i, _ in ok if lp <= loose}
            if self.chosen:
                by = self.chosen[-1][0]
                for i in alive:
                    if i not in still and id(self.pool[i]) not in self.explained_by:
                        self.explained_by[id(self.pool[i])] = (self.pool[i], by)
            best = [t for t in ok if t[1] in still and t[0] <= thr]
            if not best:
                break
            lp, i, s = min(best, key=lambda t: t[0])
            i, s = self._simplest(i, s, [(j, sj) for _, j, sj in ok if j in still and j != i])
            r = self.pool[i]
            self.chosen.append((r, s))
            taken_keys.add(r.cand.key)
            # project the chosen item's separable directions out of everything
            D = np.linalg.norm(self.C[i], axis=0)
            Cn = self.Cp[i] / np.where(D > 0, D, 1.0)
            Uc, sv, _ = np.linalg.svd(Cn, full_matrices=False)
            Uc = Uc[:, sv > RANK_TOL]
            self.U = np.hstack([self.U, Uc])
            self.r_perp = self.r_perp - Uc @ (Uc.T @ self.r_perp)
            self.dof -= Uc.shape[1]
            alive = [j for j in alive if j != i and j in still]
            for j in alive:
                self.Cp[j] = self.Cp[j] - Uc @ (Uc.T @ self.Cp[j])
        return self.chosen


def _evaluate(r: Result, model, data, f: Fit, sigma, folds, before, scorer, cols, kind="library"):
    """Refit ``model`` + candidate (warm start) and measure its held-out error."""
    cand = _restrict_absorbed(model, data, r.cand, cols[id(r.cand)], scorer.proj)
    if cand is not r.cand:
        cols[id(cand)] = scorer.columns([cand])[0]
        r.cand = cand
    try:
        m2 = extend_model(model, cand.term, data)
    except ValueError as e:
        r.status, r.note = "not evaluated", f"cannot be added: {e}"
        return
    p_start = m2.expand(f.p, model)
    f2 = fit(m2, data, p_start, sigma, max_iter=6)
    kind_f = _fold_kind(cand.effect, folds)
    b = before[kind_f]
    h = linear_cv(f2.J, f2.r, sigma, folds[kind_f])
    r.heldout_before_mm, r.heldout_after_mm = b.rms_mm, h.rms_mm
    r.floor_after_mm = h.floor_mm
    r.heldout_errors_mm = h.errors_mm
    r.improvement_z = paired_improvement(b.chi2_rows, h.chi2_rows)
    new = [i for i, n in enumerate(m2.param_names) if n not in model.param_names]
    if not new or cand.variable == "shape":  # a term re-estimated in place: all its parameters
        new = [i for i, prm in enumerate(m2.params) if prm.effect == cand.term.label]
    r.values = {m2.param_names[i]: float(f2.p[i]) for i in new}
    r.units = {m2.param_names[i]: m2.params[i].unit for i in new}
    r.stderr = dict(zip((m2.param_names[i] for i in new), standard_errors(f2.J, new)))
    r.tool_shift_mm = _tool_shift_mm(m2, f2.p, data, new)
    term = next(t for t in m2.terms if t.label == cand.term.label)
    r.shape_stderr = harmonic_stderr(term, m2, f2, scorer.factory)
    r.refit = f2
    if kind == "library":
        # the gate uses the whole held-out pose error in noise units (positions and
        # orientations); the figures reported are the position errors in mm
        gain = 1.0 - h.chi2_rows.sum() / b.chi2_rows.sum()
        r.status = "suggested" if (gain > 0.002 and r.improvement_z > 2.0) else "no held-out gain"


def _tool_shift_mm(model, p, data, idx) -> tuple[float, float]:
    """(largest, RMS) distance (mm) the measured frame's origin moves when the parameters
    ``idx`` of ``p`` are set to zero: what the term does at the tool."""
    p0 = p.copy()
    p0[idx] = 0.0
    d = np.linalg.norm(model.predict(p, data)[:, :3, 3] - model.predict(p0, data)[:, :3, 3], axis=1)
    return float(d.max()), float(np.sqrt(np.mean(d**2)))


def _share(scorer, CL, CP, score_l) -> tuple[float, float]:
    """Share of candidate L in what L and probe P explain together, and log10 p of P given L."""
    U = np.hstack([CL, CP])
    su = score_block(U, scorer.proj.perp(U), scorer.r_perp, scorer.rss, scorer.dof)
    share = score_l.ss / su.ss if su.ss > 0 else 1.0
    proj2 = scorer.proj.extended(CL)
    r2 = proj2.perp(scorer.fit.r)
    sp = score_block(CP, proj2.perp(CP), r2, float(r2 @ r2), scorer.fit.m - proj2.Q.shape[1])
    return float(share), sp.log10_p
