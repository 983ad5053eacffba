"""Load-dependent friction: a direction-dependent lag that grows with the load on the joint."""

from __future__ import annotations

import numpy as np

from calib.effects.base import Effect, Param
from calib.effects.gravity import InertialModel, compliance_unit, prismatic_joints
from calib.effects.registry import register_effect
from calib.effects.support import (
    JointAngleTerm,
    approach_direction,
    as_tuple,
    joint_label,
    joint_list,
    joints_value,
)

VARIABLES = ("torque", "payload")


@register_effect
class LoadFriction(JointAngleTerm, InertialModel, Effect):
    """``dq_j = s_j (c_j + f_j |tau_j|)``: friction that grows with the joint's load.

    ``s_j`` is the approach direction (as for backlash: the error flips with the side the
    joint comes from), ``c_j`` the constant part (``load-friction.j<j>.coulomb_rad``; leave
    it out with ``coulomb=false`` next to a backlash term of the joint) and ``f_j`` its growth
    with the load: with ``variable="torque"`` per N*m of the joint's gravity torque
    ``|tau_j|`` (``load-friction.j<j>.rad_per_Nm``; the torque from the inertial options of
    :class:`~calib.effects.gravity.InertialModel`, as for the gravity effect), with
    ``variable="payload"`` per kg of payload (``load-friction.j<j>.rad_per_kg``). Bearings
    and gears press harder under load, so the joint stops further short of its command
    against the direction it moved. Prismatic joints: mm, mm per N, mm per kg.
    """

    name = "load-friction"
    explanation = (
        "Friction in the joint's bearings and gears that grows with the load they carry: the "
        "joint lags against its direction of motion, more when gravity or the payload "
        "presses on it."
    )
    needs = ("seq", "load_kg")

    def __init__(self, joints=None, variable="torque", coulomb=True, link_kg=None, com_mm=None,
                 centre=0.5, payload_com_mm=(0.0, 0.0, 0.0), gravity=(0.0, 0.0, -1.0)):
        self.joints = joints
        self.variable = variable
        self.coulomb = coulomb
        self.link_kg = link_kg
        self.com_mm = com_mm
        self.centre = centre
        self.payload_com_mm = payload_com_mm
        self.gravity = gravity

    def _check(self, robot) -> list[int]:
        if self.variable not in VARIABLES:
            raise ValueError(f"variable must be one of {', '.join(VARIABLES)}, got {self.variable!r}")
        if not isinstance(self.coulomb, bool):
            raise ValueError(f"coulomb must be true or false, got {self.coulomb!r}")
        self._check_inertials(robot)
        return joint_list(self.joints, robot.k)

    def _growth_name(self, robot, j: int) -> tuple[str, str]:
        if self.variable == "payload":
            u = "mm" if prismatic_joints(robot)[j - 1] else "rad"
            return f"{u}_per_kg", f"{u}/kg"
        return compliance_unit(robot, j)

    def parameters(self, robot):
        out = []
        for j in self._check(robot):
            u = "mm" if prismatic_joints(robot)[j - 1] else "rad"
            if self.coulomb:
                out.append(Param(f"j{j}.coulomb_{u}", u, group="theta",
                                 description=f"direction-dependent lag of joint {j} without load"))
            suffix, unit = self._growth_name(robot, j)
            what = "N*m of gravity torque" if self.variable == "torque" else "kg of payload"
            out.append(Param(f"j{j}.{suffix}", unit, group="theta",
                             description=f"growth of joint {j}'s lag per {what}"))
        return out

    def load(self, robot, data) -> np.ndarray:
        """The load variable (n, k): |gravity torque| of every joint, or the payload."""
        if self.variable == "payload":
            return np.broadcast_to(data.load_kg[:, None], (data.n, robot.k))
        return np.abs(self.joint_torques(robot, data))

    def _basis(self, robot, data):
        js = np.array(self._check(robot)) - 1
        s = approach_direction(data)[:, js]
        grow = s * self.load(robot, data)[:, js]
        B = np.stack([s, grow], axis=-1) if self.coulomb else grow[..., None]
        return js, B

    def torque_weights(self, robot, data, p):
        """``s_j f_j sign(tau_j)``: the lag's change per N*m of torque (torque variable)."""
        js = np.array(self._check(robot)) - 1
        if self.variable != "torque":
            return js, np.zeros((data.n, js.size))
        f = p.reshape(js.size, -1)[:, -1]
        s = approach_direction(data)[:, js]
        return js, s * f[None, :] * np.sign(self.joint_torques(robot, data)[:, js])

    def shape_columns(self, robot, p):
        return super().shape_columns(robot, p) if self.variable == "torque" else None

    @classmethod
    def candidates(cls, robot, data):
        js = cls().data_torque_joints(robot, data)
        out = [cls(joints=j) for j in js]
        if np.ptp(data.load_kg) > 0:
            out += [cls(joints=j, variable="payload") for j in range(1, robot.k + 1)]
        return out

    def merge(self, other):
        if type(other) is not type(self) or other.inertial_options() != self.inertial_options() or (
                other.variable, other.coulomb) != (self.variable, self.coulomb):
            raise ValueError(f"cannot merge '{self.spec()}' with '{other.spec()}'")
        if self.joints is None or other.joints is None:
            return self._with(joints=None)
        return self._with(joints=joints_value(as_tuple(self.joints) + as_tuple(other.joints)))

    def restrict(self, robot, keep):
        """Without the constant part when the model already has it (a backlash term)."""
        js = self._check(robot)
        grow = [j for j in js if f"j{j}.{self._growth_name(robot, j)[0]}" in keep]
        if not grow:
            return None
        const = any(n.startswith(f"j{j}.coulomb_") for j in grow for n in keep)
        return self._with(joints=joints_value(grow), coulomb=self.coulomb and const)

    def describe(self, robot, values: dict, stderr: dict) -> str:
        parts = []
        for j in self._check(robot):
            u = "mm" if prismatic_joints(robot)[j - 1] else "rad"
            c = values.get(f"load-friction.j{j}.coulomb_{u}")
            suffix = self._growth_name(robot, j)[0]
            f = values.get(f"load-friction.j{j}.{suffix}", 0.0)
            se = stderr.get(f"load-friction.j{j}.{suffix}")
            se_c = stderr.get(f"load-friction.j{j}.coulomb_{u}")
            scale, shown = (1000.0, "mrad") if u == "rad" else (1000.0, "um")
            pm = f" +/- {scale * se:.3g}" if se is not None and np.isfinite(se) else ""
            pm_c = f" +/- {scale * se_c:.3g}" if se_c is not None and np.isfinite(se_c) else ""
            per = {"torque": "per N*m of gravity torque" if u == "rad" else "per N of axial force",
                   "payload": "per kg of payload"}[self.variable]
            who = joint_label(robot, j)
            base = f"{who} lags against its motion by {scale * abs(c):.3g}{pm_c} {shown}" if c is not None \
                else f"{who} lags against its motion"
            parts.append(f"{base}, growing by {scale * abs(f):.3g}{pm} {shown} {per}")
        return "; ".join(parts)
