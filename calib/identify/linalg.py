"""Column-scaled, rank-revealing solves of the linearised least-squares problem.

Every method works in *scaled* parameters ``z = D x`` where ``D`` holds the column norms of
the whitened Jacobian, so millimetre and radian parameters weigh alike. The scaled
Jacobian ``Js = J / D`` is decomposed once per linearisation as ``Js = U S V^T``; a step for
any Levenberg-Marquardt damping ``lam`` is then ``dz = V diag(s / (s^2 + lam)) U^T r``,
with singular values below ``rcond * s_max`` dropped (a direction the data cannot
determine gets no step instead of a huge one).

Two routes give ``s``, ``V`` and ``h = U^T r``:

* **Gram route** (fast, low memory): eigen-decomposition of ``Js^T Js`` from the normal
  equations, which can be accumulated in row chunks. Used when the scaled condition number
  is below ``GRAM_COND_MAX`` (1e5), where squaring it costs at most ~1e-6 relative accuracy
  of one step; Gauss-Newton re-linearises with exact residuals, so the iterations still
  converge to the exact optimum.
* **SVD route** (exact rank revealing): SVD of ``Js`` itself, or of the triangular factor
  of a chunked QR when the Jacobian was not kept. Used for ill-conditioned problems.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: a singular value below RANK_RTOL * s_max counts as zero (column-scaled Jacobian)
RANK_RTOL = 1e-9
#: largest scaled condition number for which the normal equations are trusted
GRAM_COND_MAX = 1e5


def column_scale(J: np.ndarray) -> np.ndarray:
    """Column norms of J (zero columns get 1 so that they stay visible as rank loss)."""
    s = np.linalg.norm(J, axis=0)
    return np.where(s > 0, s, 1.0)


def scale_from_gram(N: np.ndarray) -> np.ndarray:
    """Column norms of J from ``N = J^T J`` (zero columns get 1)."""
    d = np.sqrt(np.clip(np.diag(N), 0.0, None))
    return np.where(d > 0, d, 1.0)


@dataclass(frozen=True)
class ScaledDecomposition:
    """``Js = U S V^T`` of the column-scaled whitened Jacobian, with ``h = U^T r``.

    D : (P,) column scale; s : (P,) singular values, descending; Vt : (P, P);
    h : (P,) residual in the left singular basis; route : "gram" or "svd";
    rcond : relative threshold below which a singular value counts as zero.
    """

    D: np.ndarray
    s: np.ndarray
    Vt: np.ndarray
    h: np.ndarray
    route: str
    rcond: float = RANK_RTOL

    @property
    def keep(self) -> np.ndarray:
        return self.s > self.rcond * self.s[0] if self.s.size and self.s[0] > 0 else self.s > 0

    @property
    def rank(self) -> int:
        return int(np.sum(self.keep))

    @property
    def condition_number(self) -> float:
        if self.rank < self.s.size or self.s.size == 0:
            return float("inf")
        return float(self.s[0] / self.s[-1])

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


def decompose(lin, rcond: float = RANK_RTOL, problem=None, p=None, route: str = "auto"):
    """Scaled decomposition of a :class:`~calib.identify.problem.Linearisation`.

    ``route`` "auto" takes the Gram route when the problem is well conditioned and the SVD
    route otherwise; for the SVD route without a kept Jacobian, ``problem`` and ``p`` are
    used to compute a chunked QR factor.
    """
    D = scale_from_gram(lin.N)
    if route in ("auto", "gram"):
        Ns = lin.N / D[:, None] / D[None, :]
        lam, V = np.linalg.eigh(Ns)
        lam, V = lam[::-1], V[:, ::-1]
        lam_max = lam[0] if lam.size else 0.0
        ok = lam.size and lam_max > 0 and lam[-1] > lam_max / GRAM_COND_MAX**2
        if route == "gram" or ok:
            s = np.sqrt(np.clip(lam, 0.0, None))
            gs = lin.g / D
            h = np.zeros_like(s)
            pos = s > 0
            h[pos] = (V.T @ gs)[pos] / s[pos]
            return ScaledDecomposition(D, s, V.T.copy(), h, "gram", rcond)
    if lin.J is not None:
        A, b = lin.J, lin.r
    elif problem is not None and p is not None:
        A, b = problem.triangular_factor(p)
    else:
        raise ValueError("the SVD route needs the Jacobian or the problem")
    U, s, Vt = np.linalg.svd(A / D, full_matrices=False)
    return ScaledDecomposition(D, s, Vt, U.T @ b, "svd", rcond)
