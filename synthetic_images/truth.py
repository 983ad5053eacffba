"""The "true" robot of the synthetic world: nominal MDH + true geometric errors + Chebyshev
elasticity (scaled by the payload) + optional hidden effects.

This is a separate implementation of the physics from ``calib.model``: joint angles, the
Chebyshev series and the chain are evaluated here with explicit loops and formulas, so
that the identifier is never tested only against itself. It shares only the SE(3)
toolkit (``calib.utils.se3``) and the robot description (``calib.robot.nominal.Robot``).

Hidden effects (``HiddenEffect`` subclasses, registered by name) add physics the default
model does not have: extra joint-angle errors, extra link-parameter errors, or a map of
the measured pose (measurement-side errors). The model lab plants them to test diagnosis.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from calib.robot.nominal import Robot
from calib.utils import se3

__all__ = [
    "HIDDEN_EFFECTS",
    "HiddenEffect",
    "SimContext",
    "TrueRobot",
    "paper12_truth",
    "random_truth",
    "register_hidden",
]


@dataclass(frozen=True)
class SimContext:
    """What a hidden effect may use about the configurations being simulated.

    q_rad (n, k) commanded angles; direction (n, k) approach direction in {-1, 0, 1} from the
    ``seq`` order (first row from the all-zero home pose); seq (n,); time_s (n,) or None;
    load_kg (n,); robot the nominal description.
    """

    robot: Robot
    q_rad: np.ndarray
    direction: np.ndarray
    seq: np.ndarray
    time_s: np.ndarray | None
    load_kg: np.ndarray


class HiddenEffect:
    """Base class of effects the simulator can plant. Override what you need."""

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""

    def joint_offsets(self, ctx: SimContext) -> np.ndarray:
        """Extra joint-angle error (n, k) rad."""
        return np.zeros_like(ctx.q_rad)

    def link_offsets(self, ctx: SimContext) -> np.ndarray | None:
        """Extra ``[alpha, a, theta, d]`` errors (n, k, 4) (rad, mm, rad, mm), or None."""
        return None

    def map_measured(self, ctx: SimContext, T_0_K: np.ndarray) -> np.ndarray:
        """Measurement-side error applied to the true pose (n, 4, 4) (default none)."""
        return T_0_K

    def to_dict(self) -> dict:
        """``{"name": ..., <constructor argument>: <JSON value>, ...}`` (arrays and tuples
        as lists): the attributes are the constructor's keyword arguments."""
        return {"name": self.name, **{k: _plain(v) for k, v in vars(self).items()}}

    @classmethod
    def from_dict(cls, d: dict) -> HiddenEffect:
        """The effect :meth:`to_dict` wrote, built through the constructor of the class
        registered under ``d["name"]`` (lists come back as arrays). Raises ValueError for
        an unregistered name."""
        effect_cls = HIDDEN_EFFECTS.get(d["name"])
        if effect_cls is None:
            raise ValueError(f"hidden effect '{d['name']}' of the truth is not registered")
        kwargs = {k: (np.array(v) if isinstance(v, list) else v)
                  for k, v in d.items() if k != "name"}
        return effect_cls(**kwargs)


def _plain(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, tuple):
        return list(v)
    return v


HIDDEN_EFFECTS: dict[str, type[HiddenEffect]] = {}


def register_hidden(cls):
    """Class decorator registering a hidden effect under ``cls.name``."""
    HIDDEN_EFFECTS[cls.name] = cls
    return cls


def _chebyshev_T(x: np.ndarray, order: int) -> np.ndarray:
    """T_o(x) for o = 1..order via cos(o * arccos x) (|x| <= 1) -- a different route from
    the recurrence in calib.effects.chebyshev."""
    x = np.clip(np.asarray(x, dtype=float), -1.0, 1.0)
    t = np.arccos(x)
    return np.stack([np.cos(o * t) for o in range(1, order + 1)], axis=-1)


