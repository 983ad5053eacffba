"""Finite-difference pose Jacobians for the tests (shared by the effect contract tests)."""

import numpy as np

from calib.utils import se3


def fd_pose_jacobian(model, p, data, h):
    """(n, 6, P) central differences of the pose error, step ``h`` (P,) per parameter."""
    T = model.predict(p, data)
    J = np.zeros((data.n, 6, p.size))
    for i in range(p.size):
        d = np.zeros_like(p)
        d[i] = h[i]
        J[:, :, i] = (se3.pose_error(T, model.predict(p + d, data))
                      - se3.pose_error(T, model.predict(p - d, data))) / (2 * h[i])
    return J
