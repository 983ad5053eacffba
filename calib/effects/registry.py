"""Effect registry and the ``--effects`` parser.

A spec is ``name`` or ``name:key=value:key=value`` (values: :mod:`calib.effects.spec_text`);
several specs are joined with commas on the command line; ``parse_spec(format_spec(e)) == e``.

Effects register with :func:`register_effect`: the built-in ones when the package
``calib.effects`` is imported (its ``__init__`` imports each effect module, whose class is
decorated), third-party ones with the same decorator or through the entry-point group
``elastocal.effects`` (value: ``module:Class``), loaded on first lookup. This module
imports no effect.
"""

from __future__ import annotations

import inspect
import logging
from importlib.metadata import entry_points

from calib.effects.base import Effect
from calib.effects.spec_text import format_spec, parse_value
from calib.utils.errors import InputError

__all__ = ["available_effects", "effect_from_dict", "effect_to_dict", "format_spec",
           "get_effect_class", "parse_effects", "parse_spec", "parse_value", "register_effect"]

log = logging.getLogger(__name__)

_REGISTRY: dict[str, type[Effect]] = {}
_ENTRY_POINTS_LOADED = False


def register_effect(cls: type[Effect]) -> type[Effect]:
    """Class decorator: make ``cls`` available by ``cls.name`` to specs and model files."""
    if not (isinstance(cls, type) and issubclass(cls, Effect)):
        raise TypeError("register_effect expects an Effect subclass")
    if not cls.name or not all(c.isalnum() or c in "-_" for c in cls.name):
        raise ValueError(f"{cls.__name__}.name must be a non-empty word, got {cls.name!r}")
    old = _REGISTRY.get(cls.name)
    if old is not None and old is not cls and old.__qualname__ != cls.__qualname__:
        raise ValueError(f"effect name '{cls.name}' is already taken by {old.__qualname__}")
    _REGISTRY[cls.name] = cls
    return cls


def _load_entry_points() -> None:
    global _ENTRY_POINTS_LOADED
    if _ENTRY_POINTS_LOADED:
        return
    _ENTRY_POINTS_LOADED = True
    for ep in entry_points(group="elastocal.effects"):
        try:
            cls = ep.load()
        except Exception as e:  # a broken plugin must not break the tool
            log.warning("effect plugin %s failed to load: %s", ep, e)
            continue
        register_effect(cls)


def available_effects() -> dict[str, type[Effect]]:
    """Name -> class of every registered effect (built-in and plugins)."""
    _load_entry_points()
    return dict(sorted(_REGISTRY.items()))


def get_effect_class(name: str) -> type[Effect]:
    effects = available_effects()
    if name not in effects:
        raise InputError(f"unknown effect '{name}' (available: {', '.join(effects)})")
    return effects[name]


def parse_spec(spec: str) -> Effect:
    """One effect from ``name[:key=value...]``; errors name the spec and the option."""
    spec = spec.strip()
    if not spec:
        raise InputError("empty effect spec")
    name, *opts = spec.split(":")
    cls = get_effect_class(name.strip())
    sig = inspect.signature(cls.__init__)
    allowed = [p for p in sig.parameters if p != "self"]
    kwargs = {}
    for opt in opts:
        if "=" not in opt:
            raise InputError(f"effect spec '{spec}': option '{opt}' must be key=value")
        key, val = (s.strip() for s in opt.split("=", 1))
        if key not in allowed:
            raise InputError(
                f"effect spec '{spec}': unknown option '{key}' "
                f"(options of {name}: {', '.join(allowed) or 'none'})"
            )
        kwargs[key] = parse_value(val)
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as e:
        raise InputError(f"effect spec '{spec}': {e}") from e


def parse_effects(text: str) -> list[Effect]:
    """Effects from a comma-separated list of specs (``"chebyshev:order=1,backlash:joints=6"``)."""
    return [parse_spec(s) for s in text.split(",") if s.strip()]


def effect_to_dict(effect: Effect) -> dict:
    """JSON-ready description: ``{"name": ..., "params": {...}}``."""
    params = {
        k: (list(v) if isinstance(v, tuple) else v) for k, v in effect.get_params().items()
    }
    return {"name": effect.name, "params": params}


def effect_from_dict(d: dict) -> Effect:
    """Inverse of :func:`effect_to_dict` (lists become tuples)."""
    cls = get_effect_class(d["name"])
    params = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d["params"].items()}
    return cls(**params)
