"""The model lab loop: identify, diagnose, add the best supported effect, re-identify.

    >>> from calib.lab.loop import run_lab
    >>> lab = run_lab(robot, poses, out="lab/")        # doctest: +SKIP
    >>> print(lab.to_markdown())
    >>> lab.final.save("model.json")

It keeps going while a candidate helps and, when there is an independent noise estimate
(the table's sigma columns, given sigmas, repeated configurations), while the held-out
error is measurably above that floor (calib/lab/diagnose/floor.py). It stops with the honest
reason: at the noise floor (only with an independent floor); so many times the floor with
nothing significant left (unexplained structure remains); nothing significant left but no
independent noise estimate to tell noise from structure; an effect that cannot be added
or did not lower the held-out error; or ``max_steps``. Every step is recorded (model,
held-out error, noise floor and its source, what was added
and why); the error-fall chart shows the held-out error per step with each added effect
named. The end-to-end report calls :func:`run_lab` and embeds :meth:`LabResult.to_markdown`
and :meth:`LabResult.error_fall_png`.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from calib.calibration import Calibration, build_model, calibrate
from calib.effects.registry import parse_effects
from calib.geometry_levels import GEOMETRY_LEVELS
from calib.lab.cv import SMALL_SET
from calib.lab.diagnose import diagnose
from calib.lab.select import ValidationSelection, default_candidates, select_on_validation
from calib.utils.errors import ElastocalError
from calib.utils.fileio import atomic_write_bytes, atomic_write_text, to_json
from calib.utils.outputs import output_directory
from calib.utils.threads import blas_threads

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LabStep:
    """One step of the loop.

    index : 0 for the starting model; added : spec added at this step (None at step 0)
    effects : the model's effect specs after the step; n_params : its parameter count
    heldout_rms_mm, noise_floor_mm : of the model after the step (grouped cross-validation)
    fit_rms_mm : in-sample position RMS; verdict : the diagnosis' conclusion after the step
    suggestion : the suggestion (JSON form) that led to this step, or None
    elapsed_s : time of the step (identification + diagnosis)
    noise_source : where the floor's noise comes from ("table", "given", "repeats", or
        "residual": not independent); floor_ratio : held-out / floor
    validation_rms_mm : position RMS of the model after the step on a validation table (another
        session, ``run_lab(validation=...)``), or None
    """

    index: int
    added: str | None
    effects: tuple[str, ...]
    n_params: int
    heldout_rms_mm: float
    noise_floor_mm: float
    fit_rms_mm: float
    verdict: str
    suggestion: dict | None
    elapsed_s: float
    noise_source: str | None = None
    floor_ratio: float | None = None
    validation_rms_mm: float | None = None
    #: what the step is, when it is neither a start nor an addition (the model chosen by
    #: repeated cross-validation, diagnosed once)
    title: str | None = None

    @property
    def label(self) -> str:
        if self.title is not None:
            return self.title
        if self.added is not None:
            return "+ " + self.added
        return "start: " + (" + ".join(_brief(e) for e in self.effects) or "mdh")

    def to_dict(self) -> dict:
        return {
            "index": self.index, "added": self.added, "effects": list(self.effects),
            "n_params": self.n_params, "heldout_rms_mm": self.heldout_rms_mm,
            "noise_floor_mm": self.noise_floor_mm, "fit_rms_mm": self.fit_rms_mm,
            "verdict": self.verdict, "suggestion": self.suggestion, "elapsed_s": self.elapsed_s,
            "noise_source": self.noise_source, "floor_ratio": self.floor_ratio,
            "validation_rms_mm": self.validation_rms_mm, "title": self.title,
        }


@dataclass
class LabResult:
    """What :func:`run_lab` found: the steps, the final calibration and why it stopped."""

    steps: list[LabStep]
    final: Calibration
    stop_reason: str
    diagnoses: list = field(default_factory=list, repr=False)
    #: the choice made on a validation session (:mod:`calib.lab.select`), or None
    selection: ValidationSelection | None = None
    #: the choice made by repeated cross-validation (:mod:`calib.lab.cv`), or None
    cv_selection: object = None
    #: the rigid level and Chebyshev term of the final model (for ``calibrate --effects-from``)
    geometry: str | None = None
    chebyshev: bool = True
    #: the test for pose errors turning about a pivot (a measuring-side error), on the
    #: richest model tried (:mod:`calib.lab.pose_noise_check`), or None
    pose_noise: dict | None = None

    @property
    def added(self) -> list[str]:
        return [s.added for s in self.steps if s.added]

    def to_dict(self) -> dict:
        return {
            "steps": [s.to_dict() for s in self.steps],
            "stop_reason": self.stop_reason,
            "final_effects": list(self.steps[-1].effects),
            "final_heldout_rms_mm": self.steps[-1].heldout_rms_mm,
            "final_noise_floor_mm": self.steps[-1].noise_floor_mm,
            **({"selection": self.selection.to_dict()} if self.selection else {}),
            **({"cv_selection": self.cv_selection.to_dict()} if self.cv_selection else {}),
            "replay": self.replay(),
            "pose_noise": self.pose_noise,
        }

    def replay(self) -> dict:
        """What ``calibrate --effects-from lab.json`` uses: the final model's effect specs
        (machine form: start values, knots), its geometry level and Chebyshev term."""
        effects = [e for e in self.steps[-1].effects if not e.startswith(("mdh", "chebyshev"))]
        return {"effects": effects, "geometry": self.geometry, "chebyshev": self.chebyshev,
                "short": [_brief(e) for e in effects]}

    def to_markdown(self, chart: str | None = "error_fall.png") -> str:
        """The log of the steps as a markdown section (the report's "model lab" part)."""
        lines = ["## Model lab", ""]
        lines.append(self._headline())
        val = any(s.validation_rms_mm is not None for s in self.steps)
        lines += ["", "| step | model change | parameters | held-out RMS (mm) | noise floor (mm) |"
                  + (" validation RMS (mm) |" if val else ""),
                  "| ---: | --- | ---: | ---: | ---: |" + (" ---: |" if val else "")]
        for s in self.steps:
            lines.append(f"| {s.index} | {s.label} | {s.n_params} | {s.heldout_rms_mm:.4f} | "
                         f"{s.noise_floor_mm:.4f} |"
                         + (f" {s.validation_rms_mm:.4f} |" if val else ""))
        for s in self.steps[1:]:
            if s.suggestion:
                lines += ["", f"**Step {s.index}: {s.added}** -- {s.suggestion.get('description', '')}. "
                          f"{s.suggestion.get('explanation', '')} (p {s.suggestion.get('p_value', 0):.1e}, "
                          f"absorbed {100 * s.suggestion.get('absorption', 0):.0f} %)"]
        if self.cv_selection is not None:
            lines += ["", "Chosen by repeated cross-validation within the session (one-standard-error "
                      "rule; every model refitted per fold):", "", "```", *self.cv_selection.lines(), "```",
                      "", f"Chosen model: `{self.cv_selection.spec}`."]
        if self.selection is not None:
            lines += ["", "Chosen on the validation session (every model fitted on the training "
                      "table only; the validation error of the chosen model is optimistic, since "
                      "it chose):", "", "```", *self.selection.lines(), "```",
                      "", f"Chosen model: `{self.selection.spec}`."]
        found = self.final.effect_sentences()
        if found:
            lines += ["", "What the final model's effects found (value +/- 1-sigma):", ""]
            lines += [f"- {x}" for x in found]
        out = self.final.outliers
        if out is not None and out.rows:
            lines += ["", "Outliers of the final identification (left out of every step's fit and "
                      "diagnosis):", "", "```", *out.lines(), "```"]
        from calib.lab.pose_noise_check import finding_lines

        if finding_lines(self.pose_noise):
            lines += ["", "The measuring side:", "", "```", *finding_lines(self.pose_noise), "```"]
        if chart:
            lines += ["", f"![held-out error per step]({chart})"]
        lines += ["", "Final diagnosis:", "", "```", self.steps[-1].verdict, "```"]
        return "\n".join(lines) + "\n"

    def _headline(self) -> str:
        """The report's first sentence: where the lab started, where it ended, and why."""
        first, last = self.steps[0], self.steps[-1]
        floor = f"{_floor_label(last)} {last.noise_floor_mm:.4f} mm"
        sel = self.cv_selection
        if sel is not None:
            ch, st = sel.chosen, sel.start
            return (f"Chosen by repeated cross-validation: {ch.label}, CV {ch.cv_rms_mm:.3f} mm "
                    f"against {st.cv_rms_mm:.3f} mm for the starting model ({st.label}); the chosen "
                    f"model's held-out error in the diagnosis' folds {last.heldout_rms_mm:.4f} mm, {floor}.")
        return (f"Held-out position error {first.heldout_rms_mm:.4f} mm with the starting model, "
                f"{last.heldout_rms_mm:.4f} mm after {len(self.steps) - 1} added effect(s); "
                f"{floor}. Stopped: {self.stop_reason}.")

    def error_fall_figure(self):
        """Matplotlib figure: held-out RMS per step, each added effect named."""
        from matplotlib.figure import Figure

        n = len(self.steps)
        fig = Figure(figsize=(max(6.0, 1.6 * n + 2), 4.5), layout="constrained")
        ax = fig.subplots()
        x = np.arange(n)
        h = [s.heldout_rms_mm for s in self.steps]
        fl = [s.noise_floor_mm for s in self.steps]
        ax.bar(x, h, color=["tab:gray"] + ["tab:green"] * (n - 1), width=0.6, label="held-out RMS")
        ax.plot(x, fl, "k_", ms=30, mew=2, label="noise floor")
        for xi, hi in zip(x, h):
            ax.text(xi, hi, f"{hi:.4f}", ha="center", va="bottom", fontsize=8)
        labels = ["start"] + [_short(s.added) for s in self.steps[1:]]
        ax.set_xticks(x, labels, rotation=20, ha="right", fontsize=8)
        ax.set_ylabel("held-out position error, RMS (mm)")
        ax.set_ylim(0, max(h) * 1.18)
        ax.legend(fontsize=8)
        ax.set_title("Model lab: held-out error per added effect")
        return fig

    def error_fall_png(self) -> bytes:
        from calib.lab.diagnose.views import png_bytes

        return png_bytes(self.error_fall_figure())

    def write_files(self, folder) -> None:
        """Write ``lab.json``, ``lab.md``, ``error_fall.png`` and the final ``model.json``
        into the existing ``folder`` (each file atomically)."""
        folder = Path(folder)
        atomic_write_text(folder / "lab.json", to_json(self.to_dict()) + "\n")
        atomic_write_text(folder / "lab.md", self.to_markdown())
        atomic_write_bytes(folder / "error_fall.png", self.error_fall_png())
        self.final.save(folder / "model.json")

    def save(self, out) -> Path:
        """Write the lab's files (:meth:`write_files`) as the output folder ``out`` of
        ``elastocal lab`` (:func:`calib.utils.outputs.output_directory`: a new folder appears
        complete or not at all; a previous lab output gets its files replaced; any other
        non-empty folder is refused)."""
        out = Path(out)
        with output_directory(out, "lab") as tmp:
            self.write_files(tmp)
        return out


def _floor_label(step: LabStep) -> str:
    return ("noise floor" if step.noise_source not in (None, "residual")
            else "residual-based floor (no independent noise estimate)")


def _brief(spec: str | None) -> str:
    """A spec with its shape options only (no start values, knots, drop lists)."""
    from calib.effects.spec_text import short_spec

    return short_spec(spec, max_chars=80)


def _short(spec: str | None) -> str:
    return "+ " + _brief(spec) if spec else ""


def run_lab(robot, poses, *, effects=None, order: int = 2, max_steps: int = 6, method: str = "default",
            sigma_pos_mm: float | None = None, sigma_rot_rad: float | None = None,
            camera_T_c_0=None, progress: bool = False, diagnose_options: dict | None = None,
            geometry: str | None = None, chebyshev: bool = True, validation=None,
            choose_on_validation: bool = False, selection: str = "diagnose", cv_repeats: int = 3,
            seed: int = 0) -> LabResult:
    """Run the model lab on a pose table (or a point table).

    Parameters
    ----------
    robot : Robot; poses : PoseTable with measured poses
    effects : starting extra effects (spec string or list); the paper's Chebyshev term of
        ``order`` is always there unless a chebyshev spec replaces it
    max_steps : at most this many effects are added
    method : identification method of every step
    sigma_pos_mm, sigma_rot_rad : known measurement noise (else estimated by the diagnosis)
    camera_T_c_0 : camera pose ^cT_0 (4x4) for camera-scale, if known
    progress : show a progress bar
    diagnose_options : passed to :func:`calib.lab.diagnose.diagnose`; its ``loss`` and
        ``outlier_threshold`` also go to every identification (outliers are screened the
        same way in both)
    geometry, chebyshev : the starting model's rigid part and Chebyshev term, as in
        :func:`calib.calibration.build_model`; with a ``geometry`` level (and always for a
        point table) every step is reduced to its identifiable parameters first
    validation : a table of another session (same robot, same tool points): every step's
        model is also scored on it (``LabStep.validation_rms_mm``)
    choose_on_validation : with ``validation``, choose the geometry level (unless
        ``geometry`` is given) and the added effects on it
        (:func:`calib.lab.select.select_on_validation`, at most ``max_steps`` effects, the
        candidates of ``diagnose_options["effects"]`` if given)
        instead of by within-session cross-validation; the
        chosen model is then diagnosed once (step 0: what is left) and
        ``LabResult.selection`` records the choice
    selection : without a validation choice, how the effects are chosen: "diagnose" (the
        loop: the diagnosis' best suggestion while it helps) or "cv" (for small sets:
        :func:`calib.lab.cv.select_by_cv`, repeated grouped cross-validation of
        ``cv_repeats`` x ``diagnose_options["n_folds"]`` (5) folds, seeded by ``seed``, with
        the one-standard-error rule over the geometry levels (unless ``geometry`` is given)
        and the few-parameter physical candidates; the chosen model is then diagnosed once
        and ``LabResult.cv_selection`` records the choice)

    Every run then tests the pose errors of the richest model tried for a turn about a
    pivot, a measuring-side error (:func:`calib.lab.pose_noise_check.lab_pivot_check`,
    ``LabResult.pose_noise``; None for point tables).

    BLAS runs single-threaded meanwhile (``diagnose_options["threads"]`` overrides it),
    which is as fast on an idle machine and many times faster on a busy one.
    """
    with blas_threads((diagnose_options or {}).get("threads", 1)):
        if choose_on_validation and validation is not None:
            lab = _chosen_on_validation(robot, poses, validation, effects, max_steps, method, sigma_pos_mm,
                                        sigma_rot_rad, camera_T_c_0, diagnose_options, geometry,
                                        chebyshev, order)
        elif selection == "cv":
            lab = _chosen_by_cv(robot, poses, effects, max_steps, method, sigma_pos_mm, sigma_rot_rad,
                                camera_T_c_0, diagnose_options, geometry, chebyshev, order, cv_repeats,
                                seed)
        elif selection != "diagnose":
            raise ValueError(f"unknown selection {selection!r} (diagnose or cv)")
        else:
            lab = _run_lab(robot, poses, effects, order, max_steps, method, sigma_pos_mm, sigma_rot_rad,
                           camera_T_c_0, progress, diagnose_options, geometry, chebyshev, validation)
        from calib.lab.pose_noise_check import lab_pivot_check

        lab.pose_noise = lab_pivot_check(robot, poses, lab, sigma_pos_mm=sigma_pos_mm,
                                         sigma_rot_rad=sigma_rot_rad, order=order, seed=seed)
        return lab


def _run_lab(robot, poses, effects, order, max_steps, method, sigma_pos_mm, sigma_rot_rad, camera_T_c_0,
             progress, diagnose_options, geometry=None, chebyshev=True, validation=None) -> LabResult:
    opts = dict(diagnose_options or {})
    reduce = geometry is not None or bool(np.any(poses.is_point))
    opts.pop("threads", None)
    sig = {"sigma_pos_mm": sigma_pos_mm, "sigma_rot_rad": sigma_rot_rad}
    robust = {k: opts[k] for k in ("loss", "outlier_threshold") if k in opts}
    if isinstance(effects, list | tuple) and all(isinstance(e, str) for e in effects):
        effects = ",".join(effects)  # a list of specs, as model.json settings keep them
    steps: list[LabStep] = []
    diags = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=max_steps + 1, desc="model lab", unit="step")
    t0 = time.perf_counter()
    start = build_model(robot, effects, order=order, chebyshev=chebyshev, geometry=geometry, data=poses)
    cal = calibrate(robot, poses, model=start, method=method, reduce=reduce, **sig, **robust)
    start_cal = cal
    d = diagnose(cal, poses, camera_T_c_0=camera_T_c_0, **sig, **opts)
    steps.append(_step(0, None, cal, d, None, time.perf_counter() - t0, validation))
    diags.append(d)
    if bar is not None:
        bar.update(1)
    stop = ""
    while True:
        stop = stop_reason(d)
        if stop:
            break
        if len(steps) > max_steps:
            stop = f"step limit ({max_steps}) reached"
            break
        t0 = time.perf_counter()
        new_cal, used, err = None, None, ""
        for s in d.suggestions:
            spec_list = d.effects_spec(s)
            try:
                model = _extended(robot, spec_list, order, cal.model, reduce, poses)
                x0 = model.expand(cal.params, cal.model)
                new_cal = calibrate(robot, poses, model=model, method=method, x0=x0, **sig, **robust)
                used = s
                break
            except (ElastocalError, ValueError) as e:
                err = f"could not add {s.spec}: {e}"
                log.warning(err)
        if new_cal is None:
            stop = err or "no suggestion could be added"
            break
        cal = new_cal
        d_prev = d
        d = diagnose(cal, poses, camera_T_c_0=camera_T_c_0, **sig, **opts)
        from calib.lab.diagnose.text import suggestion_dict

        steps.append(_step(len(steps), used.cand.effect.spec(), cal, d, suggestion_dict(d_prev, used),
                           time.perf_counter() - t0, validation))
        diags.append(d)
        if bar is not None:
            bar.update(1)
        if d.heldout_rms_mm >= steps[-2].heldout_rms_mm:
            stop = "the last added effect did not lower the held-out error"
            break
    if bar is not None:
        bar.close()
    if len(steps) > 1 and poses.n_configurations <= SMALL_SET:
        cal, steps, diags, stop = _guarded(robot, poses, start_cal, cal, steps, diags, stop, method, sig)
    return LabResult(steps=steps, final=cal, stop_reason=stop, diagnoses=diags, geometry=geometry,
                     chebyshev=chebyshev)


