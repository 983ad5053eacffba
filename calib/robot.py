"""The nominal robot: MDH parameters, joint limits and tool, read from / written to robot.toml.

``robot.toml`` (format fixed by DESIGN.md) has one ``[[joint]]`` table per joint, base
first, with ``alpha_deg``, ``a_mm``, ``theta_deg`` (offset added to the command), ``d_mm``,
``min_deg``, ``max_deg`` and an optional ``name``; an optional top-level ``name`` and an
optional ``[tool]`` table (``x_mm y_mm z_mm rx_deg ry_deg rz_deg``, fixed-axis roll-pitch-yaw
``Rz(rz) Ry(ry) Rx(rx)``) giving the pose of the measured frame in the last joint frame.

Robots converted from URDF (:mod:`calib.robot.urdf`) need a few more keys, all optional, which
model.json keeps: per joint ``type = "prismatic"`` (its command is added to ``d_mm``; its
limits are ``min_mm``/``max_mm``), Hayati's ``beta_deg`` and ``b_mm`` (parallel axes, see
:mod:`calib.robot.kinematics`), the link inertial ``mass_kg`` and ``com_mm`` (centre of mass in
the joint's MDH frame); a top-level ``[base]`` table (pose of MDH frame 0 in the robot's
base frame, same keys as ``[tool]``) and ``urdf`` (the source URDF, for export).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calib.tables.cells import plausible_limit
from calib.utils import se3
from calib.utils.errors import InputError
from calib.utils.fileio import atomic_write_text

JOINT_KEYS = ("alpha_deg", "a_mm", "theta_deg", "d_mm", "min_deg", "max_deg")
TOOL_KEYS = ("x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg")
#: optional per-joint keys (robots converted from URDF)
EXTRA_JOINT_KEYS = ("name", "type", "min_mm", "max_mm", "beta_deg", "b_mm", "mass_kg", "com_mm")
JOINT_TYPES = ("revolute", "prismatic")


@dataclass(frozen=True)
class Robot:
    """Nominal serial arm in Modified DH form (paper eq. 2). Arrays have shape (k,).

    Angles are stored in rad and lengths in mm. A prismatic joint's command is added to
    ``d_mm`` and its limits ``min_rad``/``max_rad`` are in mm (the names keep the revolute
    unit). ``T_base_0`` is the pose of MDH frame 0 in the robot's base frame and ``T_K_tool``
    the pose (4x4) of the measured frame in the last joint frame (both identity for a
    robot.toml without ``[base]``/``[tool]``). ``beta_rad``/``b_mm`` are Hayati's parameters
    of (nearly) parallel consecutive axes (zero for robot.toml robots).
    ``link_mass_kg`` (k,) and ``link_com_mm`` (k, 3) are the inertials of the link moved by
    each joint (everything rigidly attached to it), centre of mass in that joint's MDH
    frame; None when unknown. ``source`` describes where the robot came from (a URDF: its
    text, base and tip links), for export.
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
    joint_types: tuple[str, ...] = ()
    beta_rad: np.ndarray | None = None
    b_mm: np.ndarray | None = None
    T_base_0: np.ndarray = field(default_factory=lambda: np.eye(4))
    link_mass_kg: np.ndarray | None = None
    link_com_mm: np.ndarray | None = None
    source: dict | None = field(default=None, compare=False, repr=False)

    def __post_init__(self):
        k = len(np.atleast_1d(self.alpha_rad))
        for f in ("alpha_rad", "a_mm", "theta_rad", "d_mm", "min_rad", "max_rad", "beta_rad",
                  "b_mm", "link_mass_kg"):
            v = getattr(self, f)
            if v is None and f in ("beta_rad", "b_mm"):
                v = np.zeros(k)
            if v is None:
                continue
            arr = np.array(v, dtype=float).reshape(-1)
            if arr.shape != (k,):
                raise ValueError(f"Robot.{f} has {arr.size} entries, expected {k}")
            arr.setflags(write=False)
            object.__setattr__(self, f, arr)
        if self.link_com_mm is not None:
            com = np.array(self.link_com_mm, dtype=float).reshape(k, 3)
            com.setflags(write=False)
            object.__setattr__(self, "link_com_mm", com)
        if (self.link_mass_kg is None) != (self.link_com_mm is None):
            raise ValueError("Robot.link_mass_kg and link_com_mm go together")
        names = tuple(self.joint_names) or tuple(f"joint{i + 1}" for i in range(k))
        if len(names) != k:
            raise ValueError(f"Robot.joint_names has {len(names)} entries, expected {k}")
        object.__setattr__(self, "joint_names", names)
        types = tuple(self.joint_types) or ("revolute",) * k
        if len(types) != k or any(t not in JOINT_TYPES for t in types):
            raise ValueError(f"Robot.joint_types must be {k} of {JOINT_TYPES}, got {types}")
        object.__setattr__(self, "joint_types", types)
        for f in ("T_K_tool", "T_base_0"):
            T = np.array(getattr(self, f), dtype=float)
            T.setflags(write=False)
            object.__setattr__(self, f, T)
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

    @property
    def has_base(self) -> bool:
        return not np.allclose(self.T_base_0, np.eye(4))

    @property
    def prismatic(self) -> np.ndarray:
        """Boolean (k,): which joints are prismatic (command in mm, added to ``d``)."""
        return np.array([t == "prismatic" for t in self.joint_types])

    def joint_unit(self, j: int) -> str:
        """Unit of joint ``j``'s (1-based) command and errors: ``"rad"`` or ``"mm"``."""
        return "mm" if self.joint_types[j - 1] == "prismatic" else "rad"

    def normalised_angles(self, q_rad: np.ndarray) -> np.ndarray:
        """Normalised joint angles in [-1, 1] inside the limits (paper eq. 3); q (n, k) rad
        (mm for prismatic joints)."""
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
        from calib.robot.kinematics import forward_kinematics

        return forward_kinematics(self, q_rad)

    def to_dict(self) -> dict:
        """Plain description in robot.toml units (deg, mm); the optional keys only where
        they differ from a plain MDH robot."""
        joints = [self._joint_dict(i) for i in range(self.k)]
        out = {"name": self.name, "joint": joints}
        if self.has_tool:
            out["tool"] = _pose_dict(self.T_K_tool)
        if self.has_base:
            out["base"] = _pose_dict(self.T_base_0)
        if self.source is not None:
            out["urdf"] = dict(self.source)
        return out

    def _joint_dict(self, i: int) -> dict:
        prismatic = self.joint_types[i] == "prismatic"
        jt = {
            "name": self.joint_names[i],
            "alpha_deg": math.degrees(self.alpha_rad[i]),
            "a_mm": float(self.a_mm[i]),
            "theta_deg": math.degrees(self.theta_rad[i]),
            "d_mm": float(self.d_mm[i]),
        }
        if prismatic:
            jt.update(type="prismatic", min_mm=float(self.min_rad[i]), max_mm=float(self.max_rad[i]))
        else:
            jt.update(min_deg=math.degrees(self.min_rad[i]), max_deg=math.degrees(self.max_rad[i]))
        if self.beta_rad[i] != 0.0:
            jt["beta_deg"] = math.degrees(self.beta_rad[i])
        if self.b_mm[i] != 0.0:
            jt["b_mm"] = float(self.b_mm[i])
        if self.link_mass_kg is not None:
            jt["mass_kg"] = float(self.link_mass_kg[i])
            jt["com_mm"] = [float(v) for v in self.link_com_mm[i]]
        return jt

    @classmethod
    def from_dict(cls, data: dict, source: str = "robot description") -> Robot:
        """Build from the robot.toml structure; errors name ``source`` and the joint/key."""
        joints = data.get("joint")
        if not isinstance(joints, list) or not joints:
            raise InputError("no [[joint]] tables found", path=source)
        known_top = {"name", "joint", "tool", "base", "urdf"}
        extra = sorted(set(data) - known_top)
        if extra:
            raise InputError(f"unknown top-level key(s) {extra}", path=source)
        parsed = [_parse_joint(jt, i, source) for i, jt in enumerate(joints, start=1)]
        inertial = [p["mass_kg"] is not None for p in parsed]
        if any(inertial) and not all(inertial):
            raise InputError("mass_kg/com_mm must be given for every joint or none", path=source)

        def col(key):
            return np.array([p[key] for p in parsed], dtype=float)

        urdf = data.get("urdf")
        if urdf is not None and not isinstance(urdf, dict):
            raise InputError("'urdf' must be a table", path=source)
        return cls(
            alpha_rad=np.radians(col("alpha_deg")),
            a_mm=col("a_mm"),
            theta_rad=np.radians(col("theta_deg")),
            d_mm=col("d_mm"),
            min_rad=col("min"),
            max_rad=col("max"),
            joint_names=tuple(p["name"] for p in parsed),
            name=str(data.get("name", "robot")),
            T_K_tool=_parse_pose(data, "tool", source),
            joint_types=tuple(p["type"] for p in parsed),
            beta_rad=np.radians(col("beta_deg")),
            b_mm=col("b_mm"),
            T_base_0=_parse_pose(data, "base", source),
            link_mass_kg=col("mass_kg") if all(inertial) else None,
            link_com_mm=np.array([p["com_mm"] for p in parsed]) if all(inertial) else None,
            source=urdf,
        )


