"""The diagnosis in words a robot engineer reads, and its JSON form."""

from __future__ import annotations

import math

import numpy as np

from calib.effects import available_effects
from calib.effects.gravity import compliance_words
from calib.effects.lookup import variable_words
from calib.effects.spec_text import short_spec
from calib.lab.diagnose.harmonic import harmonic_words
from calib.lab.diagnose.screen import outlier_words

#: effects acting on the measurement, not on the arm ("measurement side" in the verdict)
MEASUREMENT_SIDE = ("camera-scale", "lens-distortion", "handeye", "marker")


def _deg(rad: float) -> str:
    return f"{math.degrees(rad):.4f} deg ({rad:.2e} rad)"


def _by_joint(values: dict, suffix: str) -> dict:
    """{joint: [values]} of parameters whose local name ends with ``suffix``."""
    out: dict = {}
    for name, v in values.items():
        parts = name.split(".")
        if len(parts) >= 3 and parts[-1].endswith(suffix) and parts[-2].startswith("j"):
            try:
                j = int(parts[-2][1:])
            except ValueError:
                continue
            out.setdefault(j, []).append(v)
    return out


def _harmonic_range(res, h: float) -> str:
    """Words on how well the data fix the harmonic number: the profile's 95 % interval and
    the other numbers it cannot exclude, or the diagnosis' shape range."""
    prof = getattr(res, "shape_profile", None)
    if prof is not None:
        lo, hi = prof.interval
        text = f"; 95 % interval {lo:.3g} to {hi:.3g} (profile of the fit over the number)"
        if prof.others:
            alt = ", ".join(f"{x:.3g} (chi-square +{d:.1f})" for x, d in prof.others)
            text += f"; the data cannot exclude another minimum: {alt}"
        if hi - lo > 1.0:
            text += (" (over the joint's range the Chebyshev term takes most of a low harmonic, "
                     "and what it leaves looks alike; the amplitude is that of the part left)")
        return text
    rng = getattr(res, "shape_range", None)
    if not rng or rng[0] != "harmonics" or rng[2] - rng[1] <= 0.25:
        return ""
    return (f"; the data do not fix the number of cycles: {rng[1]:g} to {rng[2]:g} per revolution "
            "fit as well (over the joint's range the Chebyshev term takes most of a low harmonic, "
            "and what it leaves looks alike), so the amplitude is that of the part left")


def _harmonic_stderr(res, h: float) -> float | None:
    """Standard error (cycles per revolution) of the fitted harmonic number ``h`` of the
    result's term, or None."""
    se = getattr(res, "shape_stderr", None)
    hs = getattr(res.cand.term, "harmonics", None)
    if se is None or hs is None:
        return None
    hs = list(hs) if isinstance(hs, tuple | list) else [hs]
    near = [i for i, x in enumerate(hs) if abs(float(x) - h) < 1e-9]
    return se[near[0]] if near and near[0] < len(se) else None


def describe_fit(res) -> str:
    """One sentence about the fitted effect, from its refitted parameter values (the
    effect's own :meth:`~calib.effects.Effect.describe` when it has one; never empty: the
    parameter values when no sentence fits), and what it does at the tool."""
    text = _describe(res) or _parameter_words(res) or f"{res.name} ({res.spec})"
    shift = getattr(res, "tool_shift_mm", None)
    if shift is not None:
        text += f"; at the worst configuration it moves the tool by {shift[0]:.3g} mm (RMS {shift[1]:.3g} mm)"
    return text