@dataclass
class TrueRobot:
    """Ground truth of an arm.

    d_alpha_rad, d_a_mm, d_d_mm, z0_rad : (k,) true geometric errors and zero offsets
    elastic_rad : (k, k, order) Chebyshev coefficients ``z_ijo`` at zero payload
        (joint i, angle of joint j, order o)
    elastic_per_kg : (k, k, order) rad/kg, change of the coefficients per kg of payload
    elastic_per_kg2 : (k, k, order) rad/kg^2, their curvature in the payload: the
        coefficients at ``m`` kg are ``Z0 + m * elastic_per_kg + m^2 * elastic_per_kg2``
        (a joint that stiffens as it is loaded has the two of opposite signs)
    hidden : list of HiddenEffect
    """

    robot: Robot
    d_alpha_rad: np.ndarray
    d_a_mm: np.ndarray
    d_d_mm: np.ndarray
    z0_rad: np.ndarray
    elastic_rad: np.ndarray
    elastic_per_kg: np.ndarray | None = None
    hidden: list = field(default_factory=list)
    elastic_per_kg2: np.ndarray | None = None

    @property
    def k(self) -> int:
        return self.robot.k

    @property
    def order(self) -> int:
        return self.elastic_rad.shape[2]

    def context(self, table) -> SimContext:
        """Simulation context of a PoseTable (configurations)."""
        return SimContext(
            robot=self.robot,
            q_rad=table.q_rad,
            direction=table.approach_direction(),
            seq=table.seq,
            time_s=table.time_s,
            load_kg=table.load_kg,
        )

    def joint_angle_errors(self, ctx: SimContext) -> np.ndarray:
        """True joint-angle error (n, k) rad: zero offset + load-scaled Chebyshev + hidden."""
        r = self.robot
        n, k = ctx.q_rad.shape
        xhat = 2.0 * (ctx.q_rad - r.min_rad) / (r.max_rad - r.min_rad) - 1.0
        T = _chebyshev_T(xhat, self.order)  # (n, k, order): T[c, j, o]
        Z = np.broadcast_to(self.elastic_rad, (n, k, k, self.order))
        m = ctx.load_kg[:, None, None, None]
        if self.elastic_per_kg is not None:
            Z = Z + m * self.elastic_per_kg
        if self.elastic_per_kg2 is not None:
            Z = Z + m**2 * self.elastic_per_kg2
        # dth[c, i] = z0[i] + sum_j sum_o Z[c, i, j, o] T[c, j, o]
        dth = self.z0_rad[None, :] + np.sum(Z * T[:, None, :, :], axis=(2, 3))
        for h in self.hidden:
            dth = dth + h.joint_offsets(ctx)
        return dth

    def frame_poses(self, table) -> np.ndarray:
        """True poses of every joint frame, (n, k + 1, 4, 4): ``[:, 0]`` is the base (identity),
        ``[:, i]`` frame i (after joint i's elementary motions, tool not applied)."""
        ctx = self.context(table)
        r = self.robot
        n, k = ctx.q_rad.shape
        dth = self.joint_angle_errors(ctx)
        link = np.zeros((n, k, 4))
        for h in self.hidden:
            lo = h.link_offsets(ctx)
            if lo is not None:
                link = link + lo
        out = np.empty((n, k + 1, 4, 4))
        T = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
        out[:, 0] = T
        for i in range(k):  # explicit elementary motions Rx Dx Rz Dz (eq. 2)
            alpha = r.alpha_rad[i] + self.d_alpha_rad[i] + link[:, i, 0]
            a = r.a_mm[i] + self.d_a_mm[i] + link[:, i, 1]
            theta = ctx.q_rad[:, i] + r.theta_rad[i] + dth[:, i] + link[:, i, 2]
            d = r.d_mm[i] + self.d_d_mm[i] + link[:, i, 3]
            zero = np.zeros(n)
            Dx = se3.make_T(p=np.column_stack([a, zero, zero]))
            Dz = se3.make_T(p=np.column_stack([zero, zero, d]))
            T = T @ se3.make_T(se3.rot_x(alpha)) @ Dx @ se3.make_T(se3.rot_z(theta)) @ Dz
            out[:, i + 1] = T
        return out

    def flange_poses(self, table) -> np.ndarray:
        """True pose of the measured frame (n, 4, 4) for the configurations of ``table``."""
        return self.frame_poses(table)[:, -1] @ self.robot.T_K_tool

    def measured_poses(self, table, sigma_pos_mm=0.0, sigma_rot_rad=0.0, rng=None) -> np.ndarray:
        """True poses after measurement-side hidden effects and Gaussian noise.

        Noise is a body twist in the measured frame with independent components of 1-sigma
        ``sigma_pos_mm`` (each of x, y, z) and ``sigma_rot_rad`` (each rotation component).
        """
        T = self.flange_poses(table)
        ctx = self.context(table)
        for h in self.hidden:
            T = h.map_measured(ctx, T)
        if sigma_pos_mm > 0 or sigma_rot_rad > 0:
            rng = np.random.default_rng(rng)
            v = rng.normal(scale=sigma_pos_mm, size=(T.shape[0], 3))
            w = rng.normal(scale=sigma_rot_rad, size=(T.shape[0], 3))
            T = T @ se3.make_T(se3.exp_so3(w), v)
        return T

    def pose_table(self, table, sigma_pos_mm=0.0, sigma_rot_rad=0.0, rng=None):
        """Copy of the configurations ``table`` with simulated measured poses."""
        return table.with_poses(self.measured_poses(table, sigma_pos_mm, sigma_rot_rad, rng))

    def to_dict(self) -> dict:
        """Ground truth in plain JSON form (rad, mm), keyed like the model's parameters."""
        k, order = self.k, self.order
        named = {}
        for i in range(k):
            j1 = i + 1
            named[f"mdh.j{j1}.d_alpha_rad"] = float(self.d_alpha_rad[i])
            named[f"mdh.j{j1}.d_a_mm"] = float(self.d_a_mm[i])
            named[f"mdh.j{j1}.d_d_mm"] = float(self.d_d_mm[i])
            named[f"chebyshev.j{j1}.z0_rad"] = float(self.z0_rad[i])
            for j in range(k):
                for o in range(order):
                    named[f"chebyshev.j{j1}.q{j + 1}_T{o + 1}_rad"] = float(
                        self.elastic_rad[i, j, o]
                    )
        return {
            "robot": self.robot.to_dict(),
            "parameters_at_zero_load": named,
            "elastic_per_kg": None if self.elastic_per_kg is None else self.elastic_per_kg.tolist(),
            "elastic_per_kg2": (None if self.elastic_per_kg2 is None
                                else self.elastic_per_kg2.tolist()),
            "hidden_effects": [h.to_dict() for h in self.hidden],
            "note": "ground truth of the synthetic world; never read by the identifier",
        }

    @classmethod
    def from_dict(cls, d: dict, source: str = "<memory>") -> TrueRobot:
        """The truth :meth:`to_dict` wrote (hidden effects through
        :meth:`HiddenEffect.from_dict`; their classes must be registered)."""
        robot = Robot.from_dict(d["robot"], source=source)
        k = robot.k
        named = d["parameters_at_zero_load"]
        order = 0
        while f"chebyshev.j1.q1_T{order + 1}_rad" in named:
            order += 1
        elastic = np.array([[[named[f"chebyshev.j{i + 1}.q{j + 1}_T{o + 1}_rad"]
                              for o in range(order)] for j in range(k)] for i in range(k)],
                           dtype=float).reshape(k, k, order)
        per_kg, per_kg2 = d.get("elastic_per_kg"), d.get("elastic_per_kg2")

        def vec(fmt):
            return np.array([named[fmt.format(i + 1)] for i in range(k)])

        return cls(
            robot=robot,
            d_alpha_rad=vec("mdh.j{}.d_alpha_rad"),
            d_a_mm=vec("mdh.j{}.d_a_mm"),
            d_d_mm=vec("mdh.j{}.d_d_mm"),
            z0_rad=vec("chebyshev.j{}.z0_rad"),
            elastic_rad=elastic,
            elastic_per_kg=None if per_kg is None else np.array(per_kg),
            hidden=[HiddenEffect.from_dict(h) for h in d.get("hidden_effects", [])],
            elastic_per_kg2=None if per_kg2 is None else np.array(per_kg2),
        )

    def elastic_at(self, load_kg: float) -> np.ndarray:
        """The Chebyshev coefficients (k, k, order) rad at a payload (kg)."""
        Z = np.array(self.elastic_rad, dtype=float)
        if self.elastic_per_kg is not None:
            Z = Z + load_kg * self.elastic_per_kg
        if self.elastic_per_kg2 is not None:
            Z = Z + load_kg**2 * self.elastic_per_kg2
        return Z

    def named_parameters(self, load_kg: float = 0.0) -> dict[str, float]:
        """True values keyed by the model's parameter names at a payload (kg)."""
        d = self.to_dict()["parameters_at_zero_load"]
        Z = self.elastic_at(load_kg)
        for i in range(self.k):
            for j in range(self.k):
                for o in range(self.order):
                    d[f"chebyshev.j{i + 1}.q{j + 1}_T{o + 1}_rad"] = float(Z[i, j, o])
        return d


