"""URDF robots: read the kinematic tree, pick the chain from a base link to a tip link.

Only what calibration needs is read: links with their inertials (mass, centre of mass),
joints of type revolute, continuous, prismatic and fixed with their ``origin`` (xyz, and
rpy as fixed-axis roll-pitch-yaw ``Rz(y) Ry(p) Rx(r)``), ``axis`` (default ``1 0 0``) and
``limit``. Lengths are converted from metres to mm; a prismatic joint's value is in mm, a
revolute joint's in rad. :meth:`UrdfChain.fk` composes the origins and joint motions
exactly as the URDF defines them; :mod:`calib.robot.urdf_convert` turns the chain into the MDH
:class:`~calib.robot.nominal.Robot` the model uses (and is tested against this FK).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib.utils import se3
from calib.utils.errors import InputError

M_TO_MM = 1000.0
SUPPORTED_TYPES = ("revolute", "continuous", "prismatic", "fixed")
MOVING_TYPES = ("revolute", "continuous", "prismatic")


@dataclass(frozen=True)
class UrdfJoint:
    """One URDF joint.

    ``T_parent_joint`` (4, 4): the joint frame in the parent link frame (mm), which is the
    child link frame at zero; ``axis`` (3,) unit vector in the joint frame; ``lower`` /
    ``upper``: limits (rad; mm for prismatic), None for continuous and fixed joints.
    """

    name: str
    type: str
    parent: str
    child: str
    T_parent_joint: np.ndarray
    axis: np.ndarray
    lower: float | None = None
    upper: float | None = None

    @property
    def moving(self) -> bool:
        return self.type in MOVING_TYPES

    def motion(self, q: np.ndarray) -> np.ndarray:
        """The joint's motion (n, 4, 4) for values q (n,) (rad, or mm if prismatic)."""
        q = np.asarray(q, dtype=float).reshape(-1)
        if self.type == "prismatic":
            return se3.make_T(None, q[:, None] * self.axis)
        return se3.make_T(se3.exp_so3(q[:, None] * self.axis), None)


@dataclass(frozen=True)
class UrdfInertial:
    """Mass (kg) and centre of mass (3,) in the link frame (mm)."""

    mass_kg: float
    com_mm: np.ndarray


