"""Write a calibration back into the user's URDF: corrected joint origins, nothing else.

The calibrated *rigid* geometry is the geometry term (``mdh``: every placement error) plus
each joint's constant zero offset (``chebyshev.j<i>.z0_*``). Each URDF link keeps its
constant pose in the MDH frame of the joint that moves it
(:func:`calib.robot.urdf_convert.link_in_mdh_frames`), so the calibrated link poses at zero
follow from the calibrated MDH frames, and each moving joint's ``<origin>`` becomes the
pose of its child link (at zero) in its parent link. Fixed joints, axes, limits,
inertials, meshes and comments are left as they are: the text of the file changes only
inside those ``<origin>`` elements. The base registration and the tool points are
metrology frames and are not written; configuration-dependent terms (Chebyshev beyond
``z0``, backlash, compliance, ...) cannot be expressed in a URDF and are listed as left out.
"""

from __future__ import annotations

import re

import numpy as np

from calib.robot.kinematics import N_OFFSETS, chain, link_parameters
from calib.robot.urdf import M_TO_MM, parse_urdf
from calib.robot.urdf_convert import link_in_mdh_frames, robot_from_urdf
from calib.utils import se3
from calib.utils.errors import InputError

#: the model's nominal robot must equal its embedded URDF's conversion to this (mm, rad)
NOMINAL_TOL = 1e-9
#: an origin that changes less than this (mm, and rad-sized matrix entries) keeps its text
UNCHANGED = 1e-12


def rigid_offsets(model, params) -> tuple[np.ndarray, list[str]]:
    """Constant joint-channel offsets (k, 6) of the calibrated rigid geometry, and the
    labels of the terms whose configuration-dependent part is left out."""
    robot = model.robot
    off = np.zeros((robot.k, N_OFFSETS))
    left_out = []
    for e in model.terms:
        p = np.asarray(params[model.slice_of(e.label)], dtype=float)
        if e is model.terms[0]:
            o = e.mdh_offsets(robot, None, p)
            if o is not None:
                off[:, : o.shape[-1]] += np.asarray(o).reshape(-1, robot.k, o.shape[-1])[0]
            continue
        z0 = {j: model.index(f"{e.label}.j{j}.z0_{robot.joint_unit(j)}")
              for j in range(1, robot.k + 1)
              if e.name == "chebyshev" and f"{e.label}.j{j}.z0_{robot.joint_unit(j)}"
              in model.param_names}
        for j, i in z0.items():
            off[j - 1, 2] += params[i]
        rest = len(p) - len(z0)
        if e.name not in ("registration", "tool-points") and rest > 0 and np.any(p != 0):
            left_out.append(e.label)
    return off, left_out


def calibrated_origins(model, params) -> tuple[dict, list[str]]:
    """``({joint name: origin (4, 4) in mm}, left-out terms)`` for the moving joints of the
    model's URDF chain."""
    robot = model.robot
    src = robot.source
    if not src or "text" not in src:
        raise InputError("the model's robot does not come from a URDF (robot.toml): nothing to "
                         "export into")
    ch = parse_urdf(src["text"], src.get("path", "URDF")).chain(src["base"], src["tip"])
    nominal = robot_from_urdf(ch)
    for f in ("alpha_rad", "a_mm", "theta_rad", "d_mm", "beta_rad", "b_mm"):
        if np.abs(getattr(nominal, f) - getattr(robot, f)).max() > NOMINAL_TOL:
            raise InputError(f"the model's robot differs from its embedded URDF ({f})")
    link_in_mdh = link_in_mdh_frames(ch, robot.T_base_0, robot)
    off, left_out = rigid_offsets(model, params)
    lp = link_parameters(robot, np.zeros((1, robot.k)), off[None])
    frames = chain(lp.alpha, lp.a, lp.theta, lp.d, lp.beta, lp.b, T_base=robot.T_base_0)[0]
    origins = {}
    parent_pose = np.eye(4)  # calibrated pose of the current link in the base link
    i = 0
    for j in ch.joints:
        if not j.moving:
            parent_pose = parent_pose @ j.T_parent_joint
            continue
        child = frames[i + 1] @ link_in_mdh[i]
        origin = se3.inv(parent_pose) @ child
        if np.abs(origin - j.T_parent_joint).max() > UNCHANGED:
            origins[j.name] = origin
        parent_pose = child
        i += 1
    return origins, left_out


def _origin_element(T: np.ndarray) -> str:
    xyz, rpy = se3.xyz_rpy_from_transform(T)
    return (f'<origin xyz="{" ".join(repr(float(v)) for v in xyz / M_TO_MM)}" '
            f'rpy="{" ".join(repr(float(v)) for v in rpy)}"/>')


def urdf_with_origins(text: str, origins: dict) -> str:
    """``text`` with the ``<origin>`` of each named joint replaced (inserted if absent)."""
    out = text
    for name, T in origins.items():
        pat = re.compile(r'(<joint\b[^>]*\bname\s*=\s*["\']' + re.escape(name) + r'["\'][^>]*>)'
                         r"(.*?)(</joint>)", re.DOTALL)
        m = pat.search(out)
        if m is None:
            raise InputError(f"joint '{name}' not found in the URDF text")
        body = m.group(2)
        origin = re.compile(r"<origin\b[^>]*?/>|<origin\b[^>]*>.*?</origin>", re.DOTALL)
        new = _origin_element(T)
        body = origin.sub(new, body, count=1) if origin.search(body) else f"\n    {new}{body}"
        out = out[: m.start(2)] + body + out[m.end(2):]
    return out


def export_urdf(model, params) -> tuple[str, dict]:
    """The calibrated URDF text and a summary (``changed`` joints, ``left_out`` terms)."""
    origins, left_out = calibrated_origins(model, params)
    text = urdf_with_origins(model.robot.source["text"], origins)
    return text, {"changed": sorted(origins), "left_out": left_out}
