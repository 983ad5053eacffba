"""Column-scaled, rank-revealing solves of the linearised least-squares problem.

Every method works in *scaled* parameters ``z = D x`` where ``D`` holds the column norms of
the whitened Jacobian, so millimetre and radian parameters weigh alike. A decomposition of
the scaled problem is computed once per linearisation; a step for any Levenberg-Marquardt
damping ``lam`` then solves ``(Js^T Js + lam I) dz = Js^T r``.

Two routes:

* **Gram route** (fast, low memory): Cholesky factor of the scaled normal matrix
  ``Ns = Js^T Js``, which can be accumulated in row chunks, with LAPACK's condition
  estimate. Used when ``Ns`` is positive definite with a scaled condition number of ``J``
  below ``GRAM_COND_MAX`` (1e5): squaring it costs at most ~1e-6 relative accuracy of one
  step, and Gauss-Newton re-linearises with exact residuals, so the iterations still
  converge to the exact optimum. (The paper's "J^T J positive definite" test of M1 is this
  factorisation succeeding.)
* **SVD route** (exact rank revealing): ``Js = U S V^T`` of the Jacobian itself, or of the
  triangular factor of a chunked QR when the Jacobian was not kept; singular values below
  ``rcond * s_max`` are dropped (a combination the data cannot determine gets no step
  instead of a huge one). Used for ill-conditioned or rank-deficient problems.
"""

from __future__ import annotations

import numpy as np

#: a singular value below RANK_RTOL * s_max counts as zero (column-scaled Jacobian)
RANK_RTOL = 1e-9
#: largest scaled condition number of J for which the normal equations are trusted
GRAM_COND_MAX = 1e5


def column_scale(J: np.ndarray) -> np.ndarray:
    """Column norms of J (zero columns get 1 so that they stay visible as rank loss)."""
    s = np.linalg.norm(J, axis=0)
    return np.where(s > 0, s, 1.0)


def scale_from_gram(N: np.ndarray) -> np.ndarray:
    """Column norms of J from ``N = J^T J`` (zero columns get 1)."""
    d = np.sqrt(np.clip(np.diag(N), 0.0, None))
    return np.where(d > 0, d, 1.0)


class ScaledDecomposition:
    """Common interface of both routes.

    D : (P,) column scale; route : "gram" or "svd"; rank; condition_number (of ``Js``);
    s : (P,) singular values of ``Js``, descending; s_max2 : (an upper bound of) ``s[0]^2``;
    gradient : (P,) scaled gradient ``Js^T r``; step(lam) -> (dx, dz);
    predicted_decrease(dz); covariance_scaled() -> (P, P) ``(Js^T Js)^+``.
    """

    D: np.ndarray
    route: str


class GramDecomposition(ScaledDecomposition):
    """Cholesky route (see module docstring)."""

    route = "gram"

    def __init__(self, D, Ns, gs, chol, rcond_estimate):
        self.D, self.Ns, self.gradient = D, Ns, gs
        self._chol = {0.0: chol}
        self.rcond_estimate = rcond_estimate
        self._s = None

    @property
    def rank(self) -> int:
        return self.D.size

    @property
    def s(self) -> np.ndarray:
        if self._s is None:
            lam = np.linalg.eigvalsh(self.Ns)[::-1]
            self._s = np.sqrt(np.clip(lam, 0.0, None))
        return self._s

    @property
    def keep(self) -> np.ndarray:
        return np.ones(self.D.size, dtype=bool)

    @property
    def condition_number(self) -> float:
        s = self.s
        return float(s[0] / s[-1]) if s[-1] > 0 else float("inf")

    @property
    def s_max2(self) -> float:
        return float(np.max(np.sum(np.abs(self.Ns), axis=0)))

    def _factor(self, lam: float):
        from scipy.linalg import lapack

        c = self._chol.get(lam)
        if c is None:
            c, info = lapack.dpotrf(self.Ns + lam * np.eye(self.D.size), lower=0, clean=1)
            if info != 0:  # pragma: no cover - Ns + lam I with lam > 0 is PD
                raise np.linalg.LinAlgError("damped normal matrix is not positive definite")
            self._chol = {0.0: self._chol[0.0], lam: c}
        return c

    def step(self, damping: float = 0.0):
        """Damped least-squares step. Returns ``(dx, dz)`` (unscaled, scaled)."""
        from scipy.linalg import lapack

        dz, info = lapack.dpotrs(self._factor(float(damping)), self.gradient, lower=0)
        return dz / self.D, dz

    def predicted_decrease(self, dz: np.ndarray) -> float:
        """Decrease of the linear model's cost ``0.5 |r - Js dz|^2`` for the scaled step."""
        return float(self.gradient @ dz - 0.5 * dz @ (self.Ns @ dz))

    def covariance_scaled(self) -> np.ndarray:
        from scipy.linalg import lapack

        inv, info = lapack.dpotri(self._chol[0.0], lower=0)
        inv = np.triu(inv)
        return inv + np.triu(inv, 1).T