@dataclass(frozen=True)
class UrdfModel:
    """The whole URDF tree: ``links`` (name -> inertial or None), ``joints`` by name, the
    source ``text`` and ``path``."""

    name: str
    links: dict
    joints: dict
    text: str
    path: str

    @property
    def joint_of_child(self) -> dict:
        """Child link name -> the joint that moves it."""
        return {j.child: j for j in self.joints.values()}

    def children(self, link: str) -> list[UrdfJoint]:
        """Joints whose parent is ``link``, in file order."""
        return [j for j in self.joints.values() if j.parent == link]

    @property
    def roots(self) -> list[str]:
        """Links that are no joint's child."""
        child = self.joint_of_child
        return [name for name in self.links if name not in child]

    def leaves_below(self, link: str) -> list[str]:
        """Links without children in the subtree of ``link`` (``link`` itself if a leaf)."""
        out, stack = [], [link]
        while stack:
            cur = stack.pop()
            kids = self.children(cur)
            if not kids:
                out.append(cur)
            stack.extend(reversed([j.child for j in kids]))
        return out

    def subtree(self, link: str) -> list[str]:
        """Every link of the subtree of ``link``, ``link`` first."""
        out, stack = [], [link]
        while stack:
            cur = stack.pop()
            out.append(cur)
            stack.extend(reversed([j.child for j in self.children(cur)]))
        return out

    def link_pose_at_zero(self, ancestor: str, link: str) -> np.ndarray:
        """Pose (4, 4) of ``link`` in ``ancestor`` with every joint at zero."""
        T = np.eye(4)
        child = self.joint_of_child
        cur = link
        while cur != ancestor:
            if cur not in child:
                raise ValueError(f"link '{link}' is not below '{ancestor}'")
            j = child[cur]
            T = j.T_parent_joint @ T
            cur = j.parent
        return T

    def chain(self, base: str | None = None, tip: str | None = None,
              source: str | None = None) -> UrdfChain:
        """The chain from ``base`` (default: the root) to ``tip`` (default: the one leaf
        below the base). Refuses, naming the candidates, when the choice is ambiguous."""
        where = source or self.path
        base = self._pick_base(base, where)
        tip = self._pick_tip(base, tip, where)
        path = []
        child = self.joint_of_child
        cur = tip
        while cur != base:
            if cur not in child:
                raise InputError(f"--tip '{tip}' is not below --base '{base}' in the tree "
                                 f"(leaves below '{base}': {', '.join(self.leaves_below(base))})",
                                 path=where)
            path.append(child[cur])
            cur = child[cur].parent
        path.reverse()
        bad = [j for j in path if j.type not in SUPPORTED_TYPES]
        if bad:
            raise InputError(f"joint '{bad[0].name}' has type '{bad[0].type}' (supported: "
                             f"{', '.join(SUPPORTED_TYPES)})", path=where)
        if not any(j.moving for j in path):
            raise InputError(f"no moving joint between '{base}' and '{tip}'", path=where)
        return UrdfChain(self, base, tip, tuple(path))

    def _pick_base(self, base, where) -> str:
        if base is not None:
            if base not in self.links:
                raise InputError(f"--base: no link '{base}' (links: {', '.join(self.links)})",
                                 path=where)
            return base
        roots = self.roots
        if len(roots) != 1:
            raise InputError(f"several root links ({', '.join(roots)}); choose one with --base",
                             path=where)
        return roots[0]

    def _pick_tip(self, base, tip, where) -> str:
        if tip is not None:
            if tip not in self.links:
                raise InputError(f"--tip: no link '{tip}' (leaves below '{base}': "
                                 f"{', '.join(self.leaves_below(base))})", path=where)
            return tip
        leaves = self.leaves_below(base)
        if len(leaves) != 1:
            raise InputError(f"several leaf links below '{base}' ({', '.join(leaves)}); "
                             "choose one with --tip", path=where)
        return leaves[0]


@dataclass(frozen=True)
class UrdfChain:
    """The joints (fixed ones included) from ``base`` to ``tip`` of ``model``."""

    model: UrdfModel
    base: str
    tip: str
    joints: tuple

    @property
    def moving(self) -> list[UrdfJoint]:
        """The moving joints, base first: the robot's joints 1..k."""
        return [j for j in self.joints if j.moving]

    def fk(self, q: np.ndarray) -> np.ndarray:
        """Pose (n, 4, 4) of the tip link in the base link (mm) for joint values q (n, k)
        (rad; mm for prismatic joints), composing origins and motions as the URDF does."""
        return self.link_frames(q)[-1]

    def link_frames(self, q: np.ndarray) -> list[np.ndarray]:
        """Pose (n, 4, 4) in the base link of the child link of every chain joint."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        moving = self.moving
        if q.shape[-1] != len(moving):
            raise ValueError(f"q has {q.shape[-1]} joints, the chain has {len(moving)}")
        T = np.broadcast_to(np.eye(4), (q.shape[0], 4, 4))
        out, i = [], 0
        for j in self.joints:
            T = T @ j.T_parent_joint
            if j.moving:
                T = T @ j.motion(q[:, i])
                i += 1
            out.append(T)
        return out


# ----------------------------------------------------------------------------- reading
def read_urdf(path) -> UrdfModel:
    """Parse a URDF file; every problem is an InputError naming the file and element."""
    path = Path(path)
    if not path.is_file():
        raise InputError("URDF file not found", path=path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise InputError(f"not a text file ({e})", path=path) from e
    return parse_urdf(text, str(path))


def parse_urdf(text: str, source: str = "URDF") -> UrdfModel:
    """:func:`read_urdf` from the URDF text (``source`` names it in messages)."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise InputError(f"not valid XML ({e})", path=source) from e
    if root.tag != "robot":
        raise InputError(f"root element is <{root.tag}>, expected <robot>", path=source)
    links = {}
    for el in root.findall("link"):
        name = el.get("name")
        if not name:
            raise InputError("a <link> has no name", path=source)
        if name in links:
            raise InputError(f"link '{name}' is defined twice", path=source)
        links[name] = _inertial(el, f"link '{name}'", source)
    joints = {}
    for el in root.findall("joint"):
        j = _joint(el, links, source)
        if j.name in joints:
            raise InputError(f"joint '{j.name}' is defined twice", path=source)
        joints[j.name] = j
    children = [j.child for j in joints.values()]
    dup = sorted({c for c in children if children.count(c) > 1})
    if dup:
        raise InputError(f"link '{dup[0]}' is the child of several joints", path=source)
    if not links:
        raise InputError("no <link> elements", path=source)
    return UrdfModel(str(root.get("name", "robot")), links, joints, text, source)


