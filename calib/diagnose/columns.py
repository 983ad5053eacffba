"""Jacobian columns of candidate effects at the current fit, as if appended to the model.

A candidate enters the model after every existing term with its parameters at zero (every
effect is neutral at zero), so its columns are: its joint-channel twists passed through the
model's pose maps (hand-eye, marker, camera terms already in the model), plus its own
pose-map columns evaluated on the model's final prediction, turned into error columns as
the model does (a point row: the point's displacement in the measuring frame, no rotation
rows). One forward-kinematics pass
serves all candidates. ``Model.with_effects(c).twist_jacobian`` gives the same numbers
(tests check it) at many times the cost.
"""

from __future__ import annotations

import numpy as np

from calib.model import error_derivative
from calib.robot.kinematics import frames_and_jacobian


class ColumnFactory:
    """Twist and whitened columns of candidates at a fit ``(model, p, data, err, sigma)``."""

    def __init__(self, model, p, data, err, sigma):
        self.model, self.p, self.data, self.err, self.sigma = model, p, data, err, sigma
        robot = model.robot
        _, T, self.J_mdh = frames_and_jacobian(robot, data.q_rad, model.mdh_offsets(p, data))
        self.maps = []  # (effect, its parameters, pose entering the map)
        for e in model.terms:
            if e.has_pose_map:
                pe = p[model.slice_of(e.label)]
                self.maps.append((e, pe, T))
                T = e.map_pose(robot, data, pe, T)
        self.T_final = T

    def twists(self, effect) -> np.ndarray:
        """Twist columns (n, 6, q) of ``effect`` (bound, parameters at zero)."""
        robot, data = self.model.robot, self.data
        q = len(effect.parameters(robot))
        z = np.zeros(q)
        J = np.asarray(effect.pose_jacobian(robot, data, z, self.J_mdh), dtype=float)
        J = np.broadcast_to(J, (data.n, 6, q)).copy()
        if J.any():
            for e, pe, T_in in self.maps:
                J = e.map_twist(robot, data, pe, T_in, J)
            if effect.has_pose_map:
                J = effect.map_twist(robot, data, z, self.T_final, J)
        if effect.has_pose_map:
            J = J + effect.map_pose_jacobian(robot, data, z, self.T_final)
        return J

    def whitened(self, effects) -> tuple[np.ndarray, list[slice]]:
        """Whitened columns (m, sum q) of several effects and each one's column slice."""
        blocks, slices, start = [], [], 0
        for e in effects:
            t = self.twists(e)
            blocks.append(t)
            slices.append(slice(start, start + t.shape[2]))
            start += t.shape[2]
        if not blocks:
            return np.zeros((6 * self.data.n, 0)), []
        dE = error_derivative(self.err, self.T_final, np.concatenate(blocks, axis=2), self.data)
        A = (-dE / self.sigma[:, :, None]).reshape(self.data.n * 6, -1)
        return A, slices