class SVDDecomposition(ScaledDecomposition):
    """SVD route: ``Js = U S V^T`` with ``h = U^T r`` (see module docstring)."""

    route = "svd"

    def __init__(self, D, s, Vt, h, rcond=RANK_RTOL):
        self.D, self.s, self.Vt, self.h, self.rcond = D, s, Vt, h, rcond

    @property
    def keep(self) -> np.ndarray:
        if self.s.size and self.s[0] > 0:
            return self.s > self.rcond * self.s[0]
        return self.s > 0

    @property
    def rank(self) -> int:
        return int(np.sum(self.keep))

    @property
    def condition_number(self) -> float:
        if self.rank < self.D.size or self.s.size == 0:
            return float("inf")
        return float(self.s[0] / self.s[-1])

    @property
    def s_max2(self) -> float:
        return float(self.s[0] ** 2) if self.s.size else 1.0

    @property
    def gradient(self) -> np.ndarray:
        return self.Vt.T @ (self.s * self.h)

    def step(self, damping: float = 0.0, keep: np.ndarray | None = None):
        """Damped, truncated least-squares step. Returns ``(dx, dz)`` (unscaled, scaled)."""
        keep = self.keep if keep is None else keep
        f = np.zeros_like(self.s)
        sk = self.s[keep]
        f[keep] = sk * self.h[keep] / (sk**2 + damping)
        dz = self.Vt.T @ f
        return dz / self.D, dz

    def predicted_decrease(self, dz: np.ndarray) -> float:
        """Decrease of the linear model's cost ``0.5 |r - Js dz|^2`` for the scaled step."""
        y = self.Vt @ dz
        return float(np.sum(self.s * self.h * y) - 0.5 * np.sum((self.s * y) ** 2))

    def covariance_scaled(self) -> np.ndarray:
        inv_s2 = np.zeros_like(self.s)
        inv_s2[self.keep] = 1.0 / self.s[self.keep] ** 2
        return (self.Vt.T * inv_s2) @ self.Vt


def _gram(lin, D):
    """Cholesky of the scaled normal matrix, or None when it is not positive definite or
    worse conditioned than GRAM_COND_MAX**2."""
    from scipy.linalg import lapack

    Ns = lin.N / D[:, None] / D[None, :]
    if not np.all(np.isfinite(Ns)):
        return None
    c, info = lapack.dpotrf(Ns, lower=0, clean=1)
    if info != 0:
        return None
    anorm = float(np.max(np.sum(np.abs(Ns), axis=0)))
    rc, info = lapack.dpocon(c, anorm)
    if info != 0 or not rc > 1.0 / GRAM_COND_MAX**2:
        return None
    return GramDecomposition(D, Ns, lin.g / D, c, float(rc))


def decompose(lin, rcond: float = RANK_RTOL, problem=None, p=None,
              route: str = "auto") -> ScaledDecomposition:
    """Scaled decomposition of a :class:`~calib.identify.problem.Linearisation`.

    ``route`` "auto" takes the Gram route when the scaled normal matrix is positive definite
    and well conditioned, else the SVD route; "gram" or "svd" force one ("gram" falls back
    to SVD when the Cholesky factorisation fails). For the SVD route without a kept
    Jacobian, ``problem`` and ``p`` are used to compute a chunked QR factor.
    """
    D = scale_from_gram(lin.N)
    if route in ("auto", "gram"):
        dec = _gram(lin, D)
        if dec is not None:
            return dec
    if lin.J is not None:
        A, b = lin.J, lin.r
    elif problem is not None and p is not None:
        A, b = problem.triangular_factor(p)
    else:
        raise ValueError("the SVD route needs the Jacobian or the problem")
    U, s, Vt = np.linalg.svd(A / D, full_matrices=False)
    return SVDDecomposition(D, s, Vt, U.T @ b, rcond)