def _guarded(robot, poses, start_cal, cal, steps, diags, stop, method, sig):
    """A small set: the loop's final model is kept only when its repeated-CV error is not
    measurably (one paired SE) above the start's; else the lab returns the start."""
    from calib.lab.cv import not_worse_than_start

    try:
        ok, a, b = not_worse_than_start(robot, poses, start_cal, cal, method=method, **sig)
    except (ElastocalError, ValueError, np.linalg.LinAlgError) as e:
        log.warning("could not cross-validate the lab's final model against its start: %s", e)
        return cal, steps, diags, stop
    if ok:
        return cal, steps, diags, stop
    why = (f"{stop}; but by repeated cross-validation the final model ({b.cv_rms_mm:.3f} mm) is "
           f"measurably worse than the start ({a.cv_rms_mm:.3f} mm): the start is returned")
    return start_cal, steps[:1], diags[:1], why


def _chosen_on_validation(robot, poses, validation, effects, max_steps, method, sigma_pos_mm,
                          sigma_rot_rad, camera_T_c_0, diagnose_options, geometry, chebyshev,
                          order) -> LabResult:
    """The lab with the choice made on ``validation``: select (the geometry level too unless
    ``geometry`` fixes it), then diagnose the chosen model."""
    opts = dict(diagnose_options or {})
    start = [e for e in (effects.split(",") if isinstance(effects, str) else effects or ()) if e]
    # the candidates are compared by plain least squares: a robust loss would leave out
    # different rows for each, and on real data it leaves out just the postures that show
    # the missing effect (the TIAGo's full-geometry start drops two whole postures); the
    # chosen model is then refitted and diagnosed with the user's loss
    tried = opts.get("effects")
    candidates = [c for c in default_candidates(robot) if not tried or c.split(":")[0] in tried]
    sel = select_on_validation(robot, poses, validation, start_effects=start, max_steps=max_steps,
                               candidates=candidates,
                               method=method, sigma_pos_mm=sigma_pos_mm, sigma_rot_rad=sigma_rot_rad,
                               loss="linear", chebyshev=chebyshev, order=order,
                               geometry_levels=(geometry,) if geometry else GEOMETRY_LEVELS)
    chosen = sel.steps[-1]
    lab = _run_lab(robot, poses, ",".join(chosen.effects) or None, order, 0, method, sigma_pos_mm,
                   sigma_rot_rad, camera_T_c_0, False, opts, geometry=chosen.geometry,
                   chebyshev=chebyshev, validation=validation)
    return LabResult(steps=lab.steps, final=lab.final, diagnoses=lab.diagnoses, selection=sel,
                     stop_reason=f"chosen on the validation session; {sel.stop_reason}",
                     geometry=chosen.geometry, chebyshev=chebyshev)