def _floats(text: str | None, n: int, what: str, source) -> np.ndarray:
    if text is None:
        return np.zeros(n)
    try:
        v = np.array([float(x) for x in text.split()])
    except ValueError:
        raise InputError(f"{what}: '{text}' is not {n} numbers", path=source) from None
    if v.size != n or not np.all(np.isfinite(v)):
        raise InputError(f"{what}: '{text}' is not {n} finite numbers", path=source)
    return v


def origin_transform(el, what: str, source) -> np.ndarray:
    """4x4 transform (mm) of an ``<origin xyz rpy>`` element (identity when absent)."""
    if el is None:
        return np.eye(4)
    xyz = _floats(el.get("xyz"), 3, f"{what} origin xyz", source) * M_TO_MM
    rpy = _floats(el.get("rpy"), 3, f"{what} origin rpy", source)
    return se3.transform_from_xyz_rpy(xyz, rpy)


def _inertial(link_el, what: str, source) -> UrdfInertial | None:
    el = link_el.find("inertial")
    if el is None:
        return None
    mass_el = el.find("mass")
    mass = 0.0
    if mass_el is not None:
        mass = float(_floats(mass_el.get("value"), 1, f"{what} mass", source)[0])
        if mass < 0:
            raise InputError(f"{what}: negative mass {mass}", path=source)
    com = origin_transform(el.find("origin"), f"{what} inertial", source)[:3, 3]
    return UrdfInertial(mass, com)


def _joint(el, links: dict, source) -> UrdfJoint:
    name = el.get("name")
    if not name:
        raise InputError("a <joint> has no name", path=source)
    kind = el.get("type")
    what = f"joint '{name}'"
    ends = {}
    for tag in ("parent", "child"):
        e = el.find(tag)
        link = None if e is None else e.get("link")
        if link is None:
            raise InputError(f"{what} has no <{tag} link=...>", path=source)
        if link not in links:
            raise InputError(f"{what}: {tag} link '{link}' is not defined", path=source)
        ends[tag] = link
    if el.find("mimic") is not None and kind in MOVING_TYPES:
        kind = f"{kind} with <mimic>"
    axis = _floats(el.find("axis").get("xyz") if el.find("axis") is not None else "1 0 0",
                   3, f"{what} axis", source)
    lower = upper = None
    if kind in MOVING_TYPES:
        norm = float(np.linalg.norm(axis))
        if norm == 0:
            raise InputError(f"{what}: axis is zero", path=source)
        axis = axis / norm
        lower, upper = _limits(el, kind, what, source)
    return UrdfJoint(name, str(kind), ends["parent"], ends["child"],
                     origin_transform(el.find("origin"), what, source), axis, lower, upper)


def _limits(el, kind: str, what: str, source) -> tuple[float, float]:
    """(lower, upper) in rad or mm; continuous joints get one turn, -pi..pi."""
    if kind == "continuous":
        return -math.pi, math.pi
    lim = el.find("limit")
    if lim is None or lim.get("lower") is None or lim.get("upper") is None:
        raise InputError(f"{what}: a {kind} joint needs <limit lower=... upper=...>", path=source)
    lo = float(_floats(lim.get("lower"), 1, f"{what} limit lower", source)[0])
    hi = float(_floats(lim.get("upper"), 1, f"{what} limit upper", source)[0])
    if hi <= lo:
        raise InputError(f"{what}: limit upper ({hi}) must be greater than lower ({lo})",
                         path=source)
    scale = M_TO_MM if kind == "prismatic" else 1.0
    return lo * scale, hi * scale
