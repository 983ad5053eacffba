"""Effect registry and the ``--effects`` spec language.

A spec is ``name`` or ``name:key=value:key=value``; list values join items with ``+``
(``backlash:joints=2+6``, ``harmonic:joints=3:harmonics=1+2``). Several specs are joined
with commas on the command line. Only options that differ from the defaults are printed
by :func:`format_spec`, so ``parse_spec(format_spec(e)) == e``.

Third-party effects register with :func:`register_effect` or through the entry-point group
``elastocal.effects`` (value: ``module:Class``), loaded on first lookup.
"""

from __future__ import annotations

import inspect
from importlib.metadata import entry_points

from ..errors import InputError
from .base import Effect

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
            import logging

            logging.getLogger(__name__).warning("effect plugin %s failed to load: %s", ep, e)
            continue
        register_effect(cls)


def available_effects() -> dict[str, type[Effect]]:
    """Name -> class of every registered effect (built-in and plugins)."""
    from . import library  # noqa: F401  (registers the built-in effects)

    _load_entry_points()
    return dict(sorted(_REGISTRY.items()))


def get_effect_class(name: str) -> type[Effect]:
    effects = available_effects()
    if name not in effects:
        raise InputError(f"unknown effect '{name}' (available: {', '.join(effects)})")
    return effects[name]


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


def _format_value(v) -> str:
    if isinstance(v, tuple | list):
        return "+".join(_format_value(x) for x in v) + ("+" if len(v) == 1 else "")
    if isinstance(v, bool):
        return "true" if v else "false"
    if v is None:
        return "none"
    if isinstance(v, float):
        return repr(v)
    return str(v)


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


def format_spec(effect: Effect) -> str:
    """The spec string of ``effect`` (options that differ from the defaults only)."""
    sig = inspect.signature(type(effect).__init__)
    parts = [effect.name]
    for key, value in effect.get_params().items():
        default = sig.parameters[key].default
        if default is not inspect.Parameter.empty and _same(value, default):
            continue
        parts.append(f"{key}={_format_value(value)}")
    return ":".join(parts)


def _same(a, b) -> bool:
    if isinstance(a, tuple | list) and isinstance(b, tuple | list):
        return tuple(a) == tuple(b)
    return a == b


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