def _describe(res) -> str:
    name, v, e = res.name, res.values, res.cand.term
    if getattr(res, "refit", None) is not None:
        own = e.describe(res.refit.model.robot, v, getattr(res, "stderr", {}))
        if own:
            return own
    try:
        if name == "backlash":
            parts = [f"joint {j} is off by +/-{_deg(abs(x[0]))} depending on the side it approaches from"
                     for j, x in sorted(_by_joint(v, "offset_rad").items())]
            return "; ".join(parts)
        if name == "harmonic":
            out = []
            amps: dict = {}
            for n, x in v.items():
                parts = n.split(".")
                key = (parts[1], parts[2].split("_")[0])
                amps.setdefault(key, 0.0)
                amps[key] += x * x
            for (j, h), a2 in sorted(amps.items()):
                hh = float(h[1:].replace("p", "."))
                out.append(f"joint {j[1:]} has a periodic error of amplitude {_deg(math.sqrt(a2))}, "
                           f"{harmonic_words(hh, _harmonic_stderr(res, hh))} (period {360.0 / hh:.1f} deg)"
                           + _harmonic_range(res, hh))
            return "; ".join(out)
        if name == "friction":
            c = _by_joint(v, "coulomb_rad")
            f = _by_joint(v, "capstan_rad_per_rad")
            mu = getattr(e, "mu_per_rad", 0.0)
            parts = []
            for j in sorted(f):
                base = (f"joint {j} lags against its motion by {_deg(abs(c[j][0]))}" if j in c
                        else f"joint {j}")
                parts.append(f"{base}, growing by {_deg(abs(f[j][0]))} per rad of cable wrap "
                             f"(capstan mu {mu:g}/rad)")
            return "; ".join(parts)
        if name == "coupling":
            return "; ".join(f"{n.split('.')[1].replace('xq', ' x q')} moves joint {n.split('.')[2][1:-4]} "
                             f"by {_deg(abs(x))} at the joint limits" for n, x in v.items())
        if name == "compliance":
            return _compliance_words(v, getattr(res, "stderr", {}))
        if name == "payload":
            return "; ".join(f"joint {j}'s elastic error changes by up to {_deg(float(np.sum(np.abs(x))))} "
                             "per kg of payload" for j, x in sorted(_by_joint(v, "rad_per_kg").items()))
        if name == "drift":
            return _describe_drift(v)
        if name == "camera-scale":
            s = v.get("camera-scale.depth_scale", 0.0)
            ax = ", ".join(f"{a:.3f}" for a in np.asarray(e.axis, dtype=float))
            return (f"depths along the camera axis ({ax}) read {abs(s) * 1000:.2f} mm per metre too "
                    f"{'long' if s > 0 else 'short'}")
        if name == "lens-distortion":
            k1, k2 = v.get("lens-distortion.k1", 0.0), v.get("lens-distortion.k2", 0.0)
            edge = k1 * 0.04 + k2 * 0.04**2  # r = 0.2, a marker near the edge of a typical view
            return (f"a residual radial distortion k1 = {k1:.3g}, k2 = {k2:.3g} (normalised image "
                    f"coordinates): at 0.2 from the image centre a marker is seen {abs(edge) * 1e3:.2f} "
                    f"mm per metre {'closer' if edge > 0 else 'farther'} than it is")
        if name in ("handeye", "marker"):
            t = [v.get(f"{name}.t{c}_mm") for c in "xyz"]
            w = [v.get(f"{name}.r{c}_rad") for c in "xyz"]
            frame = "base" if name == "handeye" else "measured-frame"
            ts = ", ".join(f"{c} {x:+.3f} mm" for c, x in zip("xyz", t) if x is not None)
            ws = ", ".join(f"{c} {1000 * x:+.3f} mrad" for c, x in zip("xyz", w) if x is not None)
            what = "camera-to-base transform" if name == "handeye" else "marker-on-flange transform"
            return f"the {what} is off by {', '.join(s for s in (ts, ws) if s)} ({frame} axes)"
    except (KeyError, ValueError, IndexError, ZeroDivisionError):
        pass
    return _parameter_words(res)


