"""The nominal robot: MDH parameters, joint limits and tool, read from / written to robot.toml.

``robot.toml`` (format fixed by DESIGN.md) has one ``[[joint]]`` table per joint, base
first, with ``alpha_deg``, ``a_mm``, ``theta_deg`` (offset added to the command), ``d_mm``,
``min_deg``, ``max_deg`` and an optional ``name``; an optional top-level ``name`` and an
optional ``[tool]`` table (``x_mm y_mm z_mm rx_deg ry_deg rz_deg``, fixed-axis roll-pitch-yaw
``Rz(rz) Ry(ry) Rx(rx)``) giving the pose of the measured frame in the last joint frame.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import se3
from .errors import InputError
from .fileio import atomic_write_text
from .tablecells import plausible_limit

JOINT_KEYS = ("alpha_deg", "a_mm", "theta_deg", "d_mm", "min_deg", "max_deg")
TOOL_KEYS = ("x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg")


@dataclass(frozen=True)
class Robot:
    """Nominal serial arm in Modified DH form (paper eq. 2). Arrays have shape (k,).

    Angles are stored in rad and lengths in mm; ``T_K_tool`` is the pose (4x4) of the
    measured frame in the last joint frame (identity when robot.toml has no ``[tool]``).
    """

    alpha_rad: np.ndarray
    a_mm: np.ndarray
    theta_rad: np.ndarray
    d_mm: np.ndarray
    min_rad: np.ndarray
    max_rad: np.ndarray
    joint_names: tuple[str, ...] = ()
    name: str = "robot"
    T_K_tool: np.ndarray = field(default_factory=lambda: np.eye(4))

    def __post_init__(self):
        k = len(np.atleast_1d(self.alpha_rad))
        for f in ("alpha_rad", "a_mm", "theta_rad", "d_mm", "min_rad", "max_rad"):
            arr = np.array(getattr(self, f), dtype=float).reshape(-1)
            if arr.shape != (k,):
                raise ValueError(f"Robot.{f} has {arr.size} entries, expected {k}")
            arr.setflags(write=False)
            object.__setattr__(self, f, arr)
        names = tuple(self.joint_names) or tuple(f"joint{i + 1}" for i in range(k))
        if len(names) != k:
            raise ValueError(f"Robot.joint_names has {len(names)} entries, expected {k}")
        object.__setattr__(self, "joint_names", names)
        tool = np.array(self.T_K_tool, dtype=float)
        tool.setflags(write=False)
        object.__setattr__(self, "T_K_tool", tool)
        if np.any(self.max_rad <= self.min_rad):
            bad = int(np.argmax(self.max_rad <= self.min_rad)) + 1
            raise ValueError(f"joint {bad}: max_deg must be greater than min_deg")

    @property
    def k(self) -> int:
        """Number of joints."""
        return self.alpha_rad.size

    @property
    def has_tool(self) -> bool:
        return not np.allclose(self.T_K_tool, np.eye(4))

    def normalised_angles(self, q_rad: np.ndarray) -> np.ndarray:
        """Normalised joint angles in [-1, 1] inside the limits (paper eq. 3); q (n, k) rad."""
        q = np.asarray(q_rad, dtype=float)
        return 2.0 * (q - self.min_rad) / (self.max_rad - self.min_rad) - 1.0

    def within_limits(self, q_rad: np.ndarray, tol_rad: float = 1e-9) -> np.ndarray:
        """Boolean (n,) whether every joint of each configuration is inside its limits."""
        q = np.atleast_2d(q_rad)
        return np.all((q >= self.min_rad - tol_rad) & (q <= self.max_rad + tol_rad), axis=-1)

    def random_configurations(self, n: int, rng=None, margin: float = 0.0) -> np.ndarray:
        """``n`` uniform random configurations (n, k) rad inside the limits.

        ``margin`` (fraction of each range) keeps them away from the limits.
        """
        rng = np.random.default_rng(rng)
        span = self.max_rad - self.min_rad
        lo, hi = self.min_rad + margin * span, self.max_rad - margin * span
        return rng.uniform(lo, hi, size=(n, self.k))

    def fk(self, q_rad: np.ndarray) -> np.ndarray:
        """Nominal forward kinematics of the measured frame, (n, 4, 4), for q (n, k) rad."""
        from .kinematics import forward_kinematics

        return forward_kinematics(self, q_rad)

    def to_dict(self) -> dict:
        """Plain description in robot.toml units (deg, mm)."""
        joints = []
        for i in range(self.k):
            joints.append(
                {
                    "name": self.joint_names[i],
                    "alpha_deg": math.degrees(self.alpha_rad[i]),
                    "a_mm": float(self.a_mm[i]),
                    "theta_deg": math.degrees(self.theta_rad[i]),
                    "d_mm": float(self.d_mm[i]),
                    "min_deg": math.degrees(self.min_rad[i]),
                    "max_deg": math.degrees(self.max_rad[i]),
                }
            )
        out = {"name": self.name, "joint": joints}
        if self.has_tool:
            xyz, rpy = se3.xyz_rpy_from_transform(self.T_K_tool)
            out["tool"] = dict(zip(TOOL_KEYS, [*xyz.tolist(), *np.degrees(rpy).tolist()]))
        return out

    @classmethod
    def from_dict(cls, data: dict, source: str = "robot description") -> Robot:
        """Build from the robot.toml structure; errors name ``source`` and the joint/key."""
        joints = data.get("joint")
        if not isinstance(joints, list) or not joints:
            raise InputError("no [[joint]] tables found", path=source)
        known_top = {"name", "joint", "tool"}
        extra = sorted(set(data) - known_top)
        if extra:
            raise InputError(f"unknown top-level key(s) {extra}", path=source)
        vals = {key: [] for key in JOINT_KEYS}
        names = []
        for i, jt in enumerate(joints, start=1):
            if not isinstance(jt, dict):
                raise InputError(f"joint {i} is not a table", path=source)
            unknown = sorted(set(jt) - set(JOINT_KEYS) - {"name"})
            if unknown:
                raise InputError(
                    f"joint {i}: unknown key(s) {unknown} (expected {', '.join(JOINT_KEYS)})",
                    path=source,
                )
            for key in JOINT_KEYS:
                if key not in jt:
                    raise InputError(f"joint {i}: missing key '{key}'", path=source)
                v = jt[key]
                if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                    raise InputError(f"joint {i}: '{key}' must be a finite number", path=source)
                if abs(v) > plausible_limit(key):
                    raise InputError(f"joint {i}: '{key}' = {v:g} is out of the plausible range "
                                     f"(|value| <= {plausible_limit(key):g})", path=source)
                vals[key].append(float(v))
            names.append(str(jt.get("name", f"joint{i}")))
            if vals["max_deg"][-1] <= vals["min_deg"][-1]:
                raise InputError(f"joint {i}: max_deg must be greater than min_deg", path=source)
        tool = np.eye(4)
        if "tool" in data:
            t = data["tool"]
            if not isinstance(t, dict):
                raise InputError("[tool] must be a table", path=source)
            unknown = sorted(set(t) - set(TOOL_KEYS))
            if unknown:
                raise InputError(f"[tool]: unknown key(s) {unknown}", path=source)
            tv = []
            for key in TOOL_KEYS:
                v = t.get(key, 0.0)
                if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) \
                        or abs(v) > plausible_limit(key):
                    raise InputError(f"[tool]: '{key}' must be a finite number of plausible size "
                                     f"(|value| <= {plausible_limit(key):g})", path=source)
                tv.append(float(v))
            tool = se3.transform_from_xyz_rpy(tv[:3], np.radians(tv[3:]))
        return cls(
            alpha_rad=np.radians(vals["alpha_deg"]),
            a_mm=np.array(vals["a_mm"]),
            theta_rad=np.radians(vals["theta_deg"]),
            d_mm=np.array(vals["d_mm"]),
            min_rad=np.radians(vals["min_deg"]),
            max_rad=np.radians(vals["max_deg"]),
            joint_names=tuple(names),
            name=str(data.get("name", "robot")),
            T_K_tool=tool,
        )


def load_robot(path) -> Robot:
    """Read ``robot.toml``; any problem raises :class:`InputError` naming the file and joint."""
    path = Path(path)
    if not path.is_file():
        raise InputError("robot description not found", path=path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise InputError(f"not valid TOML ({e})", path=path) from e
    return Robot.from_dict(data, source=str(path))


def robot_toml_text(robot: Robot) -> str:
    """robot.toml text of ``robot`` (17 significant digits, round-trips exactly)."""
    d = robot.to_dict()
    lines = [f'name = "{d["name"]}"', ""]
    for jt in d["joint"]:
        lines.append("[[joint]]")
        lines.append(f'name = "{jt["name"]}"')
        for key in JOINT_KEYS:
            lines.append(f"{key} = {jt[key]!r}")
        lines.append("")
    if "tool" in d:
        lines.append("[tool]")
        for key in TOOL_KEYS:
            lines.append(f"{key} = {d['tool'][key]!r}")
        lines.append("")
    return "\n".join(lines)


def save_robot(path, robot: Robot) -> Path:
    """Write ``robot`` as robot.toml atomically."""
    return atomic_write_text(path, robot_toml_text(robot))


def paper12_robot(limit_deg: float = 90.0) -> Robot:
    """The paper's simulated 12-joint arm (Table 2) with +/-``limit_deg`` joint limits."""
    k = 12
    alpha = np.where(np.arange(k) % 2 == 0, -90.0, 90.0)
    a = np.where(np.arange(k) % 2 == 0, 100.0, 0.0)
    return Robot(
        alpha_rad=np.radians(alpha),
        a_mm=a,
        theta_rad=np.zeros(k),
        d_mm=np.zeros(k),
        min_rad=np.full(k, -math.radians(limit_deg)),
        max_rad=np.full(k, math.radians(limit_deg)),
        name="paper Table 2 (k=12)",
    )


def paper8_robot(limit_deg: float = 60.0) -> Robot:
    """The paper's experimental 8-joint arm (Table 4) with +/-``limit_deg`` joint limits."""
    k = 8
    alpha = [0.0] + [90.0 if i % 2 == 1 else -90.0 for i in range(1, k)]
    a = [117.16] + [0.0 if i % 2 == 1 else 110.0 for i in range(1, k)]
    return Robot(
        alpha_rad=np.radians(alpha),
        a_mm=np.array(a),
        theta_rad=np.zeros(k),
        d_mm=np.zeros(k),
        min_rad=np.full(k, -math.radians(limit_deg)),
        max_rad=np.full(k, math.radians(limit_deg)),
        name="paper Table 4 (k=8)",
    )