def _pose_dict(T: np.ndarray) -> dict:
    xyz, rpy = se3.xyz_rpy_from_transform(T)
    return dict(zip(TOOL_KEYS, [*xyz.tolist(), *np.degrees(rpy).tolist()]))


def _number(v, what: str, source, key: str = "") -> float:
    """A finite number of plausible size for ``key`` (its unit suffix, see
    :func:`calib.tables.cells.plausible_limit`)."""
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise InputError(f"{what} must be a finite number", path=source)
    if abs(v) > plausible_limit(key):
        raise InputError(f"{what} = {v:g} is out of the plausible range "
                         f"(|value| <= {plausible_limit(key):g})", path=source)
    return float(v)


def _parse_joint(jt, i: int, source) -> dict:
    """One ``[[joint]]`` table: its values in internal units (limits rad, or mm if prismatic)."""
    if not isinstance(jt, dict):
        raise InputError(f"joint {i} is not a table", path=source)
    kind = jt.get("type", "revolute")
    if kind not in JOINT_TYPES:
        raise InputError(f"joint {i}: type must be one of {', '.join(JOINT_TYPES)}, got {kind!r}",
                         path=source)
    limits = ("min_mm", "max_mm") if kind == "prismatic" else ("min_deg", "max_deg")
    required = ["alpha_deg", "a_mm", "theta_deg", "d_mm", *limits]
    allowed = (set(required) | set(EXTRA_JOINT_KEYS)) - {"min_mm", "max_mm"} | set(limits)
    unknown = sorted(set(jt) - allowed)
    if unknown:
        raise InputError(f"joint {i}: unknown key(s) {unknown} (expected {', '.join(required)})",
                         path=source)
    out = {"name": str(jt.get("name", f"joint{i}")), "type": kind}
    for key in required:
        if key not in jt:
            raise InputError(f"joint {i}: missing key '{key}'", path=source)
        out[key] = _number(jt[key], f"joint {i}: '{key}'", source, key)
    lo, hi = out[limits[0]], out[limits[1]]
    if hi <= lo:
        raise InputError(f"joint {i}: {limits[1]} must be greater than {limits[0]}", path=source)
    out["min"], out["max"] = (lo, hi) if kind == "prismatic" else (math.radians(lo), math.radians(hi))
    for key in ("beta_deg", "b_mm"):
        out[key] = _number(jt.get(key, 0.0), f"joint {i}: '{key}'", source, key)
    out["mass_kg"] = out["com_mm"] = None
    if "mass_kg" in jt or "com_mm" in jt:
        out["mass_kg"] = _number(jt.get("mass_kg"), f"joint {i}: 'mass_kg'", source)
        com = jt.get("com_mm")
        if not isinstance(com, list) or len(com) != 3:
            raise InputError(f"joint {i}: 'com_mm' must be a list of 3 numbers", path=source)
        out["com_mm"] = [_number(c, f"joint {i}: 'com_mm'", source) for c in com]
    return out


