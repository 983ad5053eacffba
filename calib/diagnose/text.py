"""The diagnosis in words a robot engineer reads, and its JSON form."""

from __future__ import annotations

import math

import numpy as np

from ..effects import available_effects
from ..effects.lookup import variable_words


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


def describe_fit(res) -> str:
    """One sentence about the fitted effect, from its refitted parameter values (the
    effect's own :meth:`~calib.effects.Effect.describe` when it has one), and what it does
    at the tool."""
    text = _describe_values(res)
    if res.tool_shift_mm is not None:
        worst, rms = res.tool_shift_mm
        text += f"; at the worst configuration it moves the tool by {worst:.3g} mm (RMS {rms:.3g} mm)"
    return text


def _describe_values(res) -> str:
    name, v, e = res.name, res.values, res.cand.term
    if res.refit is not None:
        own = e.describe(res.refit.model.robot, v, res.stderr)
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
                           f"{hh:g} cycles per revolution (period {360.0 / hh:.1f} deg)")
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
            return "; ".join(f"joint {j} gives {_deg(abs(x[0]))} per N*m of gravity torque "
                             f"(stiffness {1.0 / abs(x[0]):.3g} N*m/rad)" if x[0] else f"joint {j}: zero"
                             for j, x in sorted(_by_joint(v, "rad_per_Nm").items()))
        if name == "payload":
            return "; ".join(f"joint {j}'s elastic error changes by up to {_deg(float(np.sum(np.abs(x))))} "
                             "per kg of payload" for j, x in sorted(_by_joint(v, "rad_per_kg").items()))
        if name == "drift":
            return "; ".join(f"joint {j}'s zero drifts by {_deg(2 * abs(x[0]))} from start to end of "
                             "the session" for j, x in sorted(_by_joint(v, "T1_rad").items()))
        if name == "camera-scale":
            s = v.get("camera-scale.depth_scale", 0.0)
            ax = ", ".join(f"{a:.3f}" for a in np.asarray(e.axis, dtype=float))
            return (f"depths along the camera axis ({ax}) read {abs(s) * 1000:.2f} mm per metre too "
                    f"{'long' if s > 0 else 'short'}")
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
    return ", ".join(f"{n} = {x:.3g} {res.units.get(n, '')}" for n, x in v.items())


def _who(res) -> str:
    if res.cand.kind == "probe":
        kn = getattr(res.cand.effect, "knots", None)
        where = ""
        if kn is not None and len(kn) == 2 and res.cand.variable.startswith("q"):
            where = f" (its slope changes at {math.degrees(kn[0]):.1f} deg)"
        return f"joint {res.joints[0]} against {variable_words(res.cand.variable)}{where}"
    js = res.joints
    if not js:
        return "measurement"
    return ("joint " if len(js) == 1 else "joints ") + "+".join(str(j) for j in js)


def suggestion_dict(d, s) -> dict:
    """JSON entry of one suggestion."""
    cls = available_effects().get(s.name)
    return {
        "effect": s.name,
        "joints": [int(j) for j in s.joints],
        "spec": s.spec,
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
        "parameters": {n: {"value": x, "unit": s.units.get(n, "")} for n, x in s.values.items()},
        "explanation": cls.explanation if cls is not None else "",
        "description": describe_fit(s),
    }


def format_p(lp: float) -> str:
    """A p-value given as its log10, for tables (``3.2e-05``, ``<1e-300``)."""
    return "<1e-300" if lp < -300 else f"{10 ** lp:.1e}"


def verdict(d) -> str:
    """The conclusion, one paragraph."""
    ho, fl = d.heldout_rms_mm, d.noise_floor_mm
    if d.suggestions:
        s = d.suggestions[0]
        return (f"Add {s.name} ({_who(s)}): --effects {d.effects_spec(s)}\n"
                f"  held-out error {s.heldout_before_mm:.4f} -> {s.heldout_after_mm:.4f} mm "
                f"(noise floor {fl:.4f} mm). {describe_fit(s)}.")
    if d.unexplained:
        u = d.unexplained[0]
        lines = ["Structure beyond noise that no library effect explains:"]
        for x in d.unexplained[:3]:
            lines.append(f"  {_who(x)} (p {format_p(x.log10_p)}); absorb it empirically with "
                         f"--effects {x.spec}")
        part = [r for r in d.results if r.status == "partial"]
        if part:
            lines.append(f"  (closest library effect: {part[0].spec}; {part[0].note})")
        del u
        return "\n".join(lines)
    ratio = ho / fl if fl > 0 else float("inf")
    if d.sigma_known and ratio > 1.25:
        return (f"Nothing significant to add, but the held-out error is {ratio:.2f}x the noise floor "
                "computed from the given sigmas: the measurements may be noisier than stated.")
    return "At the noise floor, nothing to add."


def ordered_results(d) -> list:
    """Significant candidates for display: suggestions first (in order), then the partial
    ones, then the rest by significance."""
    rank = {"suggested": 0, "partial": 1, "no held-out gain": 2}
    order = {id(s): i for i, s in enumerate(d.suggestions)}
    return sorted([r for r in d.results if r.status != "not significant"],
                  key=lambda r: (rank.get(r.status, 3), order.get(id(r), 0), r.log10_p))


def diagnosis_text(d, max_rows: int = 12) -> str:
    """The ranked table and the verdict."""
    lines = []
    noise_src = "given" if d.sigma_known else "estimated from the residuals"
    lines.append(
        f"{d.data.n} configurations, {d.model.robot.k} joints, model: "
        f"{' + '.join(t.spec() for t in d.model.terms)} ({d.model.n_params} parameters)")
    lines.append(
        f"held-out position error {d.heldout_rms_mm:.4f} mm RMS (grouped {d.n_folds}-fold "
        f"cross-validation); noise floor {d.noise_floor_mm:.4f} mm (measurement noise "
        f"{d.noise_only_mm:.4f} mm; sigmas {d.sigma_pos_mm:.3g} mm / {d.sigma_rot_rad:.3g} rad, {noise_src})")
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
        lines.append(f"{i:>2} {r.name:<13} {_who(r):<14.14} {format_p(r.log10_p):>9} {r.q_value:>8.1e} "
                     f"{100 * r.score.absorption:>7.1f}% {ho:>26}  {r.status}")
    for r in shown:
        if r.status == "not separable":
            lines.append(f"   {r.spec}: the model already mimics {100 * r.score.absorption:.1f} % of it "
                         "(not separable from the terms it has)")
            break
    if d.unexplained:
        lines.append("")
        lines.append("Unexplained structure (empirical lookup tables, not physical effects):")
        for u in d.unexplained[:5]:
            lines.append(f"   {_who(u)}: p {format_p(u.log10_p)}")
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
                  "known": d.sigma_known, "measurement_part_mm": d.noise_only_mm},
        "model": [t.spec() for t in d.model.terms],
        "n_configurations": d.data.n,
        "false_discovery_rate": d.fdr,
        "candidates": [result_dict(r) for r in d.results],
        "probes": [result_dict(r) for r in d.probes[:40]],
        "unexplained": [result_dict(r) for r in d.unexplained],
        "timings_s": d.timings,
    })
    return out
