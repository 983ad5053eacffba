"""The effect interface: one small class per physical effect, composed with ``+``.

An effect owns named parameters (with units) and contributes to the model in one or both
of two channels:

1. **joint channel** -- additive offsets of every joint's MDH parameters
   ``[alpha (rad), a (mm), theta (rad), d (mm)]`` per configuration (``mdh_offsets``), with
   their pose Jacobian (``pose_jacobian``). Geometry errors, the paper's Chebyshev term,
   backlash, compliance... live here. The third column is the *joint variable*: theta of a
   revolute joint, d (mm) of a prismatic one (the fourth is then its fixed theta); two
   optional further columns are Hayati's ``beta`` (rad) and ``b`` (mm), see
   :mod:`calib.robot.kinematics`. A joint-angle effect therefore works on prismatic joints too;
   its parameter units follow ``robot.joint_unit(j)``.
2. **pose channel** -- a map applied to the predicted pose of the measured frame after the
   forward kinematics (``map_pose``), e.g. a residual hand-eye error or a camera scale, with
   its Jacobian (``map_pose_jacobian``) and the way it transforms upstream twists
   (``map_twist``).

Subclasses write a few methods; the shared base does naming, composition, validation and
serialisation. The constructor only stores its arguments (scikit-learn style); anything
learned from data goes through :meth:`Effect.bind`, which returns a new effect.

Twist convention: body twists ``[v (mm), w (rad)]`` of the measured frame (see calib.utils.se3).
"""

from __future__ import annotations

import copy
import inspect
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from calib.effects.spec_text import format_spec
from calib.effects.support import as_tuple, joint_list, joints_value
from calib.utils.errors import InputError

__all__ = ["Effect", "EffectSum", "Param"]


#: the one-sided 95 % normal quantile: a parameter held at its bound (``Param.lower``) is
#: reported with the upper limit bound + this many of its sigmas as if free
ONE_SIDED_Z95 = 1.645


@dataclass(frozen=True)
class Param:
    """One named parameter of an effect.

    ``name`` is local to the effect (``"j3.z0_rad"``); the model prefixes the effect's label
    (``"chebyshev.j3.z0_rad"``). ``unit`` is a human unit string. ``group`` tells the paper's
    adaptive method which weight it gets (``"alpha"``, ``"theta"``, ``"length"``).
    ``load_dependent`` marks elastic terms that change with the payload (paper Step 5).
    ``lower`` is a physical lower bound (same unit) or None: a compliance (1 / stiffness)
    cannot be negative, so the identification and the model lab hold an estimate that the
    data would put below it at the bound and say so (:mod:`calib.identify.bounds`).
    """

    name: str
    unit: str
    group: str = "theta"
    load_dependent: bool = False
    description: str = ""
    lower: float | None = None