def _chosen_by_cv(robot, poses, effects, max_steps, method, sigma_pos_mm, sigma_rot_rad, camera_T_c_0,
                  diagnose_options, geometry, chebyshev, order, repeats, seed) -> LabResult:
    """The lab with the choice made by repeated cross-validation (:mod:`calib.lab.cv`), then
    the chosen model refitted with the user's loss and diagnosed once."""
    from calib.lab.cv import select_by_cv

    opts = dict(diagnose_options or {})
    start = [e for e in (effects.split(",") if isinstance(effects, str) else effects or ()) if e]
    tried = opts.get("effects")
    candidates = [c for c in default_candidates(robot) if not tried or c.split(":")[0] in tried]
    sel = select_by_cv(robot, poses, start_effects=start, max_steps=max_steps, candidates=candidates,
                       repeats=repeats, n_folds=opts.get("n_folds", 5), seed=seed, method=method,
                       sigma_pos_mm=sigma_pos_mm, sigma_rot_rad=sigma_rot_rad, chebyshev=chebyshev,
                       order=order, geometry_levels=(geometry,) if geometry else GEOMETRY_LEVELS)
    chosen = sel.chosen
    lab = _run_lab(robot, poses, ",".join(chosen.effects) or None, order, 0, method, sigma_pos_mm,
                   sigma_rot_rad, camera_T_c_0, False, opts, geometry=chosen.geometry, chebyshev=chebyshev)
    st = sel.start
    why = (f"chosen by repeated cross-validation: {chosen.label} ({chosen.cv_rms_mm:.3f} mm) against "
           f"{st.label} ({st.cv_rms_mm:.3f} mm)")
    steps = [replace(lab.steps[0], title=f"chosen by CV: {chosen.label}"), *lab.steps[1:]]
    return LabResult(steps=steps, final=lab.final, diagnoses=lab.diagnoses, cv_selection=sel,
                     stop_reason=why, geometry=chosen.geometry, chebyshev=chebyshev)


