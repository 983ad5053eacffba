"""The weighted least-squares problem every identification method solves.

Residuals are the pose errors ``[R^T dp (mm), log R (rad)]`` of all configurations, divided
by their measurement 1-sigma (per row when the table has ``sigma_pos_mm`` /
``sigma_rot_rad`` columns, else the problem's defaults), stacked to a vector of length 6n.
Rows of a point table measure a position only: their rotation components are zero (and
carry no information); ``n_obs`` counts the measured components. A problem may carry row
weights (:meth:`Problem.with_row_weights`, the robust identification's IRLS weights): row
``i`` then enters residual and Jacobian times ``sqrt(w_i)``, and a row of weight 0 is left
out of the fit and of the residual statistics.

Correlated pose noise (:mod:`calib.identify.pose_noise`): a row's error may be ``e = A n``
with ``n`` independent of 1-sigma ``sigma`` (a unit-triangular mixing ``A`` (6, 6) per row,
which any full 6x6 covariance has, or the pivot model: a rotation about a point of the tool
frame). The whitened residual is then ``A^-1 e / sigma``, and ``A^-1 e`` (the error at the
pivot) is what ``r * sigma`` gives back; without a mixing (``decorrelate`` None) the path is
the plain per-component division.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from calib.utils import se3
from calib.utils.errors import IdentifiabilityError

#: default 1-sigma of a measured pose when the table gives none (the paper's camera class)
DEFAULT_SIGMA_POS_MM = 0.05
DEFAULT_SIGMA_ROT_RAD = 1e-4
#: Jacobian memory (MB) above which :meth:`Problem.linearise` assembles in row chunks
CHUNK_MB = 32.0


@dataclass(frozen=True)
class Linearisation:
    """Whitened residual and normal equations at one parameter vector.

    r : (m,) whitened residual; N : (P, P) ``J^T J``; g : (P,) ``J^T r``;
    J : (m, P) whitened Jacobian of the prediction, or None when assembled in chunks.
    """

    r: np.ndarray
    N: np.ndarray
    g: np.ndarray
    J: np.ndarray | None = None

    @property
    def cost(self) -> float:
        """Half the sum of squared whitened residuals."""
        return 0.5 * float(self.r @ self.r)


class Problem:
    """Whitened residual/Jacobian of ``model`` on ``data`` (a PoseTable with poses).

    Parameters
    ----------
    model : calib.model.Model (already bound to ``data``)
    data : PoseTable with measured poses
    sigma_pos_mm, sigma_rot_rad : float, used where the table has no per-row value
    pose_noise : None (independent components) or an object with ``mixing(data, sigma)`` giving
        ``(A_inv (n, 6, 6), sigma (n, 6) or None)``: the decorrelating transform of each row's
        error and, when not None, its 1-sigma in place of the table's and the defaults
    """

    def __init__(self, model, data, sigma_pos_mm=None, sigma_rot_rad=None, pose_noise=None):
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
        self.pose_noise = pose_noise
        self.decorrelate: np.ndarray | None = None  # (n, 6, 6) A^-1 per row, or None
        if pose_noise is not None:
            self.decorrelate, sig = pose_noise.mixing(data, self.sigma)
            if sig is not None:
                self.sigma = np.asarray(sig, dtype=float)
        self.observed = data.observed
        self.n_obs = int(self.observed.sum())
        self.n_params = model.n_params
        if self.n_obs < self.n_params:
            per_row = self.n_obs / max(data.n, 1)
            need = int(np.ceil(self.n_params / per_row))
            what = "configurations" if data.n == data.n_configurations else "rows"
            raise IdentifiabilityError(
                f"{data.source}: {data.n} {what} give {self.n_obs} equations for "
                f"{self.n_params} parameters; at least {need} {what} are needed "
                f"(more than {2 * need} for a useful accuracy)"
            )
        self.groups = np.array([p.group for p in model.params])
        self.n_evals = 0
        self.row_weight: np.ndarray | None = None  # None: every row at weight 1

    def with_row_weights(self, weight) -> Problem:
        """This problem with row ``i`` at weight ``weight[i]`` (n,) in [0, 1]: its whitened
        residual and Jacobian rows are multiplied by ``sqrt(weight[i])``; 0 leaves it out."""
        w = np.asarray(weight, dtype=float).reshape(-1)
        if w.shape != (self.data.n,) or not np.all((w >= 0) & (w <= 1)):
            raise ValueError(f"row weights must be {self.data.n} values in [0, 1]")
        out = copy.copy(self)
        out.row_weight = w
        return out

    @property
    def used_rows(self) -> np.ndarray:
        """(n,) bool: the rows with a positive weight."""
        return np.ones(self.data.n, bool) if self.row_weight is None else self.row_weight > 0

    @property
    def n_obs_used(self) -> int:
        """Measured components of the rows used."""
        return int(self.observed[self.used_rows].sum())

    def _weigh(self, r, J, rows=slice(None)):
        """``r`` (k, 6) and ``J`` (k, 6, P) (or None) of ``rows`` times sqrt(weight)."""
        if self.row_weight is None:
            return r, J
        sw = np.sqrt(self.row_weight[rows])
        return r * sw[:, None], None if J is None else J * sw[:, None, None]

    def whiten(self, err, J=None, rows=slice(None)):
        """Whitened errors ``A^-1 e / sigma`` (k, 6) of ``rows`` and, when ``J`` (k, 6, P) is
        given, the Jacobian transformed alike (else None); unweighted."""
        sig = self.sigma[rows]
        if self.decorrelate is not None:
            D = self.decorrelate[rows]
            err = np.einsum("kab,kb->ka", D, err)
            J = None if J is None else np.einsum("kab,kbp->kap", D, J)
        return err / sig, None if J is None else J / sig[:, :, None]

    def unwhiten(self, r, rows=slice(None)) -> np.ndarray:
        """Pose errors (k, 6) mm/rad of whitened residual rows ``r`` (k, 6)."""
        e = np.asarray(r, dtype=float) * self.sigma[rows]
        if self.decorrelate is None:
            return e
        return np.linalg.solve(self.decorrelate[rows], e[..., None])[..., 0]

    def errors(self, p) -> np.ndarray:
        """Unweighted pose errors (n, 6), mm and rad."""
        self.n_evals += 1
        return self.model.residuals(p, self.data)

    def residual(self, p) -> np.ndarray:
        """Whitened (and weighted) residual vector (6n,)."""
        return self._weigh(self.whiten(self.errors(p))[0], None)[0].ravel()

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
            T, J = self.model.predict_with_jacobian(p, self.data)
            err = se3.pose_error(T, self.data.T_0_K)
        r, J = self._weigh(*self.whiten(err, J))
        return r.ravel(), J.reshape(6 * self.data.n, self.n_params)

    @property
    def row_separable(self) -> bool:
        """Whether residual rows of a configuration depend only on that configuration once
        the model is bound (no effect reads the measurement order ``seq``), so that the
        Jacobian may be assembled in chunks of rows."""
        return not any("seq" in getattr(e, "needs", ()) for e in self.model.terms)

    def linearise(self, p, chunk_mb: float = CHUNK_MB, keep_jacobian: bool | None = None):
        """Residual and Gauss-Newton normal equations at ``p``, assembled in row chunks.

        Returns a :class:`Linearisation` with ``r`` (6n,), ``N = J^T J`` (P, P),
        ``g = J^T r`` (P,), and ``J`` (6n, P) when it was assembled whole (small problems,
        ``keep_jacobian=True``, or models that are not row-separable). Chunks hold about
        ``chunk_mb`` MB of Jacobian, so the peak memory of a large problem stays near
        ``chunk_mb`` plus the (P, P) matrices.
        """
        P = self.n_params
        rows_per_config = 6 * P * 8
        whole_mb = self.data.n * rows_per_config / 1e6
        if keep_jacobian is None:
            keep_jacobian = whole_mb <= chunk_mb
        if keep_jacobian or not self.row_separable or whole_mb <= chunk_mb:
            r, J = self.residual_and_jacobian(p)
            return Linearisation(r=r, N=J.T @ J, g=J.T @ r, J=J)
        N = np.zeros((P, P))
        g = np.zeros(P)
        r_parts = []
        self.n_evals += 1
        for r_c, J_c in self._chunks(p, chunk_mb):
            N += J_c.T @ J_c
            g += J_c.T @ r_c
            r_parts.append(r_c)
        return Linearisation(r=np.concatenate(r_parts), N=N, g=g, J=None)

    def _chunks(self, p, chunk_mb):
        P = self.n_params
        for idx, _, r_c, J_c in self.blocks(p, chunk_mb):
            r_c, J_c = self._weigh(r_c, J_c, idx)
            yield r_c.ravel(), J_c.reshape(6 * idx.size, P)

    def blocks(self, p, chunk_mb: float = CHUNK_MB):
        """Per-row blocks at ``p``, unweighted, in row chunks of about ``chunk_mb`` MB of
        Jacobian (one chunk when the model is not row-separable): yields ``(rows (k,),
        errors (k, 6) mm/rad, whitened residual (k, 6), whitened Jacobian (k, 6, P))``."""
        P = self.n_params
        step = max(1, int(chunk_mb * 1e6 // (6 * P * 8)))
        if not self.row_separable:
            step = self.data.n
        for start in range(0, self.data.n, step):
            idx = np.arange(start, min(start + step, self.data.n))
            sub = self.data if idx.size == self.data.n else self.data.subset(idx)
            err, dE = self.model.residuals_and_jacobian(p, sub)
            r, J = self.whiten(err, -dE, idx)
            yield idx, err, r, J

    def triangular_factor(self, p, chunk_mb: float = CHUNK_MB):
        """``(R, c)`` with ``|J x - r|^2 = |R x - c|^2 + const`` from a QR of ``[J r]``
        accumulated over row chunks (R upper triangular (P, P), c (P,))."""
        from scipy.linalg import qr

        P = self.n_params
        if not self.row_separable:
            r, J = self.residual_and_jacobian(p)
            chunks = [(r, J)]
        else:
            self.n_evals += 1
            chunks = self._chunks(p, chunk_mb)
        Ra = np.zeros((0, P + 1))
        for r_c, J_c in chunks:
            A = np.vstack([Ra, np.column_stack([J_c, r_c])])
            Ra = qr(A, mode="r", check_finite=False)[0][: P + 1]
        return np.triu(Ra[:P, :P]), Ra[:P, P].copy()

    def summary_from_residual(self, r) -> dict:
        """:meth:`summary` from a whitened (weighted) residual vector (no model evaluation)."""
        r = np.asarray(r).reshape(-1, 6)
        if self.row_weight is not None:
            w = self.row_weight
            r = r / np.sqrt(np.where(w > 0, w, 1.0))[:, None]
        return self._stats(self.unwhiten(r))

    def summary(self, p) -> dict:
        """Residual statistics of ``p`` over the rows used (weight > 0): RMS and median of
        the position error (mm), RMS of the rotation error (rad), and the whitened
        (weighted) cost."""
        return self._stats(self.errors(p))

    def _stats(self, e) -> dict:
        """RMS, median and max position error (mm) over the rows used (weight > 0), RMS
        rotation error over those of them that measure rotation (0 when none do), whitened
        (weighted) cost."""
        w = np.ones(e.shape[0]) if self.row_weight is None else self.row_weight
        used = w > 0
        pos = np.linalg.norm(e[used, :3], axis=1)
        rot = np.linalg.norm(e[used & self.observed[:, 3], 3:], axis=1)
        return {
            "pos_rms_mm": float(np.sqrt(np.mean(pos**2))),
            "pos_median_mm": float(np.median(pos)),
            "pos_max_mm": float(pos.max()),
            "rot_rms_rad": float(np.sqrt(np.mean(rot**2))) if rot.size else 0.0,
            "cost": float(0.5 * np.sum(w[:, None] * self.whiten(e)[0] ** 2)),
        }
