"""Small helpers shared by the model-lab effects (joint lists, approach directions, ...)."""

from __future__ import annotations

import numpy as np

from calib.utils import se3


def as_tuple(v) -> tuple:
    """``None`` -> ``()``, scalar -> ``(v,)``, iterable -> tuple."""
    if v is None:
        return ()
    if isinstance(v, str | int | float | np.integer | np.floating):
        return (v,)
    return tuple(v)


def joint_list(joints, k: int) -> list[int]:
    """Sorted 1-based joint numbers from an int, an iterable or None (= all joints)."""
    if joints is None:
        return list(range(1, k + 1))
    out = []
    for j in as_tuple(joints):
        if isinstance(j, bool) or not isinstance(j, int | np.integer):
            raise ValueError(f"joint numbers must be integers, got {j!r}")
        if not 1 <= int(j) <= k:
            raise ValueError(f"joint {j} outside 1..{k}")
        out.append(int(j))
    if not out:
        raise ValueError("empty joint list")
    return sorted(set(out))


def joints_value(js) -> int | tuple[int, ...]:
    """Canonical ``joints`` option: a single int for one joint, a tuple otherwise."""
    js = sorted(set(int(j) for j in js))
    return js[0] if len(js) == 1 else tuple(js)


def approach_direction(data) -> np.ndarray:
    """Approach direction (n, k) in {-1, 0, +1}: sign of the move from the previous row in
    ``seq`` order (the first row from the all-zero home pose)."""
    return data.approach_direction()


def previous_angles(data) -> np.ndarray:
    """Commanded angles (n, k) rad of the configuration visited before each row (``seq``
    order; the all-zero home pose before the first)."""
    return data.previous_commands()


def theta_columns(J_mdh: np.ndarray, joints_idx, basis: np.ndarray) -> np.ndarray:
    """Twist columns (n, 6, m*b) of joint-angle terms ``dth_j = sum_b c_jb * basis[:, j, b]``.

    ``joints_idx`` are 0-based joints (m,), ``basis`` (n, m, b) the per-row multipliers.
    """
    Jt = J_mdh[:, :, joints_idx, 2]  # (n, 6, m)
    n = Jt.shape[0]
    return (Jt[..., None] * basis[:, None, :, :]).reshape(n, 6, -1)


def theta_offsets(n: int, k: int, joints_idx, values: np.ndarray) -> np.ndarray:
    """MDH offsets (n, k, 4) with ``values`` (n, m) added to theta of ``joints_idx``."""
    off = np.zeros((n, k, 4))
    off[:, joints_idx, 2] = values
    return off


def right_jacobian_so3(w: np.ndarray) -> np.ndarray:
    """Right Jacobian of SO(3) at rotation vectors ``w`` (..., 3): ``exp(w + dw) ~= exp(w)
    exp(Jr(w) dw)``."""
    return np.linalg.inv(se3.right_jacobian_inv_so3(w))


def unit(v, what: str) -> np.ndarray:
    v = np.asarray(v, dtype=float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) == 0:
        raise ValueError(f"{what} must be a non-zero 3-vector, got {v!r}")
    return v / np.linalg.norm(v)


def check_camera_mm(camera_mm) -> None:
    """ValueError unless ``camera_mm`` is None or a finite 3-vector (mm)."""
    if camera_mm is not None:
        c = np.asarray(camera_mm, dtype=float)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise ValueError(f"camera_mm must be a 3-vector in mm, got {camera_mm!r}")


def fmt_num(x: float) -> str:
    """Short number for names (``2``, ``2p5``)."""
    s = f"{float(x):g}"
    return s.replace(".", "p").replace("-", "m")


class JointAngleTerm:
    """Mixin for effects whose joint-angle error is linear in a per-joint basis,
    ``dth_j = sum_b c_jb * B[:, j, b]``: the subclass writes ``_basis(robot, data) ->
    (js, B)`` with ``js`` the 0-based joints (m,) and ``B`` (n, m, b); the parameters are
    ``c`` row by row (joint-major). List it before ``Effect`` among the bases."""

    def mdh_offsets(self, robot, data, p):
        js, B = self._basis(robot, data)
        return theta_offsets(data.n, robot.k, js, np.einsum("nmb,mb->nm", B, p.reshape(js.size, -1)))

    def pose_jacobian(self, robot, data, p, J_mdh):
        js, B = self._basis(robot, data)
        return theta_columns(J_mdh, js, B)


class DroppableTerm:
    """Mixin for terms with a ``drop`` option: local parameter names held at zero (the
    identifiable reduction of :mod:`calib.identify.reduce` leaves out what other terms
    already determine). The subclass writes ``_parameters_all(robot)``,
    ``_offsets_all(robot, data, p_all)`` and ``_jacobian_all(robot, data, p_all, J_mdh)``
    for its complete parameter list. List it before ``Effect`` among the bases."""

    def _kept(self, robot) -> tuple[np.ndarray, int]:
        names = [prm.name for prm in self._parameters_all(robot)]
        drop = {str(d) for d in as_tuple(self.drop)}
        unknown = sorted(drop - set(names))
        if unknown:
            raise ValueError(f"drop: no parameter {unknown[0]!r} in this term")
        return np.array([i for i, n in enumerate(names) if n not in drop], dtype=int), len(names)

    def parameters(self, robot):
        idx, _ = self._kept(robot)
        everything = self._parameters_all(robot)
        return [everything[i] for i in idx]

    def _expand(self, robot, p) -> np.ndarray:
        idx, n = self._kept(robot)
        full = np.zeros(n)
        full[idx] = p
        return full

    def mdh_offsets(self, robot, data, p):
        return self._offsets_all(robot, data, self._expand(robot, p))

    def pose_jacobian(self, robot, data, p, J_mdh):
        idx, _ = self._kept(robot)
        return self._jacobian_all(robot, data, self._expand(robot, p), J_mdh)[:, :, idx]

    def restrict(self, robot, keep):
        names = [prm.name for prm in self._parameters_all(robot)]
        kept = set(keep)
        drop = tuple(n for n in names if n not in kept)
        if len(drop) == len(names):
            return None
        return type(self)(**{**self.get_params(), "drop": drop or None})


def joint_label(robot, j: int) -> str:
    """Joint ``j``'s (1-based) name for sentences: the robot's joint name without a
    ``_joint`` suffix (``arm_6``), or "joint j" when the robot names none."""
    names = getattr(robot, "joint_names", None) or ()
    name = names[j - 1] if j - 1 < len(names) else ""
    if not name or name == f"joint{j}":
        return f"joint {j}"
    return name[:-6] if name.endswith("_joint") else name
