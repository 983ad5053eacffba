"""The elasto-geometric model: nominal robot + MDH geometry errors + a sum of effects.

``Model`` holds structure only (robot and effects); parameter values are a vector ``p``
passed in, laid out effect by effect in the order of :attr:`Model.param_names`. The first
term is always the MDH geometry (:class:`~calib.effects.Geometry`); the default effects are
the paper's second-order Chebyshev term.

    >>> model = Model(robot, Chebyshev(order=2) + Backlash(joints=6))   # doctest: +SKIP
    >>> T = model.predict(p, configs)          # (n, 4, 4) poses of the measured frame
    >>> J = model.twist_jacobian(p, configs)   # (n, 6, P) body twists per parameter
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.effects import Chebyshev, Effect, EffectSum, Geometry, Param
from calib.effects.registry import effect_from_dict, effect_to_dict, parse_effects
from calib.robot.kinematics import N_OFFSETS, frames_and_jacobian, frames_of
from calib.robot.nominal import Robot
from calib.utils import se3
from calib.utils.errors import InputError


@dataclass(frozen=True)
class ParamInfo:
    """A model parameter with its full name (``"chebyshev.j3.z0_rad"``)."""

    name: str
    unit: str
    effect: str
    group: str
    load_dependent: bool
    description: str = ""
    lower: float | None = None


def _as_effects(effects) -> list[Effect]:
    if effects is None:
        return [Chebyshev(order=2)]
    if isinstance(effects, str):
        return parse_effects(effects)
    if isinstance(effects, Effect):
        return [effects]
    return list(EffectSum(effects))


def _point_errors(T: np.ndarray, data) -> np.ndarray:
    """Pose errors (n, 6) of predictions ``T``: frame-K pose errors for pose rows,
    ``[y - y_pred (measuring frame), 0, 0, 0]`` for point rows."""
    err = se3.pose_error(T, data.T_0_K)
    points = data.is_point
    if np.any(points):
        err[points, :3] = data.T_0_K[points, :3, 3] - T[points, :3, 3]
        err[points, 3:] = 0.0
    return err


def error_derivative(err: np.ndarray, T: np.ndarray, J: np.ndarray, data) -> np.ndarray:
    """Derivative (n, 6, q) of the pose errors ``err`` (n, 6) of predictions ``T`` (n, 4, 4)
    w.r.t. parameters with body-twist Jacobian ``J`` (n, 6, q): frame-K pose-error
    derivative for pose rows; for point rows (``data.is_point``) the point's displacement
    in the measuring frame, ``-R J_v``, and zero rotation rows (not measured)."""
    dE = se3.pose_error_jacobian_correction(err, J)
    points = data.is_point
    if np.any(points):
        dE[points, :3] = -np.einsum("nij,njp->nip", T[points, :3, :3], J[points, :3])
        dE[points, 3:] = 0.0
    return dE


class Model:
    """Nominal robot + MDH geometry errors + effects (default: paper's order-2 Chebyshev).

    Parameters
    ----------
    robot : Robot
    effects : Effect, EffectSum, list of Effect, spec string, or None (paper's model)
    geometry : Effect, the rigid term (default ``Geometry()``: d_alpha, d_a, d_d per joint)
    """

    def __init__(self, robot: Robot, effects=None, geometry: Effect | None = None):
        self.robot = robot
        terms = [geometry if geometry is not None else Geometry()] + _as_effects(effects)
        self.terms: tuple[Effect, ...] = EffectSum(terms).effects
        self._build_layout()

    # -- layout ---------------------------------------------------------------------
    def _build_layout(self):
        infos: list[ParamInfo] = []
        slices = []
        start = 0
        for e in self.terms:
            params: list[Param] = e.parameters(self.robot)
            for prm in params:
                infos.append(
                    ParamInfo(
                        f"{e.label}.{prm.name}",
                        prm.unit,
                        e.label,
                        prm.group,
                        prm.load_dependent,
                        prm.description,
                        prm.lower,
                    )
                )
            slices.append(slice(start, start + len(params)))
            start += len(params)
        names = [i.name for i in infos]
        if len(set(names)) != len(names):
            dup = sorted({x for x in names if names.count(x) > 1})
            raise ValueError(f"duplicate parameter names {dup[:5]}")
        self.params: tuple[ParamInfo, ...] = tuple(infos)
        self._slices = tuple(slices)
        self._index = {n: i for i, n in enumerate(names)}

    @property
    def effects(self) -> tuple[Effect, ...]:
        """The effect terms after the geometry term."""
        return self.terms[1:]

    @property
    def param_names(self) -> list[str]:
        return [p.name for p in self.params]

    @property
    def param_units(self) -> list[str]:
        return [p.unit for p in self.params]

    @property
    def n_params(self) -> int:
        return len(self.params)

    def index(self, name: str) -> int:
        """Position of the parameter ``name`` in the vector (exact name, no substrings)."""
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"no parameter named '{name}'") from None

    def slice_of(self, effect_label: str) -> slice:
        for e, s in zip(self.terms, self._slices):
            if e.label == effect_label:
                return s
        raise KeyError(f"no effect '{effect_label}' in the model")

    def lower_bounds(self) -> np.ndarray:
        """Physical lower bounds (P,) of the parameters (``Param.lower``; -inf where none)."""
        return np.array([-np.inf if p.lower is None else float(p.lower) for p in self.params])

    def zeros(self) -> np.ndarray:
        """Parameter vector of the nominal robot (all errors zero)."""
        return np.zeros(self.n_params)

    def with_effects(self, *effects) -> Model:
        """New model with ``effects`` added (the Python one-liner of the model lab)."""
        extra = []
        for e in effects:
            extra += _as_effects(e) if not isinstance(e, Effect) else [e]
        return Model(self.robot, list(self.effects) + extra, geometry=self.terms[0])

    def without_effect(self, label: str) -> Model:
        return Model(
            self.robot, [e for e in self.effects if e.label != label], geometry=self.terms[0]
        )

    def bind(self, data) -> Model:
        """Model whose effects have fixed their data-dependent settings from ``data``."""
        for e in self.terms:
            e.check_data(data)
        m = Model.__new__(Model)
        m.robot = self.robot
        m.terms = tuple(e.bind(self.robot, data) for e in self.terms)
        m._build_layout()
        if m.param_names != self.param_names:
            raise RuntimeError("binding changed the parameter layout")
        return m

    def expand(self, p_sub: np.ndarray, sub: Model) -> np.ndarray:
        """Vector of this model filled from a sub-model's vector by parameter name."""
        p = self.zeros()
        for name, v in zip(sub.param_names, p_sub):
            if name in self._index:
                p[self._index[name]] = v
        return p

    # -- evaluation -----------------------------------------------------------------
    def _check(self, p, data):
        p = np.asarray(p, dtype=float)
        if p.shape != (self.n_params,):
            raise ValueError(f"parameter vector has shape {p.shape}, expected ({self.n_params},)")
        if data.k != self.robot.k:
            raise InputError(
                f"table has {data.k} joints but the robot has {self.robot.k}", path=data.source
            )
        return p

    def mdh_offsets(self, p: np.ndarray, data) -> np.ndarray:
        """Total joint-channel offsets (n, k, 6) from every term: ``[alpha, a, joint
        variable, other z parameter, beta, b]`` (see :mod:`calib.robot.kinematics`)."""
        p = self._check(p, data)
        off = np.zeros((data.n, self.robot.k, N_OFFSETS))
        for e, s in zip(self.terms, self._slices):
            o = e.mdh_offsets(self.robot, data, p[s])
            if o is not None:
                off[..., : o.shape[-1]] += o
        return off

    def joint_angle_errors(self, p: np.ndarray, data) -> np.ndarray:
        """Joint-variable errors (n, k) of all terms: rad (mm for prismatic joints)."""
        return self.mdh_offsets(p, data)[..., 2]

    def _frames(self, p, data):
        return frames_of(self.robot, data.q_rad, self.mdh_offsets(p, data))

    def _apply_pose_maps(self, p, data, T):
        for e, s in zip(self.terms, self._slices):
            if e.has_pose_map:
                T = e.map_pose(self.robot, data, p[s], T)
        return T

    def predict(self, p: np.ndarray, data) -> np.ndarray:
        """Predicted measured-frame poses ``T_0_K`` (n, 4, 4), mm."""
        p = self._check(p, data)
        frames = self._frames(p, data)
        T = frames[:, -1] @ self.robot.T_K_tool
        return self._apply_pose_maps(p, data, T)

    def predict_with_jacobian(self, p: np.ndarray, data) -> tuple[np.ndarray, np.ndarray]:
        """Predicted poses (n, 4, 4) and their body-twist Jacobian (n, 6, P)."""
        p = self._check(p, data)
        _, T, J_mdh = frames_and_jacobian(self.robot, data.q_rad, self.mdh_offsets(p, data))
        J = np.zeros((data.n, 6, self.n_params))
        for e, s in zip(self.terms, self._slices):
            if s.stop > s.start:
                J[:, :, s] = e.pose_jacobian(self.robot, data, p[s], J_mdh)
        # pose-channel maps, in order: each transforms the twists of what came before
        for e, s in zip(self.terms, self._slices):
            if not e.has_pose_map:
                continue
            J_own = e.map_pose_jacobian(self.robot, data, p[s], T)
            upstream = np.r_[0 : s.start, s.stop : self.n_params]
            J[:, :, upstream] = e.map_twist(self.robot, data, p[s], T, J[:, :, upstream])
            T = e.map_pose(self.robot, data, p[s], T)
            J[:, :, s] = J_own
        return T, J

    def twist_jacobian(self, p: np.ndarray, data) -> np.ndarray:
        """Body-twist Jacobian (n, 6, P): ``T(p + dp) ~= T(p) exp([J dp])``."""
        return self.predict_with_jacobian(p, data)[1]

    def residuals(self, p: np.ndarray, data) -> np.ndarray:
        """Pose errors (n, 6) ``[mm, mm, mm, rad, rad, rad]`` of measured vs predicted.

        A point row's error is ``y_measured - y_predicted`` in the measuring frame (mm) with
        a zero rotation part (not measured): unlike the pose error in frame K, it does not
        turn when the predicted hand turns about the point.
        """
        if not data.has_poses:
            raise InputError("table has no measured poses", path=data.source)
        return _point_errors(self.predict(p, data), data)

    def residuals_and_jacobian(self, p: np.ndarray, data) -> tuple[np.ndarray, np.ndarray]:
        """Pose errors (n, 6) and their exact derivative (n, 6, P) w.r.t. ``p``."""
        if not data.has_poses:
            raise InputError("table has no measured poses", path=data.source)
        T, J = self.predict_with_jacobian(p, data)
        err = _point_errors(T, data)
        return err, error_derivative(err, T, J, data)

    # -- description ------------------------------------------------------------------
    def describe(self) -> str:
        """One line per term, in words."""
        lines = [f"robot '{self.robot.name}' with {self.robot.k} joints, {self.n_params} parameters"]
        for e, s in zip(self.terms, self._slices):
            lines.append(f"  {e.spec():<32s} {s.stop - s.start:5d} parameters  {e.explanation}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {
            "robot": self.robot.to_dict(),
            "geometry": effect_to_dict(self.terms[0]),
            "effects": [effect_to_dict(e) for e in self.effects],
        }

    @classmethod
    def from_dict(cls, d: dict) -> Model:
        robot = Robot.from_dict(d["robot"], source="model file")
        return cls(
            robot,
            [effect_from_dict(e) for e in d["effects"]],
            geometry=effect_from_dict(d["geometry"]),
        )

    @classmethod
    def from_saved(cls, d: dict, source: str) -> tuple[Model, list[dict]]:
        """The model of a saved file (``d["model"]``) and its ``d["parameters"]`` entries in
        the model's order; InputError naming ``source`` when one is missing."""
        from calib.utils.errors import InputError

        model = cls.from_dict(d["model"])
        by_name = {p["name"]: p for p in d["parameters"]}
        missing = [n for n in model.param_names if n not in by_name]
        if missing:
            raise InputError(f"parameter '{missing[0]}' missing", path=source)
        return model, [by_name[n] for n in model.param_names]

    def __repr__(self) -> str:
        return f"Model({self.robot.name!r}, {' + '.join(e.spec() for e in self.terms)})"