def paper12_truth(robot: Robot | None = None) -> TrueRobot:
    """The paper's simulation truth (Table 3): every d_alpha -0.01 rad, d_a and d_d -2 mm,
    z0 0.01 rad, every elastic coefficient 0.002 rad, on the arm of Table 2."""
    from calib.robot.nominal import paper12_robot

    robot = robot or paper12_robot()
    k = robot.k
    return TrueRobot(
        robot=robot,
        d_alpha_rad=np.full(k, -0.01),
        d_a_mm=np.full(k, -2.0),
        d_d_mm=np.full(k, -2.0),
        z0_rad=np.full(k, 0.01),
        elastic_rad=np.full((k, k, 2), 0.002),
    )


def random_truth(
    robot: Robot,
    rng=None,
    order: int = 2,
    d_alpha_rad: float = 0.01,
    d_length_mm: float = 2.0,
    z0_rad: float = 0.01,
    elastic_rad: float = 0.002,
    elastic_per_kg: float = 0.0,
    hidden=(),
) -> TrueRobot:
    """Random truth of Table 3's size: each error uniform in +/- the given magnitude."""
    rng = np.random.default_rng(rng)
    k = robot.k

    def u(scale, shape):
        return rng.uniform(-scale, scale, size=shape)

    per_kg = None
    if elastic_per_kg:
        per_kg = u(elastic_per_kg, (k, k, order))
    return TrueRobot(
        robot=robot,
        d_alpha_rad=u(d_alpha_rad, k),
        d_a_mm=u(d_length_mm, k),
        d_d_mm=u(d_length_mm, k),
        z0_rad=u(z0_rad, k),
        elastic_rad=u(elastic_rad, (k, k, order)),
        elastic_per_kg=per_kg,
        hidden=list(hidden),
    )
