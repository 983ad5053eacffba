"""Hidden effects by name: the ``name:key=value:key=value`` specs of ``--hidden`` and of a
scenario's ``hidden`` list, parsed into the registered :class:`~synthetic_images.truth.HiddenEffect`
classes (the model lab's planted effects register themselves on import of ``planted``)."""

from __future__ import annotations

import inspect

from calib.effects.registry import parse_value
from calib.utils.errors import InputError
from synthetic_images.truth import HIDDEN_EFFECTS


def hidden_effects_text() -> str:
    """One line per registered hidden effect: name and description."""

    try:
        from synthetic_images import planted  # noqa: F401
    except ImportError:
        pass
    lines = [f"  {n:<14s} {c.description}" for n, c in sorted(HIDDEN_EFFECTS.items())]
    return "hidden effects (--hidden NAME:key=value):\n" + ("\n".join(lines) or "  none registered")


def parse_hidden(spec: str):
    """``name`` or ``name:key=value:key=value`` (lists joined by ``+``) -> a HiddenEffect."""

    try:  # the model lab's planted effects register themselves on import
        from synthetic_images import planted  # noqa: F401
    except ImportError:
        pass
    name, *opts = spec.split(":")
    name = name.strip()
    if name not in HIDDEN_EFFECTS:
        avail = ", ".join(sorted(HIDDEN_EFFECTS)) or "none registered"
        raise InputError(f"--hidden: unknown hidden effect '{name}' (available: {avail})")
    kw = {}
    for o in opts:
        key, sep, val = o.partition("=")
        if not sep or not key.strip():
            raise InputError(f"--hidden {spec}: option '{o}' is not KEY=VALUE")
        kw[key.strip()] = parse_value(val.strip())
    cls = HIDDEN_EFFECTS[name]
    accepted = [k for k in inspect.signature(cls).parameters if k not in ("self", "args", "kwargs")]
    unknown = sorted(set(kw) - set(accepted))
    if unknown:
        raise InputError(f"--hidden {spec}: unknown option(s) {', '.join(unknown)} for '{name}' "
                         f"(accepted: {', '.join(accepted) or 'none'})")
    try:
        return cls(**kw)
    except (TypeError, ValueError) as e:
        raise InputError(f"--hidden {spec}: {e}") from None