def _compliance_words(values: dict, stderr: dict) -> str:
    """The compliance effect's joints in words: deflection per N*m (per N) of gravity torque
    and stiffness; a compliance at its bound 0 (the fit holds one the data would make
    negative) as such, never a negative value."""
    parts = []
    for n, x in values.items():
        j = n.split(".")[1][1:]
        unit, per = ("mm", "N") if n.endswith("mm_per_N") else ("rad", "N*m")
        if x <= 0.0:  # held at its bound: the one sentence gravity's terms use
            parts.append(compliance_words(f"joint {j}", n.split(".", 1)[1], x, stderr.get(n)))
            continue
        amount = _deg(x) if unit == "rad" else f"{1000 * x:.3g} um"
        parts.append(f"joint {j} gives {amount} per {per} of gravity torque "
                     f"(stiffness {1.0 / x:.3g} {per}/{unit})")
    return "; ".join(parts)


def _describe_drift(v: dict) -> str:
    """A drift of joint zeros, or (``channel=length``) of the link lengths, in words."""
    parts = [f"joint {j}'s zero drifts by {_deg(2 * abs(x[0]))} from start to end of the session"
             for j, x in sorted(_by_joint(v, "T1_rad").items())]
    grow = v.get("drift.length_T1")
    if grow is not None:
        parts.append(f"the link lengths {'grow' if grow > 0 else 'shrink'} by {2e6 * abs(grow):.1f} "
                     "um per metre from start to end of the session (thermal expansion)")
    return "; ".join(parts)


def _parameter_words(res) -> str:
    return ", ".join(f"{n} = {x:.3g} {res.units.get(n, '')}" for n, x in res.values.items())


def _who(res, d) -> str:
    """Where a result acts, in words; ``d`` the diagnosis (its robot gives a hinge knot
    of a prismatic joint in mm, of a revolute one in deg)."""
    if res.cand.kind == "probe":
        kn = getattr(res.cand.effect, "knots", None)
        where = ""
        var = res.cand.variable
        if kn is not None and len(kn) == 2 and var.startswith("q") and var[1:].isdigit():
            prismatic = bool(d.model.robot.prismatic[int(var[1:]) - 1])
            at = f"{kn[0]:.1f} mm" if prismatic else f"{math.degrees(kn[0]):.1f} deg"
            where = f" (its slope changes at {at})"
        return f"joint {res.joints[0]} against {variable_words(res.cand.variable)}{where}"
    js = res.joints
    if not js:
        return "measurement" if res.name in MEASUREMENT_SIDE else "whole arm"
    return ("joint " if len(js) == 1 else "joints ") + "+".join(str(j) for j in js)


#: where the machine form of a suggestion is (the console shows short names only)
REPLAY = " (full spec: diagnosis.json; calibrate --effects-from FILE.json)"


def short_effects(d, s) -> str:
    """A suggestion by short name (``gravity``, ``harmonic:joints=3``), e.g.
    ``+ harmonic:joints=3`` (the machine spec with start values and knots goes to the JSON)."""
    return "+ " + short_spec(s.cand.term.spec())


def suggestion_dict(d, s) -> dict:
    """JSON entry of one suggestion."""
    cls = available_effects().get(s.name)
    held = _held_names(s)
    return {
        "effect": s.name,
        "joints": [int(j) for j in s.joints],
        "spec": s.spec,
        "short": short_spec(s.cand.term.spec()),
        "effects": d.effects_spec(s),
        "heldout_before_mm": s.heldout_before_mm,
        "heldout_after_mm": s.heldout_after_mm,
        "noise_floor_after_mm": s.floor_after_mm,
        "f_statistic": s.score.f_stat,
        "dof": [s.score.q + s.cand.extra_dof, max(s.score.dof_res - s.score.q - s.cand.extra_dof, 1)],
        "log10_p_value": s.score.log10_p,
        "p_value": s.score.p_value,
        "q_value": s.q_value,
        "absorption": s.score.absorption,
        "improvement_z": s.improvement_z,
        "folds": getattr(s.cand.effect, "cv_groups", "configuration"),
        "parameters": {n: {"value": x, "unit": s.units.get(n, ""), **({"at_bound": True} if n in held else {})
                           } for n, x in s.values.items()},  # at_bound: held at 0, not a normal estimate
        "explanation": cls.explanation if cls is not None else "",
        "description": describe_fit(s),
        **({"harmonics_stderr_cycles_per_rev": list(s.shape_stderr)}
           if getattr(s, "shape_stderr", None) else {}),
        **(_profile_dict(s.shape_profile) if getattr(s, "shape_profile", None) is not None else {}),
    }


