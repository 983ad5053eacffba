"""Model terms ("effects"): the paper's geometry and Chebyshev terms and the model-lab library.

Compose with ``+`` (``Chebyshev(order=2) + Backlash(joints=6)``), or parse specs
(``parse_effects("chebyshev:order=1,backlash:joints=6")``).
"""

from .base import Effect, EffectSum, Param
from .chebyshev import Chebyshev, chebyshev_basis
from .geometry import Geometry
from .registry import (
    available_effects,
    effect_from_dict,
    effect_to_dict,
    format_spec,
    get_effect_class,
    parse_effects,
    parse_spec,
    register_effect,
)

__all__ = [
    "Chebyshev",
    "Effect",
    "EffectSum",
    "Geometry",
    "Param",
    "available_effects",
    "chebyshev_basis",
    "effect_from_dict",
    "effect_to_dict",
    "format_spec",
    "get_effect_class",
    "parse_effects",
    "parse_spec",
    "register_effect",
]