class Effect:
    """Base class of model terms. Subclass, set ``name`` and ``explanation``, and implement
    :meth:`parameters` plus the channel methods you use."""

    #: registry name (what ``--effects`` accepts), e.g. ``"backlash"``
    name: ClassVar[str] = ""
    #: one sentence a robot engineer understands
    explanation: ClassVar[str] = ""
    #: data it needs besides joint angles: any of ``"seq"``, ``"time_s"``, ``"load_kg"``,
    #: ``"point"`` (point rows of a point table)
    needs: ClassVar[tuple[str, ...]] = ()
    #: whether ``mdh_offsets`` is linear in the parameters (enables shortcuts)
    linear: ClassVar[bool] = True
    #: how the model lab forms held-out folds for this effect: ``"configuration"`` (rows
    #: grouped by configuration) or ``"time"`` (contiguous blocks in time, for drifts)
    cv_groups: ClassVar[str] = "configuration"
    #: shape options the model lab searches over for this effect (harmonic number, capstan
    #: coefficient, ...): counted as extra degrees of freedom in its tests
    search_dof: ClassVar[int] = 0

    # -- identity -----------------------------------------------------------------
    @property
    def label(self) -> str:
        """Namespace of this effect's parameters (``name`` unless an instance sets more)."""
        return self.name

    def get_params(self) -> dict:
        """Constructor arguments (scikit-learn's ``get_params``), for specs and saving."""
        sig = inspect.signature(type(self).__init__)
        return {
            p: getattr(self, p)
            for p in sig.parameters
            if p != "self" and sig.parameters[p].kind is inspect.Parameter.POSITIONAL_OR_KEYWORD
        }

    def spec(self) -> str:
        """The string ``--effects`` accepts for this effect (``name:key=value:...``)."""
        return format_spec(self)

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({args})"

    def __eq__(self, other) -> bool:
        return type(self) is type(other) and _params_equal(self.get_params(), other.get_params())

    def __hash__(self) -> int:
        return hash((type(self).__name__, repr(self.get_params())))

    def __add__(self, other) -> EffectSum:
        return EffectSum([self]) + other

    def __radd__(self, other) -> EffectSum:
        if other == 0:  # sum([...]) support
            return EffectSum([self])
        return EffectSum([other]) + self

    # -- to implement ---------------------------------------------------------------
    def parameters(self, robot) -> list[Param]:
        """Named parameters for ``robot`` (list of :class:`Param`)."""
        raise TypeError(f"{type(self).__name__} must define parameters(robot) -> list[Param]")

    def bind(self, robot, data) -> Effect:
        """Copy of the effect with settings that depend on the training data fixed
        (for example a time origin). The default needs nothing and returns ``self``."""
        return self

    def check_data(self, data) -> None:
        """Raise :class:`calib.utils.errors.InputError` if ``data`` lacks what the effect needs."""
        for need in self.needs:
            if need == "time_s" and data.time_s is None:
                raise InputError(
                    f"effect '{self.spec()}' needs the 'time_s' column", path=data.source
                )

    # joint channel
    def mdh_offsets(self, robot, data, p: np.ndarray) -> np.ndarray | None:
        """Offsets (n, k, 4) of ``[alpha, a, theta, d]`` (rad, mm, rad, mm), or (n, k, 6)
        with ``beta, b``, or None (see the module docstring for prismatic joints)."""
        return None

    def mdh_jacobian(self, robot, data, p: np.ndarray) -> np.ndarray | None:
        """Dense derivative (n, k, 4, P) of :meth:`mdh_offsets` (used by the default
        :meth:`pose_jacobian`). Large effects override :meth:`pose_jacobian` instead."""
        return None

    def pose_jacobian(self, robot, data, p: np.ndarray, J_mdh: np.ndarray) -> np.ndarray:
        """Twist Jacobian (n, 6, P) of the measured frame w.r.t. this effect's parameters.

        ``J_mdh`` (n, 6, k, 6) is the twist Jacobian w.r.t. every joint's joint-channel
        columns (:func:`calib.robot.kinematics.mdh_twist_jacobian`).
        """
        D = self.mdh_jacobian(robot, data, p)
        if D is None:
            return np.zeros((J_mdh.shape[0], 6, p.size))
        D = np.broadcast_to(D, (J_mdh.shape[0],) + D.shape[-3:])
        return np.einsum("nrkc,nkcp->nrp", J_mdh[..., : D.shape[-2]], D)

    # -- model-lab hooks (optional; the defaults suit most effects) -------------------
    @classmethod
    def candidates(cls, robot, data) -> list[Effect]:
        """Instances the model lab tries on ``data``: by default one per joint when the
        constructor takes ``joints``, else the default instance (``[]`` if that fails).
        Return ``[]`` when the data cannot show the effect (e.g. a single payload)."""
        params = inspect.signature(cls.__init__).parameters
        try:
            if "joints" in params:
                return [cls(joints=j) for j in range(1, robot.k + 1)]
            return [cls()]
        except (TypeError, ValueError):
            return []

    @classmethod
    def search(cls, robot, data, score) -> list[Effect]:
        """Candidates whose options must be estimated from the residual (default none).

        ``score(effect) -> float`` rates an instance on the current residual (larger is
        better); see CameraScale for an example that estimates the camera axis.
        """
        return []

    def shape_scan(self, robot, data) -> tuple[str, list[tuple[float, Effect]]] | None:
        """The option whose value the lab reports (harmonic number, ...) and variants over its
        whole range as ``(option name, [(value, variant), ...])``, or None. The diagnosis
        says how well the data fix the option from the variants' scores."""
        return None

    def refine(self, robot, data) -> list[Effect]:
        """Nearby variants of a promising candidate (finer shape options) to try."""
        return []

    def joints_of(self, robot) -> list[int]:
        """1-based joints this instance acts on (``[]`` for measurement-side effects)."""
        if "joints" not in self.get_params():
            return []
        return joint_list(self.joints, robot.k)

    def merge(self, other: Effect) -> Effect:
        """One term doing the work of ``self`` and ``other`` (same effect, e.g. joints 2
        and 6 -> ``joints=2+6``). Raises ValueError when the options conflict."""
        a, b = self.get_params(), other.get_params()
        if type(other) is not type(self) or a.keys() != b.keys():
            raise ValueError(f"cannot merge '{self.spec()}' with '{other.spec()}'")
        rest_a = {k: v for k, v in a.items() if k != "joints"}
        rest_b = {k: v for k, v in b.items() if k != "joints"}
        if not _params_equal(rest_a, rest_b) or "joints" not in a:
            raise ValueError(f"cannot merge '{self.spec()}' with '{other.spec()}'")
        if a["joints"] is None or b["joints"] is None:
            return type(self)(**{**a, "joints": None})
        return type(self)(**{**a, "joints": joints_value(as_tuple(a["joints"]) + as_tuple(b["joints"]))})

    def shape_columns(self, robot, p: np.ndarray) -> Effect | None:
        """Shape options fitted by Gauss-Newton (default none): an effect, not meant for a
        model, whose parameters are small changes of this effect's shape options (link
        inertials, ...) and whose pose Jacobian is the change of this effect's contribution
        at its parameters ``p``. The model lab then estimates the options from the
        residual jointly with ``p`` and counts them as searched degrees of freedom."""
        return None

    def shape_step(self, robot, delta: np.ndarray) -> Effect:
        """This effect with its shape options moved by ``delta`` (laid out as the
        parameters of :meth:`shape_columns`). Only called for an effect whose
        :meth:`shape_columns` returns an effect: such an effect overrides both."""
        raise TypeError(f"{type(self).__name__} has no fitted shape options: shape_step is "
                        "defined together with shape_columns")

    def describe(self, robot, values: dict, stderr: dict) -> str | None:
        """The fitted term in words (``values``/``stderr``: full parameter name -> value,
        standard error), or None for the model lab's generic sentence."""
        return None

    def restrict(self, robot, keep: list[str]) -> Effect | None:
        """Variant with only the parameters named in ``keep`` (local names), or None when
        the effect cannot drop parameters. The lab uses it to leave out directions the
        model already has (e.g. hand-eye components the base geometry absorbs)."""
        return None

    # pose channel
    has_pose_map: ClassVar[bool] = False

    def map_pose(self, robot, data, p: np.ndarray, T: np.ndarray) -> np.ndarray:
        """Measured-frame poses (n, 4, 4) after this effect (default: unchanged)."""
        return T

    def map_pose_jacobian(self, robot, data, p: np.ndarray, T: np.ndarray) -> np.ndarray:
        """Twist Jacobian (n, 6, P) of :meth:`map_pose` w.r.t. this effect's parameters."""
        return np.zeros((T.shape[0], 6, p.size))

    def map_twist(self, robot, data, p: np.ndarray, T: np.ndarray, J: np.ndarray) -> np.ndarray:
        """How a twist (n, 6, M) of the input pose appears in the output of :meth:`map_pose`
        (default: unchanged, exact for maps that multiply on the left)."""
        return J