def _extended(robot, spec_list, order, current, reduce, poses):
    """The model of the next lab step: ``spec_list`` on the current rigid geometry term
    (reduced to what ``poses`` can determine when the lab reduces), bound to ``poses``."""
    from calib.identify.reduce import reduce_model
    from calib.model import Model

    if not reduce:
        return build_model(robot, spec_list, order=order).bind(poses)
    text = spec_list if isinstance(spec_list, str) else ",".join(spec_list)
    model = Model(robot, parse_effects(text), geometry=current.terms[0])
    return reduce_model(model, poses)[0].bind(poses)


def stop_reason(d) -> str:
    """Why the lab stops after diagnosis ``d``, or "" to go on (a candidate helps and the
    held-out error is not known to be at an independent floor)."""
    fc = d.floor_check
    independent = fc is not None and fc.independent
    if independent and d.suggestions and not fc.measurably_above:
        return (f"at the noise floor: the held-out error is {fc.ratio:.2f}x the independent floor "
                f"({fc.interval_words()}); what is left to add is within its uncertainty")
    if d.suggestions:
        return ""
    if d.unexplained:
        above = f" ({fc.ratio:.2f}x the independent floor)" if independent else ""
        return f"structure left that no library effect explains{above} (see the last diagnosis)"
    if not independent:
        return ("nothing significant left to add; no independent noise estimate, so the residual "
                "cannot tell noise from unmodelled structure (give sigmas or repeated configurations)")
    if fc.kind == "at floor":
        return "at the noise floor, nothing to add"
    if fc.kind == "above floor":
        return (f"{fc.ratio:.2f}x the noise floor with nothing significant to add: unexplained "
                "structure remains (see the last diagnosis)")
    return (f"nothing significant to add; the held-out error is {fc.ratio:.2f}x the stated floor "
            "(the stated noise looks too large to judge)")


def _step(i, added, cal, d, suggestion, elapsed, validation=None) -> LabStep:
    from calib.lab.diagnose.text import verdict

    val = None
    if validation is not None:
        e = cal.residuals(validation)[:, :3]
        val = float(np.sqrt(np.mean(np.sum(e**2, axis=1))))
    return LabStep(
        index=i, added=added, effects=tuple(e.spec() for e in cal.model.effects),
        n_params=cal.model.n_params, heldout_rms_mm=d.heldout_rms_mm,
        noise_floor_mm=d.noise_floor_mm, fit_rms_mm=float(cal.residuals_after["pos_rms_mm"]),
        verdict=verdict(d), suggestion=suggestion, elapsed_s=elapsed,
        noise_source=d.noise.source if d.noise is not None else None,
        floor_ratio=d.floor_check.ratio if d.floor_check is not None else None,
        validation_rms_mm=val,
    )