def _parse_pose(data: dict, key: str, source) -> np.ndarray:
    """The ``[tool]`` or ``[base]`` table as a 4x4 transform (identity when absent)."""
    if key not in data:
        return np.eye(4)
    t = data[key]
    if not isinstance(t, dict):
        raise InputError(f"[{key}] must be a table", path=source)
    unknown = sorted(set(t) - set(TOOL_KEYS))
    if unknown:
        raise InputError(f"[{key}]: unknown key(s) {unknown}", path=source)
    tv = [_number(t.get(k, 0.0), f"[{key}]: '{k}'", source, k) for k in TOOL_KEYS]
    return se3.transform_from_xyz_rpy(tv[:3], np.radians(tv[3:]))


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
    """robot.toml text of ``robot`` (17 significant digits, round-trips exactly; the URDF
    source, if any, is not written: export needs model.json)."""
    d = robot.to_dict()
    lines = [f"name = {_toml_string(d['name'])}", ""]
    for jt in d["joint"]:
        lines.append("[[joint]]")
        for key, v in jt.items():
            lines.append(f"{key} = {_toml_value(v)}")
        lines.append("")
    for table in ("tool", "base"):
        if table in d:
            lines.append(f"[{table}]")
            for key in TOOL_KEYS:
                lines.append(f"{key} = {d[table][key]!r}")
            lines.append("")
    return "\n".join(lines)


def _toml_string(s: str) -> str:
    return '"' + str(s).replace("\\", "\\\\").replace('"', '\\"') + '"'


def _toml_value(v) -> str:
    if isinstance(v, str):
        return _toml_string(v)
    if isinstance(v, list):
        return "[" + ", ".join(repr(float(x)) for x in v) + "]"
    return repr(v)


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
