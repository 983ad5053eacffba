"""Model terms ("effects"): the paper's geometry and Chebyshev terms and the model-lab library.

Compose with ``+`` (``Chebyshev(order=2) + Backlash(joints=6)``), or parse specs
(``parse_effects("chebyshev:order=1,backlash:joints=6")``). The library (one module per
physical idea): harmonic, backlash, friction, load-friction, coupling, compliance, gravity,
payload, drift, thermal, camera-scale, lens-distortion, handeye, marker, plus the empirical
``lookup`` table; for point measurements the ``registration`` of the measuring frame and the
``tool-points`` (or a rigid ``tool-body``). Write your own by
subclassing :class:`Effect` and decorating it with :func:`register_effect` (or publish it
under the entry-point group ``elastocal.effects``); docs/model_lab.md has an example.

Importing this package registers the built-in effects: each import below loads one effect
module, whose class is decorated with :func:`register_effect` (the registry itself imports
no effect). A new built-in effect is one module and one import line here.
"""

from calib.effects.backlash import Backlash
from calib.effects.base import Effect, EffectSum, Param
from calib.effects.camera_scale import CameraScale
from calib.effects.chebyshev import Chebyshev, chebyshev_basis
from calib.effects.compliance import Compliance, gravity_torques
from calib.effects.coupling import Coupling
from calib.effects.drift import Drift
from calib.effects.friction import Friction
from calib.effects.geometry import Geometry
from calib.effects.gravity import Gravity
from calib.effects.handeye import HandEye
from calib.effects.harmonic import Harmonic
from calib.effects.lens_distortion import LensDistortion
from calib.effects.load_friction import LoadFriction
from calib.effects.lookup import Lookup
from calib.effects.marker import Marker
from calib.effects.payload import Payload
from calib.effects.registration import Registration
from calib.effects.registry import (
    available_effects,
    effect_from_dict,
    effect_to_dict,
    format_spec,
    get_effect_class,
    parse_effects,
    parse_spec,
    register_effect,
)
from calib.effects.thermal import Thermal
from calib.effects.tool_points import ToolBody, ToolPoints

#: the physical effects of the model lab (names fixed by the project)
LIBRARY = ("harmonic", "backlash", "friction", "load-friction", "coupling", "compliance", "gravity",
           "payload", "drift", "thermal", "camera-scale", "lens-distortion", "handeye", "marker")

__all__ = [
    "LIBRARY",
    "Backlash",
    "CameraScale",
    "Chebyshev",
    "Compliance",
    "Coupling",
    "Drift",
    "Effect",
    "EffectSum",
    "Friction",
    "Geometry",
    "Gravity",
    "HandEye",
    "Harmonic",
    "LensDistortion",
    "LoadFriction",
    "Lookup",
    "Marker",
    "Param",
    "Payload",
    "Thermal",
    "Registration",
    "ToolBody",
    "ToolPoints",
    "available_effects",
    "chebyshev_basis",
    "effect_from_dict",
    "effect_to_dict",
    "format_spec",
    "get_effect_class",
    "gravity_torques",
    "parse_effects",
    "parse_spec",
    "register_effect",
]