def _held_names(s) -> set:
    """Parameters of a suggestion's refit held at their physical bound (a compliance the
    data would make negative, :mod:`calib.identify.bounds`)."""
    f = getattr(s, "refit", None)
    if f is None or getattr(f, "held", None) is None:
        return set()
    return {n for n, h in zip(f.model.param_names, f.held) if h}


def _profile_dict(prof) -> dict:
    """The harmonic number's profile for diagnosis.json / lab.json."""
    return {"harmonics_interval_95_cycles_per_rev": [prof.interval[0], prof.interval[1]],
            "harmonics_other_minima": [{"cycles_per_rev": h, "delta_chi2": d} for h, d in prof.others],
            "harmonics_profile_optimum_cycles_per_rev": prof.best}


def format_p(lp: float) -> str:
    """A p-value given as its log10, for tables (``3.2e-05``, ``<1e-300``)."""
    return "<1e-300" if lp < -300 else f"{10 ** lp:.1e}"


def floor_words(d) -> str:
    """``noise floor F mm (SOURCE)``: where the floor comes from, in a few words."""
    fc, noise = d.floor_check, d.noise
    if noise is None or fc is None or not noise.independent:
        return f"residual-based floor {d.noise_floor_mm:.4f} mm (no independent noise estimate)"
    return f"noise floor {d.noise_floor_mm:.4f} mm from {_source_words(noise.source)}"


def _systematic_words(d) -> str:
    """What a floor from the table's or the given sigmas does not contain: the measuring
    system's own systematic error (a motion capture's or a camera's calibration)."""
    if d.noise is None or d.noise.source not in ("table", "given"):
        return ""
    return (", or the measuring system has a systematic error (its own calibration: the motion "
            "capture's, the camera's) that this floor, the scatter of the measurements, does not "
            "contain")


def _source_words(source: str) -> str:
    return {"table": "the table's sigma columns", "given": "the given sigmas",
            "repeats": "repeated configurations"}.get(source, source)


def _ratio_words(d) -> str:
    fc = d.floor_check
    return (f"the held-out error {d.heldout_rms_mm:.4f} mm is {fc.ratio:.2f}x the {floor_words(d)} "
            f"({fc.interval_words()})")


def where_words(d) -> str:
    """Where the structure sits: the probes chosen (robot side), or else the strongest
    probe and whether the strongest candidates act on the measurement or on the arm."""
    if d.unexplained:
        where = "; ".join(_who(u, d) for u in d.unexplained[:3])
        return f"the lookup probes point to {where} (robot side)"
    parts = []
    if d.probes:
        p = d.probes[0]
        parts.append(f"the strongest lookup probe, {_who(p, d)}, is not significant alone "
                     f"(p {format_p(p.log10_p)})")
    meas = [r for r in d.results if r.name in MEASUREMENT_SIDE]
    robot = [r for r in d.results if r.name not in MEASUREMENT_SIDE]
    if meas and robot:
        m, r = meas[0], robot[0]
        side = "measurement side" if m.log10_p < r.log10_p else "robot side"
        best = m if side == "measurement side" else r
        parts.append(f"the strongest candidate is on the {side} ({best.name}, {_who(best, d)}, "
                     f"p {format_p(best.log10_p)})")
    return "; ".join(parts) if parts else "no candidate points anywhere"