def _params_equal(a: dict, b: dict) -> bool:
    if a.keys() != b.keys():
        return False
    for key in a:
        va, vb = a[key], b[key]
        if isinstance(va, np.ndarray) or isinstance(vb, np.ndarray):
            if not np.array_equal(np.asarray(va), np.asarray(vb)):
                return False
        elif va != vb:
            return False
    return True


class ShapeStep(Effect):
    """Columns that move a term's shape options (not a model term: the model lab's shape
    fit uses them): built from the ``term`` at its parameters ``p``; ``target`` is the term
    with the moved options, whose spec this step stands for. Subclasses give
    :meth:`parameters` and :meth:`pose_jacobian`."""

    def __init__(self, term, p, target=None):
        self.term, self.p, self.target = term, p, target

    def get_params(self):
        return {}

    def retarget(self, target) -> ShapeStep:
        """The same columns, standing for ``target``: its spec is the target's."""
        return type(self)(self.term, self.p, target)

    def spec(self) -> str:
        return self.target.spec() if self.target is not None else self.name


class EffectSum:
    """A flat, duplicate-free sequence of effects (``a + b + c`` has three terms)."""

    def __init__(self, effects=()):
        flat: list[Effect] = []
        for e in effects:
            flat.extend(e.effects if isinstance(e, EffectSum) else [e])
        for e in flat:
            if not isinstance(e, Effect):
                raise TypeError(f"not an effect: {e!r}")
        labels = [e.label for e in flat]
        dup = sorted({lab for lab in labels if labels.count(lab) > 1})
        if dup:
            raise ValueError(
                f"effect(s) {dup} appear twice; merge their options into one term "
                "(for example joints=2+6)"
            )
        self.effects: tuple[Effect, ...] = tuple(flat)

    def __add__(self, other) -> EffectSum:
        others = other.effects if isinstance(other, EffectSum) else (other,)
        return EffectSum(self.effects + tuple(others))

    def __iter__(self):
        return iter(self.effects)

    def __len__(self) -> int:
        return len(self.effects)

    def __repr__(self) -> str:
        return " + ".join(repr(e) for e in self.effects) or "EffectSum()"

    def copy(self) -> EffectSum:
        return EffectSum([copy.deepcopy(e) for e in self.effects])
