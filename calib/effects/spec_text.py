"""The text of an effect spec: option values and an effect's spec string.

A spec is ``name`` or ``name:key=value:key=value``; list values join items with ``+``
(``backlash:joints=2+6``, ``harmonic:joints=3:harmonics=1+2``; a one-item list ends with
``+``). Only options that differ from the constructor's defaults are written, so that
parsing (:func:`calib.effects.registry.parse_spec`) a formatted spec gives the effect back.
This module knows nothing of the registry or of any effect class: :class:`Effect.spec`
and the registry's parser both build on it.
"""

from __future__ import annotations

import inspect


def parse_value(text: str):
    """A spec option value: int, float, true/false, none, text, or a ``+``-joined tuple."""
    if "+" in text:
        return tuple(parse_value(t) for t in text.split("+") if t)
    low = text.lower()
    if low in ("true", "yes", "on"):
        return True
    if low in ("false", "no", "off"):
        return False
    if low in ("none", "null"):
        return None
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


def format_value(v) -> str:
    """The spec text of an option value (inverse of :func:`parse_value`)."""
    if isinstance(v, tuple | list):
        return "+".join(format_value(x) for x in v) + ("+" if len(v) == 1 else "")
    if isinstance(v, bool):
        return "true" if v else "false"
    if v is None:
        return "none"
    if isinstance(v, float):
        return repr(v).replace("e+", "e")  # "+" joins list items: 1e+16 is written 1e16
    return str(v)


def format_spec(effect) -> str:
    """The spec string of ``effect`` (an :class:`~calib.effects.base.Effect`; options that
    differ from the defaults only)."""
    sig = inspect.signature(type(effect).__init__)
    parts = [effect.name]
    for key, value in effect.get_params().items():
        default = sig.parameters[key].default
        if default is not inspect.Parameter.empty and _same(value, default):
            continue
        parts.append(f"{key}={format_value(value)}")
    return ":".join(parts)


def _same(a, b) -> bool:
    if isinstance(a, tuple | list) and isinstance(b, tuple | list):
        return tuple(a) == tuple(b)
    return a == b


#: options that say which effect it is (its shape); the others (start values, knots, fitted
#: inertials, drop lists) are machine detail that model.json / lab.json / diagnosis.json keep
SHAPE_OPTIONS = ("joints", "pairs", "variable", "harmonics", "dofs", "order", "channel", "full",
                 "fixed", "mu_per_rad")


def short_spec(spec: str | None, max_chars: int = 60) -> str:
    """The readable name of a spec: the effect and its shape options only
    (``harmonic:joints=3``, ``lookup:joints=1:variable=q5``), at most ``max_chars``
    characters (a longer one ends in ``...``)."""
    if not spec:
        return ""
    parts = spec.split(":")
    keep = [parts[0]] + [p for p in parts[1:] if p.split("=")[0] in SHAPE_OPTIONS]
    out = ":".join(keep)
    return out if len(out) <= max_chars else out[: max_chars - 3] + "..."


def short_specs(specs, max_chars: int = 120) -> str:
    """Comma-joined :func:`short_spec` of several specs (a spec list or a comma string)."""
    items = specs.split(",") if isinstance(specs, str) else list(specs)
    out = ",".join(short_spec(s) for s in items if s)
    return out if len(out) <= max_chars else out[: max_chars - 3] + "..."