def verdict(d) -> str:
    """The conclusion, one paragraph, after the outliers' sentence when rows were flagged.
    "At the noise floor" only with an independent floor and the held-out error within 1.3x
    of it (floor.py)."""
    first = outlier_words(getattr(d, "outliers", None))
    text = _verdict(d)
    return f"{first}\n{text}" if first else text


def _verdict(d) -> str:
    fc = d.floor_check
    if d.suggestions:
        s = d.suggestions[0]
        return (f"Add {s.name} ({_who(s, d)}): {short_effects(d, s)}{REPLAY}\n"
                f"  held-out error {s.heldout_before_mm:.4f} -> {s.heldout_after_mm:.4f} mm "
                f"({floor_words(d)}). {describe_fit(s)}.")
    if d.unexplained:
        lines = ["Structure beyond noise that no library effect explains:"]
        for x in d.unexplained[:3]:
            lines.append(f"  {_who(x, d)} (p {format_p(x.log10_p)}); absorb it empirically with "
                         f"{short_effects(d, x)}")
        part = [r for r in d.results if r.status == "partial"]
        if part:
            lines.append(f"  (closest library effect, {part[0].name} on {_who(part[0], d)}: "
                         f"{short_effects(d, part[0])}; {part[0].note})")
            if part[0].name == "gravity":  # its physics in values (compliances, masses), not a spec
                lines.append(f"  (its fit: {describe_fit(part[0])})")
        if fc is not None and fc.independent:
            lines.append(f"  {_ratio_words(d)[0].upper()}{_ratio_words(d)[1:]}.")
        return "\n".join(lines)
    if fc is None or not fc.independent:
        return (f"Nothing significant to add. No independent noise estimate: the held-out error is "
                f"{d.heldout_rms_mm:.4f} mm; the residual alone cannot tell noise from unmodelled "
                "structure. Give --sigma-pos-mm/--sigma-rot-rad (or per-row sigma columns), or "
                "measure some configurations more than once.")
    if fc.kind == "at floor":
        return f"At the noise floor, nothing to add: {_ratio_words(d)}."
    if fc.kind == "above floor":
        return (f"{fc.ratio:.2f} times the floor: unexplained structure remains. Nothing significant "
                f"to add, but {_ratio_words(d)}; {where_words(d)}. Either something is missing "
                "that no candidate describes, or the measurements are noisier than stated"
                + _systematic_words(d) + ".")
    return (f"Nothing significant to add, but {_ratio_words(d)}: the stated noise is larger than the "
            "scatter the model leaves (it may include systematic parts), so this floor cannot tell "
            "whether structure remains below it.")


def ordered_results(d) -> list:
    """Significant candidates for display: suggestions first (in order), then the partial
    ones, then the rest by significance."""
    rank = {"suggested": 0, "partial": 1, "no held-out gain": 2}
    order = {id(s): i for i, s in enumerate(d.suggestions)}
    return sorted([r for r in d.results if r.status != "not significant"],
                  key=lambda r: (rank.get(r.status, 3), order.get(id(r), 0), r.log10_p))


