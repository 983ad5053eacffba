"""Calibrating a robot: the public API around the identification methods, and model.json.

    >>> cal = calibrate(robot, poses)                         # doctest: +SKIP
    >>> cal = calibrate(robot, poses, effects="backlash:joints=6", method="adaptive")
    >>> T = cal.predict(configs)                              # (n, 4, 4)
    >>> cal.save("out/model.json"); cal = Calibration.load("out/model.json")
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from calib.effects import Chebyshev, Effect
from calib.effects.registry import parse_effects
from calib.geometry_levels import GEOMETRY_LEVELS
from calib.identify import Identifiability, Iteration, Problem, get_method
from calib.identify.bounds import AtBound, at_bound_records, with_bounds
from calib.identify.identifiability import analyse_linearisation
from calib.identify.outliers import OutlierReport, outlier_report
from calib.identify.reduce import Gauge, reduce_model
from calib.identify.robust import DEFAULT_LOSS, DEFAULT_THRESHOLD_SIGMA, robust_settings, robust_solve
from calib.model import Model
from calib.utils import se3
from calib.utils.errors import IdentifiabilityError, InputError
from calib.utils.fileio import atomic_write_json, read_json
from calib.utils.threads import blas_threads_for_size

MODEL_FORMAT = "elastocal-model"
MODEL_VERSION = 1


def build_model(robot, effects=None, order: int | None = 2, chebyshev: bool = True,
                geometry: str | None = None, data=None) -> Model:
    """The paper's model (geometry + Chebyshev of ``order``) plus extra ``effects``.

    ``effects`` may be an Effect, a list, or a spec string; a ``chebyshev`` spec among them
    replaces the default Chebyshev term. ``chebyshev=False`` leaves it out.

    ``geometry`` chooses the rigid part instead of the paper's ``d_alpha, d_a, d_d`` per
    joint: ``"registration"`` (the nominal geometry), ``"offsets"`` (joint zero offsets
    only) or ``"full"`` (every placement error, Hayati's included; see
    :class:`~calib.effects.Geometry`); with ``offsets``/``full`` and no Chebyshev term the
    offsets come from an order-0 Chebyshev term. When ``data`` has point rows, the
    ``registration`` of the measuring frame and the ``tool-points`` (or, if given among the
    effects, the rigid ``tool-body``) are added; when it has pose rows in a measuring frame,
    the ``registration`` and the 6D ``tool-frame``.
    """
    from calib.effects import Geometry, Registration, ToolFrame, ToolPoints
    from calib.effects.point_frames import point_ids

    if effects is None:
        extra: list[Effect] = []
    elif isinstance(effects, str):
        extra = parse_effects(effects)
    elif isinstance(effects, Effect):
        extra = [effects]
    else:
        extra = list(effects)
    if geometry is not None and geometry not in GEOMETRY_LEVELS:
        raise InputError(f"geometry must be one of {', '.join(GEOMETRY_LEVELS)}, got {geometry!r}")
    terms = []
    if not any(e.name == "chebyshev" for e in extra):
        if chebyshev:
            terms.append(Chebyshev(order=2 if order is None else int(order)))
        elif geometry in ("offsets", "full"):
            terms.append(Chebyshev(order=0))
    if data is not None and np.any(data.is_point):
        ids = point_ids(data)
        # tool terms need their point ids before the parameter layout is built
        extra = [type(e)(**{**e.get_params(), "points": ids})
                 if e.name in ("tool-points", "tool-body") and e.points is None else e
                 for e in extra]
        names = {e.name for e in extra}
        extra += [] if "registration" in names else [Registration()]
        extra += [] if names & {"tool-points", "tool-body"} else [ToolPoints(points=ids)]
    if data is not None and np.any(data.is_measuring_pose):
        # pose rows in a measuring frame: a 6D tool frame, then the registration (which acts
        # on the pose in the measuring frame, for its optional scale)
        names = {e.name for e in extra}
        extra += [] if "registration" in names else [Registration()]
        if "tool-frame" not in names:
            at = [e.name for e in extra].index("registration")
            extra.insert(at, ToolFrame())
    terms += extra
    geom = {None: None, "registration": Geometry(fixed=True), "offsets": Geometry(fixed=True),
            "full": Geometry(full=True)}[geometry]
    try:
        return Model(robot, terms, geometry=geom)
    except ValueError as e:
        raise InputError(f"effects: {e}") from e


@dataclass(frozen=True)
class Calibration:
    """An identified model: structure, parameter values, and how they were obtained.

    Fields
    ------
    model : Model (bound to the training data)
    params : (P,) identified error parameters, in ``model.param_names`` order
    method : name of the identification method
    history : per-iteration records of the method
    converged, message, n_iter, elapsed_s : the method's outcome
    identifiability : rank / conditioning / std report at the estimate
    residuals_before, residuals_after : residual statistics on the training data
    sigma_pos_mm, sigma_rot_rad : measurement 1-sigma used for weighting
    first_step : estimate after a single linear step (paper's "one step"), or None
    settings : everything else worth keeping (data source, order, options)
    outliers : the robust identification's flagged rows and settings, or None (older files)
    """

    model: Model
    params: np.ndarray
    method: str
    history: tuple[Iteration, ...]
    converged: bool
    message: str
    n_iter: int
    elapsed_s: float
    identifiability: Identifiability | None
    residuals_before: dict
    residuals_after: dict
    sigma_pos_mm: float
    sigma_rot_rad: float
    first_step: np.ndarray | None = None
    settings: dict = field(default_factory=dict)
    outliers: OutlierReport | None = None

    @property
    def robot(self):
        return self.model.robot

    @property
    def param_names(self) -> list[str]:
        return self.model.param_names

    def named(self) -> dict[str, float]:
        """Parameter name -> value."""
        return dict(zip(self.model.param_names, self.params.tolist()))

    def value(self, name: str) -> float:
        return float(self.params[self.model.index(name)])

    def predict(self, configs, params: np.ndarray | None = None) -> np.ndarray:
        """Predicted poses (n, 4, 4) of the measured frame for a configurations table."""
        p = self.params if params is None else params
        return self.model.predict(p, configs)

    def residuals(self, poses, params: np.ndarray | None = None) -> np.ndarray:
        """Pose errors (n, 6) (mm, rad) of measured ``poses`` against the model."""
        p = self.params if params is None else params
        return self.model.residuals(p, poses)

    def _std(self) -> np.ndarray:
        return self.identifiability.std if self.identifiability else np.full(self.params.size, np.nan)

    def at_bound(self) -> list[AtBound]:
        """The parameters the identification held at their physical bound (the data prefer
        a value below it, :mod:`calib.identify.bounds`): bound, preferred value, one-sided
        upper limit. Their 1-sigma is not a normal sigma."""
        held = (self.settings.get("bounds") or {}).get("held") or []
        return at_bound_records(held, self.model.param_names, self.model.param_units, self._std())

    def bound_lines(self) -> list[str]:
        """One line per parameter held at its bound (for the printed summary)."""
        return [f"at bound: {b.words()}" for b in self.at_bound()]

    def parameter_table(self, max_rows: int | None = None) -> str:
        """Named parameters with units and 1-sigma, as text (a parameter held at its bound
        shows its one-sided 95 % upper limit instead of a sigma)."""
        std = self._std()
        held = {b.name: b for b in self.at_bound()}
        lines = [f"{'parameter':<34s} {'value':>14s} {'1-sigma':>12s}  unit"]
        for i, (p, v) in enumerate(zip(self.model.params, self.params)):
            if max_rows is not None and i >= max_rows:
                lines.append(f"... {self.params.size - max_rows} more in model.json")
                break
            if p.name in held:
                lines.append(f"{p.name:<34s} {v:14.6g} {'(at bound)':>12s}  {p.unit}; "
                             f"below {held[p.name].upper_95:.3g} at 95 % (one-sided)")
                continue
            lines.append(f"{p.name:<34s} {v:14.6g} {std[i]:12.3g}  {p.unit}")
        return "\n".join(lines)

    def effect_sentences(self) -> list[str]:
        """The fitted effects that say what they found in words, one sentence each with the
        effect's short name (``gravity:joints=7: arm_6 yields 27 +/- 1.5 mrad per N*m ...``):
        each effect's :meth:`~calib.effects.Effect.describe` with its values and 1-sigma."""
        from calib.effects.spec_text import short_spec

        names, robot = self.model.param_names, self.robot
        std = self.identifiability.std if self.identifiability else np.full(self.params.size, np.nan)
        out = []
        for e, s in zip(self.model.terms, self.model._slices):
            values = {names[i]: float(self.params[i]) for i in range(s.start, s.stop)}
            stderr = {names[i]: float(std[i]) for i in range(s.start, s.stop)}
            text = e.describe(robot, values, stderr) if values else None
            if text:
                out.append(f"{short_spec(e.spec())}: {text}")
        return out

    # -- persistence -----------------------------------------------------------------
    def to_dict(self) -> dict:
        ident = self.identifiability
        std = self._std()
        held = {b.name: b for b in self.at_bound()}
        return {
            "format": MODEL_FORMAT,
            "version": MODEL_VERSION,
            "model": self.model.to_dict(),
            "method": self.method,
            "converged": self.converged,
            "message": self.message,
            "n_iter": self.n_iter,
            "sigma_pos_mm": self.sigma_pos_mm,
            "sigma_rot_rad": self.sigma_rot_rad,
            "settings": self.settings,
            "residuals": {"before": self.residuals_before, "after": self.residuals_after},
            "parameters": [
                {
                    "name": p.name,
                    "unit": p.unit,
                    "value": float(v),
                    "std": float(s),
                    "effect": p.effect,
                    "group": p.group,
                    "load_dependent": p.load_dependent,
                    **({} if p.lower is None else {"lower": p.lower, "at_bound": p.name in held}),
                    **({"std_is": "not a normal sigma: held at its bound",
                        "upper_95": held[p.name].upper_95} if p.name in held else {}),
                }
                for p, v, s in zip(self.model.params, self.params, std)
            ],
            "at_bound": [b.to_dict() for b in held.values()],
            "first_step": None if self.first_step is None else self.first_step.tolist(),
            "history": [{k: v for k, v in h.to_dict().items() if k != "elapsed_s"}
                        for h in self.history],
            "identifiability": None if ident is None else ident.to_dict(self.model.param_names),
            "robust": None if self.outliers is None else self.outliers.settings_dict(),
            "outliers": [] if self.outliers is None else [r.to_dict() for r in self.outliers.rows],
        }

    def timing(self) -> dict:
        """Wall times of the identification: ``elapsed_s`` of the method and of every
        iteration (since the start). They are not in :meth:`to_dict`, so that model.json is
        the same file for the same data and settings; ``elastocal calibrate`` writes them to
        ``timing.json`` beside it."""
        return {"elapsed_s": self.elapsed_s,
                "iteration_elapsed_s": [h.elapsed_s for h in self.history]}

    def save(self, path) -> None:
        """Write model.json atomically (no timings: see :meth:`timing`)."""
        atomic_write_json(path, self.to_dict())

    @classmethod
    def from_dict(cls, d: dict, source: str = "model file") -> Calibration:
        if d.get("format") != MODEL_FORMAT:
            raise InputError(f"not an elastocal model file (format={d.get('format')!r})",
                             path=source)
        try:
            model, entries = Model.from_saved(d, source)
            params = np.array([float(e["value"]) for e in entries])
            std = np.array([np.nan if e["std"] is None else float(e["std"]) for e in entries])
            ident = None
            if d.get("identifiability"):
                idd = d["identifiability"]
                ident = Identifiability(
                    rank=int(idd["rank"]),
                    n_params=int(idd["n_params"]),
                    condition_number=float(idd["condition_number"] or np.inf),
                    singular_values=np.array(idd["singular_values_min_max"][::-1]),
                    combinations=tuple(
                        (c["relative_singular_value"], [tuple(t) for t in c["terms"]])
                        for c in idd["combinations"]
                    ),
                    std=std,
                    noise_scale=float(idd["noise_scale"]),
                    std_from=idd["std_from"],
                    gauge=Gauge.from_dict(idd.get("gauge")).dropped,
                )
            history = tuple(
                Iteration(**{**h, "weights": tuple(h.get("weights", ()))})
                for h in d.get("history", [])
            )
            first = d.get("first_step")
            robust = d.get("robust")
            return cls(
                model=model,
                params=params,
                method=d["method"],
                history=history,
                converged=bool(d["converged"]),
                message=d.get("message", ""),
                n_iter=int(d["n_iter"]),
                elapsed_s=float(d.get("elapsed_s", "nan")),  # not written since timing.json
                identifiability=ident,
                residuals_before=d["residuals"]["before"],
                residuals_after=d["residuals"]["after"],
                sigma_pos_mm=float(d["sigma_pos_mm"]),
                sigma_rot_rad=float(d["sigma_rot_rad"]),
                first_step=None if first is None else np.array(first, dtype=float),
                settings=d.get("settings", {}),
                outliers=None if not robust else OutlierReport.from_dicts(robust, d.get("outliers", [])),
            )
        except (KeyError, TypeError, ValueError) as e:
            if isinstance(e, InputError):
                raise
            raise InputError(f"malformed model file ({type(e).__name__}: {e})",
                             path=source) from e

    @classmethod
    def load(cls, path) -> Calibration:
        """Read model.json written by :meth:`save`."""
        return cls.from_dict(read_json(path, "model file"), source=str(path))


def calibrate(
    robot,
    poses,
    effects=None,
    *,
    method: str = "default",
    order: int | None = 2,
    chebyshev: bool = True,
    model: Model | None = None,
    sigma_pos_mm: float | None = None,
    sigma_rot_rad: float | None = None,
    noise_known: bool = False,
    x0: np.ndarray | None = None,
    require_full_rank: bool = True,
    reduce: bool = False,
    loss: str = DEFAULT_LOSS,
    outlier_threshold: float = DEFAULT_THRESHOLD_SIGMA,
    suspect: dict | None = None,
    pose_pivot_mm=None,
    pose_noise=None,
    **method_options,
) -> Calibration:
    """Identify the elasto-geometric model of ``robot`` from a pose table.

    Parameters
    ----------
    robot : Robot
    poses : PoseTable with measured poses
    effects : extra effects (Effect, list, or spec string); see :func:`build_model`
    method : identification method name (``calib.identify.available_methods()``)
    order : Chebyshev order of the default joint-angle model (paper: 2)
    model : use this model instead of building one (``effects``/``order`` ignored)
    sigma_pos_mm, sigma_rot_rad : measurement 1-sigma for weighting (defaults in
        calib.identify.problem); per-row table columns take precedence
    noise_known : take the sigmas as true in the parameter standard deviations
    require_full_rank : raise IdentifiabilityError when the data cannot determine the model
    reduce : first leave out the parameters the data cannot separate (the gauge of point
        measurements; :mod:`calib.identify.reduce`); the report names them
    loss : "huber" (default), "cauchy" or "linear" (plain least squares): how rows that the
        model fitted to the others cannot explain are weighted (calib.identify.robust); a
        row beyond ``outlier_threshold`` (sigma, as a normal deviate) is left out and
        reported in ``Calibration.outliers`` (with "linear" only reported)
    suspect : configuration id -> reason, rows an upstream check flagged (vision): left
        out from 3 sigma already
    pose_pivot_mm : (3,) mm of the measured frame about which the pose rows' errors turn
        (:mod:`calib.identify.pose_noise`), or "estimate" (it and the sigmas from a first fit)
    pose_noise : a noise model instead (``PivotNoise``, ``CovarianceNoise``)
    method_options : passed to the method (for example ``max_iter``)
    """
    if poses.k != robot.k:
        raise InputError(
            f"table has {poses.k} joints but the robot has {robot.k}", path=poses.source
        )
    if isinstance(pose_pivot_mm, str):  # "estimate": a first fit, then one at its pivot
        return _calibrate_at_estimated_pivot(dict(locals()))
    if model is None:
        model = build_model(robot, effects, order=order, chebyshev=chebyshev, data=poses)
    gauge = Gauge()
    if reduce:
        model, gauge = reduce_model(model, poses, sigma_pos_mm, sigma_rot_rad)
    model = model.bind(poses)
    problem = Problem(model, poses, sigma_pos_mm, sigma_rot_rad,
                      _pose_noise_of(pose_pivot_mm, pose_noise))
    solver = with_bounds(get_method(method), model.lower_bounds())  # Param.lower: active set
    x_start = model.zeros() if x0 is None else np.asarray(x0, dtype=float)
    t0 = time.perf_counter()
    before = problem.summary(x_start)
    # rank check at the start: an unidentifiable model is reported before iterating
    ident0 = _identifiability(problem, x_start, noise_known)
    if require_full_rank and not ident0.full_rank:
        raise _not_identifiable(ident0, poses)
    outcome = robust_solve(problem, solver, x_start,
                           robust_settings(poses, sigma_pos_mm, sigma_rot_rad, loss,
                                           outlier_threshold, suspect), **method_options)
    if not np.all(np.isfinite(outcome.result.params)):
        raise IdentifiabilityError(f"method '{method}' diverged (non-finite parameters)")
    settings = _settings(poses, order, model, method_options, outcome.result.extra)
    cal = _calibration_of(outcome, problem, model, method, gauge, noise_known, before, t0,
                          settings)
    return _with_pose_noise(cal, poses, problem.pose_noise)


def _with_pose_noise(cal: Calibration, poses, pose_noise, first: dict | None = None):
    """``cal`` with ``settings["pose_noise"]``: the noise model used (None: independent),
    the pivot its residuals turn about (``finding``, with the pose rows it was taken from)
    and, for an estimated pivot, the first fit's estimate."""
    from calib.identify.pose_noise import estimate_pivot, finding_dict

    pose = ~np.asarray(poses.is_point, bool)
    used = pose & _used_rows(cal, poses)
    entry = {"model": None if pose_noise is None else pose_noise.to_dict(), "finding": None}
    if used.sum() >= 3 and poses.observed[used, 3:].all():
        entry["finding"] = finding_dict(estimate_pivot(cal.residuals(poses), used))
    if first is not None:
        entry["first_fit"] = first
    return replace(cal, settings={**cal.settings, "pose_noise": entry})


def _used_rows(cal: Calibration, poses) -> np.ndarray:
    """(n,) bool: the rows the robust identification kept."""
    used = np.ones(poses.n, bool)
    if cal.outliers is not None:
        used[[r.row for r in cal.outliers.rows if r.reason != "kept"]] = False
    return used


def _pose_noise_of(pose_pivot_mm, pose_noise):
    """The noise model of :func:`calibrate`'s ``pose_pivot_mm`` (3,) or ``pose_noise``."""
    if pose_pivot_mm is None:
        return pose_noise
    if pose_noise is not None:
        raise InputError("give pose_pivot_mm or pose_noise, not both")
    from calib.identify.pose_noise import PivotNoise

    return PivotNoise(pose_pivot_mm)


def _calibrate_at_estimated_pivot(args: dict) -> Calibration:
    """A fit with independent noise, the pivot and the sigmas of its residuals
    (:func:`calib.identify.pose_noise.estimate_pivot`), and the fit with that pivot noise;
    ``args``: :func:`calibrate`'s arguments."""
    from calib.identify.pose_noise import PivotNoise, estimate_pivot, finding_dict

    robot, poses = args.pop("robot"), args.pop("poses")
    if args.pop("pose_pivot_mm") != "estimate" or args.pop("pose_noise") is not None:
        raise InputError("pose_pivot_mm must be 3 numbers (mm) or 'estimate' (without pose_noise)")
    options = args.pop("method_options")
    args = {**args, **options}
    first = calibrate(robot, poses, **args)
    pose = ~np.asarray(poses.is_point, bool) & _used_rows(first, poses)
    if pose.sum() < 3 or not poses.observed[pose, 3:].all():
        raise InputError("an estimated pose pivot needs at least 3 pose rows (with rotation)",
                         path=poses.source)
    est = estimate_pivot(first.residuals(poses), pose)
    noise = PivotNoise(est["pivot_mm"], est["sigma_pos_mm"], est["sigma_turn_rad"],
                       estimated=True)
    cal = calibrate(robot, poses, **{**args, "x0": first.params}, pose_noise=noise)
    cal = replace(cal, residuals_before=first.residuals_before)  # before: the first start
    return _with_pose_noise(cal, poses, noise, finding_dict(est))


def _calibration_of(outcome, problem, model, method, gauge, noise_known, before, t0,
                    settings) -> Calibration:
    """The :class:`Calibration` of a robust solve: the result, the flagged rows, the
    identifiability and the residuals with the final row weights."""
    res = outcome.result
    report = outlier_report(outcome, problem)
    problem = problem.with_row_weights(outcome.weights)
    ident = replace(_identifiability(problem, res.params, noise_known), gauge=gauge.dropped)
    return Calibration(
        model=model,
        params=res.params,
        method=method,
        history=res.history,
        converged=res.converged,
        message=res.message,
        n_iter=res.n_iter,
        elapsed_s=time.perf_counter() - t0,
        identifiability=ident,
        residuals_before=before,
        residuals_after=problem.summary(res.params),
        sigma_pos_mm=problem.sigma_pos_mm,
        sigma_rot_rad=problem.sigma_rot_rad,
        first_step=res.first_step,
        settings=settings,
        outliers=report,
    )


def _not_identifiable(ident0: Identifiability, poses) -> IdentifiabilityError:
    """The error naming the inseparable parameter combinations."""
    combos = "; ".join(
        " ".join(f"{c:+.2f}*{n}" for c, n in terms[:3]) for _, terms in ident0.combinations[:3]
    )
    return IdentifiabilityError(
        f"{poses.source}: the model is not identifiable from these {poses.n} configurations "
        f"(rank {ident0.rank} of {ident0.n_params}); inseparable: {combos}"
    )


def _settings(poses, order, model: Model, method_options: dict, extra: dict) -> dict:
    """Calibration.settings: the data, the model and the method's options."""
    return {
        "data_source": poses.source,
        "n_configurations": poses.n_configurations,
        "n_rows": poses.n,
        "loads_kg": sorted(set(np.round(poses.load_kg, 9).tolist())),
        "order": order,
        "effects": [e.spec() for e in model.effects],
        "normalisation": "eq. 3 with the joint limits of the robot description",
        "method_options": {k: v for k, v in method_options.items() if _jsonable(v)},
        **extra,
    }


def _identifiability(problem, p, noise_known) -> Identifiability:
    """The identifiability report at ``p`` from chunk-assembled normal equations (bounded
    memory on large data sets; same result as :func:`calib.identify.analyse`)."""
    with blas_threads_for_size(problem.n_obs, problem.n_params):
        lin = problem.linearise(p)
        return analyse_linearisation(lin, problem.model.param_names, noise_known,
                                     problem=problem, p=p)


def _jsonable(v) -> bool:
    return isinstance(v, int | float | str | bool | type(None) | list | tuple)


def position_errors_mm(T_pred: np.ndarray, T_true: np.ndarray) -> np.ndarray:
    """Euclidean position error (n,) in mm between two pose stacks (paper eq. 31)."""
    return np.linalg.norm(se3.pose_error(T_pred, T_true)[:, :3], axis=1)
