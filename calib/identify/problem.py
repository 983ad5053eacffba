"""The weighted least-squares problem every identification method solves.

Residuals are the pose errors ``[R^T dp (mm), log R (rad)]`` of all configurations, divided
by their measurement 1-sigma (per row when the table has ``sigma_pos_mm`` /
``sigma_rot_rad`` columns, else the problem's defaults), stacked to a vector of length 6n.
"""

from __future__ import annotations

import numpy as np

from ..errors import IdentifiabilityError

#: default 1-sigma of a measured pose when the table gives none (the paper's camera class)
DEFAULT_SIGMA_POS_MM = 0.05
DEFAULT_SIGMA_ROT_RAD = 1e-4


class Problem:
    """Whitened residual/Jacobian of ``model`` on ``data`` (a PoseTable with poses).

    Parameters
    ----------
    model : calib.model.Model (already bound to ``data``)
    data : PoseTable with measured poses
    sigma_pos_mm, sigma_rot_rad : float, used where the table has no per-row value
    """

    def __init__(self, model, data, sigma_pos_mm=None, sigma_rot_rad=None):
        if not data.has_poses:
            raise IdentifiabilityError(f"{data.source}: the table has no measured poses")
        self.model = model
        self.data = data
        sp = DEFAULT_SIGMA_POS_MM if sigma_pos_mm is None else float(sigma_pos_mm)
        sr = DEFAULT_SIGMA_ROT_RAD if sigma_rot_rad is None else float(sigma_rot_rad)
        if not (sp > 0 and sr > 0):
            raise ValueError("sigma_pos_mm and sigma_rot_rad must be positive")
        pos = data.sigma_pos_mm if data.sigma_pos_mm is not None else np.full(data.n, sp)
        rot = data.sigma_rot_rad if data.sigma_rot_rad is not None else np.full(data.n, sr)
        self.sigma = np.column_stack([pos, pos, pos, rot, rot, rot])  # (n, 6)
        self.sigma_pos_mm, self.sigma_rot_rad = sp, sr
        self.n_obs = 6 * data.n
        self.n_params = model.n_params
        if self.n_obs < self.n_params:
            need = -(-self.n_params // 6)
            raise IdentifiabilityError(
                f"{data.source}: {data.n} configurations give {self.n_obs} equations for "
                f"{self.n_params} parameters; at least {need} configurations are needed "
                f"(more than {2 * need} for a useful accuracy)"
            )
        self.groups = np.array([p.group for p in model.params])
        self.n_evals = 0

    def errors(self, p) -> np.ndarray:
        """Unweighted pose errors (n, 6), mm and rad."""
        self.n_evals += 1
        return self.model.residuals(p, self.data)

    def residual(self, p) -> np.ndarray:
        """Whitened residual vector (6n,)."""
        return (self.errors(p) / self.sigma).ravel()

    def residual_and_jacobian(self, p, exact: bool = True):
        """Whitened residual (6n,) and the Jacobian (6n, P) of the *model prediction*.

        The Gauss-Newton step solves ``J dp ~= r``. With ``exact`` the Jacobian is the exact
        derivative of the error (sign flipped), otherwise the plain twist Jacobian of the
        model (the paper's eq. 15), which is exact at zero residual.
        """
        self.n_evals += 1
        if exact:
            err, dE = self.model.residuals_and_jacobian(p, self.data)
            J = -dE
        else:
            from .. import se3

            T, J = self.model.predict_with_jacobian(p, self.data)
            err = se3.pose_error(T, self.data.T_0_K)
        r = (err / self.sigma).ravel()
        J = (J / self.sigma[:, :, None]).reshape(self.n_obs, self.n_params)
        return r, J

    def summary(self, p) -> dict:
        """Residual statistics of ``p``: RMS and median of the position error (mm), RMS of
        the rotation error (rad), and the whitened cost."""
        e = self.errors(p)
        pos = np.linalg.norm(e[:, :3], axis=1)
        rot = np.linalg.norm(e[:, 3:], axis=1)
        return {
            "pos_rms_mm": float(np.sqrt(np.mean(pos**2))),
            "pos_median_mm": float(np.median(pos)),
            "pos_max_mm": float(pos.max()),
            "rot_rms_rad": float(np.sqrt(np.mean(rot**2))),
            "cost": float(0.5 * np.sum((e / self.sigma) ** 2)),
        }