def diagnosis_text(d, max_rows: int = 12) -> str:
    """The outliers, the ranked table and the verdict."""
    lines = []
    if d.outliers is not None and d.outliers.rows:
        lines += [outlier_words(d.outliers)] + d.outliers.lines(max_rows=6) + [""]
    noise_src = d.noise.provenance if d.noise is not None else "estimated from the residuals"
    rows = f"{d.data.n_configurations} configurations"
    if d.data.n != d.data.n_configurations:
        rows += f" ({d.data.n} rows)"
    terms = " + ".join(short_spec(t.spec(), max_chars=40) for t in d.model.terms)
    terms = terms if len(terms) <= 90 else terms[:87] + "..."
    lines.append(f"{rows}, {d.model.robot.k} joints, model: {terms} "
                 f"({d.model.n_params} parameters)")
    floor = ("noise floor" if d.noise is not None and d.noise.independent else
             "residual-based floor (not independent)")
    lines.append(
        f"held-out position error {d.heldout_rms_mm:.4f} mm RMS (grouped {d.n_folds}-fold "
        f"cross-validation); {floor} {d.noise_floor_mm:.4f} mm (measurement noise "
        f"{d.noise_only_mm:.4f} mm; sigmas {d.sigma_pos_mm:.3g} mm / {d.sigma_rot_rad:.3g} rad, {noise_src})")
    if d.floor_check is not None and d.floor_check.independent:
        lines.append(f"held-out / floor {d.floor_check.ratio:.2f} ({d.floor_check.interval_words()})")
    lines.append(f"{d.n_candidates} candidates scored, false-discovery rate {d.fdr:g}")
    lines.append("")
    head = (f"{'#':>2} {'effect':<13} {'where':<14} {'p-value':>9} {'q-value':>8} {'absorbed':>8} "
            f"{'held-out before -> after':>26}  verdict")
    lines.append(head)
    shown = ordered_results(d)[:max_rows]
    if not shown:
        shown = d.results[: min(3, len(d.results))]
    for i, r in enumerate(shown, 1):
        ho = (f"{r.heldout_before_mm:.4f} -> {r.heldout_after_mm:.4f} mm"
              if r.heldout_after_mm is not None else "")
        lines.append(f"{i:>2} {r.name:<13} {_who(r, d):<14.14} {format_p(r.log10_p):>9} {r.q_value:>8.1e} "
                     f"{100 * r.score.absorption:>7.1f}% {ho:>26}  {r.status}")
    for r in shown:
        if r.status == "not separable":
            lines.append(f"   {r.name} on {_who(r, d)}: the model already mimics "
                         f"{100 * r.score.absorption:.1f} % of it (not separable from the terms it has)")
            break
    if d.unexplained:
        lines.append("")
        lines.append("Unexplained structure (empirical lookup tables, not physical effects):")
        for u in d.unexplained[:5]:
            lines.append(f"   {_who(u, d)}: p {format_p(u.log10_p)}")
    lines.append("")
    lines.append(verdict(d))
    return "\n".join(lines)


def result_dict(r) -> dict:
    """A candidate's row of the full report."""
    return {
        "spec": r.spec, "effect": r.name, "kind": r.cand.kind, "joints": [int(j) for j in r.joints],
        "variable": r.cand.variable, "status": r.status, "note": r.note,
        "log10_p_value": r.score.log10_p, "q_value": r.q_value, "f_statistic": r.score.f_stat,
        "directions": r.score.q, "absorption": r.score.absorption,
        "heldout_before_mm": r.heldout_before_mm, "heldout_after_mm": r.heldout_after_mm,
    }


def full_dict(d) -> dict:
    """Everything the diagnosis found (the report folder's diagnosis.json)."""
    out = d.to_json_dict()
    out.update({
        "verdict": verdict(d),
        "noise": {"sigma_pos_mm": d.sigma_pos_mm, "sigma_rot_rad": d.sigma_rot_rad,
                  "known": d.sigma_known, "measurement_part_mm": d.noise_only_mm,
                  **(d.noise.to_dict() if d.noise is not None else {})},
        "floor_check": d.floor_check.to_dict() if d.floor_check is not None else None,
        "model": [t.spec() for t in d.model.terms],
        "n_configurations": d.data.n,
        "false_discovery_rate": d.fdr,
        "candidates": [result_dict(r) for r in d.results],
        "probes": [result_dict(r) for r in d.probes[:40]],
        "unexplained": [{**result_dict(r), "effects": d.effects_spec(r),
                         "short": short_spec(r.cand.term.spec())} for r in d.unexplained],
        "timings_s": d.timings,
    })
    return out
