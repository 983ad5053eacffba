"""Measurement design: D-optimal selection of configurations (DETMAX) and the predicted
accuracy of a configuration set, before anything is measured.

The information matrix of a set S of configurations is ``M = sum_{x in S} A_x^T A_x`` with
``A_x`` (6, P) the model's pose Jacobian at ``x``, whitened by the measurement 1-sigma
(position rows / ``sigma_pos_mm``, rotation rows / ``sigma_rot_rad``) and column-scaled
(every parameter column has unit mean square over the candidate pool, so that millimetre
and radian parameters weigh alike; scaling shifts ``log det M`` by a constant and does not
change which set is best). A D-optimal set maximises ``log det M``: the volume of the
confidence ellipsoid of the parameters is smallest.

:func:`detmax` follows Mitchell (1974): start from a full-rank design, then make
*excursions* -- add the candidate that raises ``log det`` most and remove the design point
that lowers it least (or the other way round), one, two, ... points deep -- and keep an
excursion only if it returns to ``n`` points with a larger ``log det``. Every add/remove is
a rank-6 update (matrix determinant lemma and Woodbury identity on 6-row blocks), so a
step costs O(N P) for N candidates and P parameters instead of a new determinant.

    >>> res = detmax(model, robot.random_configurations(3000, rng), 60, rng=rng)  # doctest: +SKIP
    >>> res.indices, res.q_rad, res.logdet, res.accuracy.pos_median_mm

Simplification against Mitchell's paper (said here so nobody has to rediscover it): the
"failure sets" that steer the excursion direction are replaced by trying both directions
(add-first, remove-first) at every depth, deterministically; after an accepted excursion
the depth starts again at 1.
"""

from __future__ import annotations

import functools
import logging
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import cho_factor, cho_solve, solve_triangular

from calib.identify.problem import DEFAULT_SIGMA_POS_MM, DEFAULT_SIGMA_ROT_RAD
from calib.tables.posetable import PoseTable
from calib.utils.errors import InputError
from calib.utils.threads import blas_threads

log = logging.getLogger(__name__)

__all__ = [
    "DesignAccuracy",
    "DesignResult",
    "DesignStep",
    "candidate_pool",
    "design_jacobian",
    "detmax",
    "information_logdet",
    "measuring_order",
    "predict_accuracy",
    "random_design",
]

#: regularisation of the information matrix (scaled units; the mean per-configuration
#: information is ~1 per direction), keeps near-singular intermediate designs invertible
REG_EPS = 1e-8
#: eigenvalue of the pool's scaled information below POOL_RTOL * max counts as zero
POOL_RTOL = 1e-12


# ----------------------------------------------------------------------------- results
@dataclass(frozen=True)
class DesignStep:
    """One record of the design history.

    iteration : excursion count (0 = start design)
    logdet : log det of the (regularised) scaled information after the step
    action : ``"start"``, ``"excursion +d"`` (add first, depth d), ``"excursion -d"`` (remove
        first), or ``"final"``
    elapsed_s : wall time since the start
    """

    iteration: int
    logdet: float
    action: str
    elapsed_s: float


@dataclass(frozen=True)
class DesignAccuracy:
    """Predicted accuracy of identifying the model from a configuration set.

    Linearised at the design parameters, with the given measurement noise and no model
    error: ``Cov(p) = (J^T J)^-1`` (J whitened), propagated through the pose Jacobian at
    ``n_test`` test configurations.

    rank, n_params : numerical rank of the design's scaled Jacobian and its column count
    condition_number : of the design's column-scaled whitened Jacobian (inf if deficient)
    param_std : (P,) predicted 1-sigma of every parameter (units of the parameter; inf for
        combinations the set cannot determine)
    pos_rms_mm : RMS over test configurations of the predicted position error
    pos_median_mm, pos_p95_mm : median and 95th percentile of the position error norm over
        test configurations and noise realisations (Monte Carlo of the Gaussian error)
    rot_rms_rad : RMS of the predicted rotation error
    n_test : number of test configurations
    """

    rank: int
    n_params: int
    condition_number: float
    param_std: np.ndarray
    pos_rms_mm: float
    pos_median_mm: float
    pos_p95_mm: float
    rot_rms_rad: float
    n_test: int

    def describe(self) -> str:
        return (
            f"predicted held-out position error median {self.pos_median_mm:.4g} mm, "
            f"RMS {self.pos_rms_mm:.4g} mm, 95% {self.pos_p95_mm:.4g} mm; rotation RMS "
            f"{self.rot_rms_rad:.3g} rad (rank {self.rank}/{self.n_params}, condition "
            f"{self.condition_number:.3g})"
        )

    def to_dict(self, names=None) -> dict:
        d = {
            "rank": self.rank,
            "n_params": self.n_params,
            "condition_number": self.condition_number,
            "pos_rms_mm": self.pos_rms_mm,
            "pos_median_mm": self.pos_median_mm,
            "pos_p95_mm": self.pos_p95_mm,
            "rot_rms_rad": self.rot_rms_rad,
            "n_test": self.n_test,
        }
        if names is not None:
            d["param_std"] = dict(zip(names, self.param_std.tolist()))
        return d


@dataclass(frozen=True)
class DesignResult:
    """A chosen configuration set.

    indices : (n,) int, rows of the candidate pool, in measuring order (see
        :func:`measuring_order`)
    q_rad : (n, k) the chosen configurations, same order
    logdet : log det of the information matrix of the whitened, column-scaled Jacobian
        of the chosen set (no regularisation; -inf if singular)
    history : tuple of :class:`DesignStep`
    accuracy : :class:`DesignAccuracy` of the chosen set
    param_names : (P,) names of the model parameters
    column_scale : (P,) the column scale used (``logdet`` of another set with the same
        scale is comparable)
    method : ``"detmax"``, ``"random"`` or ``"given"``
    n_candidates : size of the pool after the mask
    converged : whether the exchange stopped because no excursion improved the design
    message : why it stopped
    elapsed_s : wall time of the selection
    sigma_pos_mm, sigma_rot_rad : (3,) noise used for whitening
    """

    indices: np.ndarray
    q_rad: np.ndarray
    logdet: float
    history: tuple[DesignStep, ...]
    accuracy: DesignAccuracy
    param_names: tuple[str, ...]
    column_scale: np.ndarray
    method: str
    n_candidates: int
    converged: bool
    message: str
    elapsed_s: float
    sigma_pos_mm: np.ndarray
    sigma_rot_rad: np.ndarray
    settings: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.indices.size)

    @property
    def param_std(self) -> np.ndarray:
        return self.accuracy.param_std

    def configs_table(self, load_kg: float = 0.0, prefix: str = "c") -> PoseTable:
        """Configurations table of the set: ids ``c001..``, ``seq`` 1..n in measuring order."""
        width = max(3, len(str(self.n)))
        return PoseTable(
            config=tuple(f"{prefix}{i + 1:0{width}d}" for i in range(self.n)),
            seq=np.arange(1, self.n + 1),
            q_rad=self.q_rad,
            load_kg=np.full(self.n, float(load_kg)),
            source=f"<{self.method} design>",
        )

    def summary(self) -> str:
        return (
            f"{self.method}: {self.n} of {self.n_candidates} candidates, log det {self.logdet:.2f}, "
            f"{self.elapsed_s:.2f} s\n  {self.accuracy.describe()}"
        )


# ----------------------------------------------------------------------------- helpers
class _Prebound:
    """Marks a model already bound to its training data (from a Calibration)."""

    def __init__(self, model):
        self.model = model


def _resolve_model(model, p):
    """(Model or _Prebound, p) from a Model, a Calibration (its estimate is the default p)
    or a Robot. Pass the first item on to design_jacobian; use ``_plain`` for the Model."""
    from calib.calibration import Calibration, build_model
    from calib.robot.nominal import Robot

    if isinstance(model, _Prebound):
        pass
    elif isinstance(model, Calibration):
        if p is None:
            p = model.params
        model = _Prebound(model.model)
    elif isinstance(model, Robot):
        model = build_model(model)
    m = _plain(model)
    p = m.zeros() if p is None else np.asarray(p, dtype=float)
    if p.shape != (m.n_params,):
        raise ValueError(f"p has shape {p.shape}, expected ({m.n_params},)")
    return model, p


def _plain(model):
    return model.model if isinstance(model, _Prebound) else model


def _sigma3(value, default, what) -> np.ndarray:
    v = np.broadcast_to(np.asarray(default if value is None else value, dtype=float), (3,))
    if not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise InputError(f"{what} must be positive, got {value!r}")
    return v.copy()


def _configs(q_rad, load_kg=0.0) -> PoseTable:
    q = np.atleast_2d(np.asarray(q_rad, dtype=float))
    return PoseTable(config=tuple(str(i) for i in range(q.shape[0])), seq=np.arange(q.shape[0]),
                     q_rad=q, load_kg=np.full(q.shape[0], float(load_kg)), source="<design>")


def design_jacobian(model, q_rad, p=None, sigma_pos_mm=None, sigma_rot_rad=None,
                    load_kg: float = 0.0, chunk: int = 1000) -> np.ndarray:
    """Whitened pose Jacobian (N, 6, P) of ``model`` at configurations q (N, k) rad.

    Rows are the body twist ``[v (mm), w (rad)]`` of the measured frame divided by the
    measurement 1-sigma (scalar or per component). ``p`` defaults to zeros (nominal robot).
    """
    handle, p = _resolve_model(model, p)
    model = _plain(handle)
    sp = _sigma3(sigma_pos_mm, DEFAULT_SIGMA_POS_MM, "sigma_pos_mm")
    sr = _sigma3(sigma_rot_rad, DEFAULT_SIGMA_ROT_RAD, "sigma_rot_rad")
    w = 1.0 / np.r_[sp, sr]
    q = np.atleast_2d(np.asarray(q_rad, dtype=float))
    out = np.empty((q.shape[0], 6, model.n_params))
    # a fresh model fixes its data-dependent settings from the configurations; one from a
    # Calibration keeps those of its training data
    bound = model if isinstance(handle, _Prebound) else model.bind(_configs(q, load_kg))
    for s in range(0, q.shape[0], chunk):
        data = _configs(q[s:s + chunk], load_kg)
        out[s:s + chunk] = bound.twist_jacobian(p, data) * w[None, :, None]
    return out


def information_logdet(A: np.ndarray, column_scale: np.ndarray | None = None) -> float:
    """log det of ``sum_x A_x^T A_x`` for whitened Jacobian blocks A (n, 6, P), columns
    divided by ``column_scale`` (P,) first; -inf if singular. (The brute-force reference.)"""
    A = np.asarray(A, dtype=float)
    J = A.reshape(-1, A.shape[-1])
    if column_scale is not None:
        J = J / column_scale
    sign, ld = np.linalg.slogdet(J.T @ J)
    return float(ld) if sign > 0 else float("-inf")


def measuring_order(q_rad: np.ndarray, start=None, weights=None) -> np.ndarray:
    """Visiting order (n,) of configurations q (n, k) rad that keeps joint travel short.

    Open tour from ``start`` (default the all-zero home pose, where the pose table's
    ``seq`` convention starts), distance ``max_j w_j |dq_j|`` (all joints move at once, so
    the slowest joint sets the time); nearest-neighbour tour refined by 2-opt.
    """
    q = np.atleast_2d(np.asarray(q_rad, dtype=float))
    n, k = q.shape
    if n <= 1:
        return np.arange(n)
    w = np.ones(k) if weights is None else np.asarray(weights, float)
    q0 = np.zeros(k) if start is None else np.asarray(start, float)
    pts = np.vstack([q0, q])  # node 0 = start
    Dm = np.max(np.abs(pts[:, None, :] - pts[None, :, :]) * w, axis=2)
    tour = [0]
    left = set(range(1, n + 1))
    while left:
        cand = np.fromiter(left, int)
        nxt = int(cand[np.argmin(Dm[tour[-1], cand])])
        tour.append(nxt)
        left.remove(nxt)
    t = np.array(tour)
    for _ in range(50):  # 2-opt on an open path with fixed start
        improved = False
        for i in range(1, n):
            a, b = t[i - 1], t[i]
            c = t[i:]
            c_next = np.append(t[i + 1:], -1)
            # reversing t[i..j]: edges (a,b),(c_j,c_j+1) -> (a,c_j),(b,c_j+1)
            old = Dm[a, b] + np.where(c_next >= 0, Dm[c, np.maximum(c_next, 0)], 0.0)
            new = Dm[a, c] + np.where(c_next >= 0, Dm[b, np.maximum(c_next, 0)], 0.0)
            gain = old - new
            gain[0] = 0.0
            j = int(np.argmax(gain))
            if gain[j] > 1e-12:
                t[i:i + j + 1] = t[i:i + j + 1][::-1]
                improved = True
        if not improved:
            break
    return t[1:] - 1


def candidate_pool(robot, n: int, rng=None, mask=None, margin: float = 0.0,
                   max_tries: int = 50) -> np.ndarray:
    """``n`` random configurations (n, k) rad inside the joint limits passing ``mask``.

    ``mask`` is a callable q (m, k) -> bool (m,) (for example "marker visible"); draws
    repeat until ``n`` pass or ``max_tries`` rounds are used (then InputError).
    """
    rng = np.random.default_rng(rng)
    if mask is None:
        return robot.random_configurations(n, rng, margin=margin)
    got, total = [], 0
    for _ in range(max_tries):
        q = robot.random_configurations(max(n, 256), rng, margin=margin)
        ok = np.asarray(mask(q), dtype=bool)
        got.append(q[ok])
        total += int(ok.sum())
        if total >= n:
            return np.vstack(got)[:n]
    raise InputError(
        f"only {total} of {max_tries * max(n, 256)} random configurations pass the filter; "
        f"cannot build a pool of {n}"
    )


def _apply_mask(q, mask):
    if mask is None:
        return np.ones(q.shape[0], dtype=bool)
    if callable(mask):
        m = np.asarray(mask(q), dtype=bool)
    else:
        m = np.asarray(mask, dtype=bool)
    if m.shape != (q.shape[0],):
        raise ValueError(f"mask has shape {m.shape}, expected ({q.shape[0]},)")
    return m


def _check_candidates(model, candidates_q):
    q = np.asarray(candidates_q, dtype=float)
    if q.ndim != 2 or q.shape[1] != model.robot.k:
        raise InputError(
            f"candidates have shape {q.shape}, expected (N, {model.robot.k}) joint angles"
        )
    bad = ~np.all(np.isfinite(q), axis=1)
    if bad.any():
        raise InputError(f"candidate {int(np.argmax(bad))} has non-finite joint angles")
    out = ~model.robot.within_limits(q, tol_rad=1e-9)
    if out.any():
        i = int(np.argmax(out))
        j = int(np.argmax((q[i] < model.robot.min_rad - 1e-9) | (q[i] > model.robot.max_rad + 1e-9)))
        raise InputError(
            f"candidate {i}: joint {j + 1} at {np.degrees(q[i, j]):.3f} deg is outside its "
            f"limits [{np.degrees(model.robot.min_rad[j]):.3f}, "
            f"{np.degrees(model.robot.max_rad[j]):.3f}] deg"
        )
    return q


# ------------------------------------------------------------------------ accuracy
def _one_blas_thread(func):
    """Run ``func`` with one BLAS thread: its products are mostly small and memory-bound,
    so one thread is as fast, and it does not collapse when the machine is shared
    (measured for DETMAX, k=12, pool 3000: 2.7 s vs 7-9 s on 2 busy cores)."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with blas_threads(1):
            return func(*args, **kwargs)

    return wrapper


@_one_blas_thread
def predict_accuracy(model, q_design, p=None, sigma_pos_mm=None, sigma_rot_rad=None,
                     test_q=None, n_test: int = 1000, rng=None, load_kg: float = 0.0,
                     n_mc: int = 64, _A=None) -> DesignAccuracy:
    """Predicted accuracy (:class:`DesignAccuracy`) of identifying ``model`` from the
    configurations ``q_design`` (n, k) rad with the given noise (defaults 0.05 mm,
    1e-4 rad), at ``test_q`` (default ``n_test`` uniform random configurations in the
    limits drawn with ``rng``)."""
    handle, p = _resolve_model(model, p)
    model = _plain(handle)
    rng = np.random.default_rng(rng)
    A = (design_jacobian(handle, q_design, p, sigma_pos_mm, sigma_rot_rad, load_kg)
         if _A is None else _A)
    J = A.reshape(-1, model.n_params)
    D = np.linalg.norm(J, axis=0)
    D = np.where(D > 0, D, 1.0)
    U, s, Vt = np.linalg.svd(J / D, full_matrices=False)
    rank = int(np.sum(s > 1e-9 * s[0]))
    P = model.n_params
    cond = float(s[0] / s[-1]) if rank == P else float("inf")
    inv_s = np.zeros_like(s)
    inv_s[:rank] = 1.0 / s[:rank]
    # Cov(p) = (Vt^T diag(1/s^2) Vt) / (D D^T); std from its diagonal
    H = (Vt * inv_s[:, None]) / D  # (P', P): Cov = H^T H
    std = np.sqrt(np.sum(H**2, axis=0))
    if rank < P:
        touched = np.max(np.abs(Vt[rank:]), axis=0) > 1e-6
        std = np.where(touched, np.inf, std)
    if test_q is None:
        test_q = model.robot.random_configurations(n_test, rng)
    test_q = np.atleast_2d(np.asarray(test_q, dtype=float))
    Jt = design_jacobian(handle, test_q, p, 1.0, 1.0, load_kg)  # unwhitened (T, 6, P)
    G = Jt @ H.T  # (T, 6, P'): error = G z, z ~ N(0, I)
    Sp = G[:, :3] @ np.swapaxes(G[:, :3], 1, 2)
    Sr = G[:, 3:] @ np.swapaxes(G[:, 3:], 1, 2)
    pos_ms = np.trace(Sp, axis1=1, axis2=2)
    rot_ms = np.trace(Sr, axis1=1, axis2=2)
    # Monte Carlo of |e| with e ~ N(0, Sp_t): median / p95 over configurations and noise
    ev, evec = np.linalg.eigh(Sp)
    L = evec * np.sqrt(np.clip(ev, 0, None))[:, None, :]
    z = rng.standard_normal((test_q.shape[0], n_mc, 3))
    e = np.linalg.norm(np.einsum("tij,tmj->tmi", L, z), axis=2)
    return DesignAccuracy(
        rank=rank,
        n_params=P,
        condition_number=cond,
        param_std=std,
        pos_rms_mm=float(np.sqrt(np.mean(pos_ms))),
        pos_median_mm=float(np.median(e)),
        pos_p95_mm=float(np.percentile(e, 95)),
        rot_rms_rad=float(np.sqrt(np.mean(rot_ms))),
        n_test=int(test_q.shape[0]),
    )


# ---------------------------------------------------------------------------- DETMAX
class _Exchange:
    """State of the exchange: design membership, regularised inverse information and the
    per-candidate 6x6 blocks ``D_x = A_x M^-1 A_x^T`` kept current by rank-6 updates."""

    def __init__(self, A: np.ndarray, eps: float):
        self.A = A  # (N, 6, r), scaled
        self.N, _, self.r = A.shape
        self.Af = A.reshape(-1, self.r)
        self.eps = eps
        self.inside = np.zeros(self.N, dtype=bool)
        self.Minv = np.eye(self.r) / eps
        self.D = np.einsum("nip,njp->nij", A, A) / eps
        self.logdet = self.r * np.log(eps)
        self.n_updates = 0
        self.total_updates = 0

    def copy_state(self):
        return (self.inside.copy(), self.Minv.copy(), self.D.copy(), self.logdet)

    def restore(self, state):
        self.inside, self.Minv, self.D, self.logdet = (
            state[0].copy(), state[1].copy(), state[2].copy(), state[3])

    def refresh(self):
        """Recompute M^-1, D and log det from the design (removes rounding drift)."""
        As = self.A[self.inside].reshape(-1, self.r)
        M = As.T @ As + self.eps * np.eye(self.r)
        c, low = cho_factor(M, lower=True)
        L = np.tril(c)
        self.logdet = float(2.0 * np.sum(np.log(np.diag(L))))
        self.Minv = cho_solve((c, low), np.eye(self.r))
        B = solve_triangular(L, self.Af.T, lower=True)  # (r, 6N)
        B = B.T.reshape(self.N, 6, self.r)
        self.D = np.einsum("nip,njp->nij", B, B)
        self.n_updates = 0

    def gains(self, adding: bool) -> np.ndarray:
        """log det change of adding (+) / removing (-) each candidate (N,)."""
        I6 = np.eye(6)
        Mt = I6 + self.D if adding else I6 - self.D
        sign, ld = np.linalg.slogdet(Mt)
        ld = np.where(sign > 0, ld, -np.inf)
        if adding:
            return np.where(self.inside, -np.inf, ld)
        return np.where(self.inside, ld, -np.inf)

    def update(self, x: int, adding: bool):
        s = 1.0 if adding else -1.0
        Ax = self.A[x]  # (6, r)
        U = self.Minv @ Ax.T  # (r, 6)
        C = np.eye(6) + s * (Ax @ U)
        C = 0.5 * (C + C.T)
        sign, ld = np.linalg.slogdet(C)
        if sign <= 0:
            raise np.linalg.LinAlgError("information update lost positive definiteness")
        Cinv = np.linalg.inv(C)
        W = (self.Af @ U).reshape(self.N, 6, 6)  # A_y M^-1 A_x^T
        self.D -= s * ((W @ Cinv) @ np.swapaxes(W, 1, 2))
        UC = U @ Cinv
        self.Minv -= s * (UC @ U.T)  # stays symmetric to rounding; refresh() resets it
        self.logdet += float(ld)
        self.inside[x] = adding
        self.n_updates += 1
        self.total_updates += 1
        if self.n_updates >= 300:
            self.refresh()

    def step(self, adding: bool) -> bool:
        g = self.gains(adding)
        x = int(np.argmax(g))
        if not np.isfinite(g[x]):
            return False
        self.update(x, adding)
        return True


def _pool_basis(As: np.ndarray):
    """Orthonormal basis V (P, r) of the directions the pool determines, and r."""
    P = As.shape[-1]
    J = As.reshape(-1, P)
    M = J.T @ J
    ev, V = np.linalg.eigh(M)
    keep = ev > POOL_RTOL * ev[-1]
    return V[:, keep], int(keep.sum())


def _run_exchange(ex, n, N, pool, q_all, init, max_iter, max_depth, progress, t0):
    """Start design and excursions on ``ex``; returns (converged, message, it, history)."""
    history: list[DesignStep] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, desc="DETMAX start", unit="point", leave=False)

    # -- start design
    if init is not None:
        init = np.asarray(init, dtype=int).ravel()
        pos = np.full(q_all.shape[0], -1)
        pos[pool] = np.arange(N)
        if init.size != n or np.any(init < 0) or np.any(init >= q_all.shape[0]):
            raise InputError(f"init must hold {n} candidate indices")
        if np.any(pos[init] < 0) or np.unique(init).size != n:
            raise InputError("init has duplicates or candidates removed by the mask")
        ex.inside[pos[init]] = True
        ex.refresh()
        start = "given start"
    else:
        for _ in range(n):
            ex.step(adding=True)
            if bar is not None:
                bar.update(1)
        ex.refresh()
        start = "greedy start"
    if bar is not None:
        bar.close()
        bar = tqdm(desc="DETMAX excursions", unit="excursion", leave=False)
    history.append(DesignStep(0, ex.logdet, start, time.perf_counter() - t0))

    # -- excursions
    tol = 1e-9 * max(1.0, abs(ex.logdet))
    it, depth, converged = 0, 1, False
    message = f"stopped after {max_iter} excursions"
    while it < max_iter:
        improved = False
        for up in (True, False):
            state = ex.copy_state()
            best = ex.logdet
            try:
                for _ in range(depth):
                    ex.step(adding=up)
                for _ in range(depth):
                    ex.step(adding=not up)
            except np.linalg.LinAlgError:
                ex.restore(state)
                continue
            it += 1
            if bar is not None:
                bar.update(1)
            if ex.inside.sum() == n and ex.logdet > best + tol:
                improved = True
                history.append(DesignStep(it, ex.logdet, f"excursion {'+' if up else '-'}{depth}",
                                          time.perf_counter() - t0))
                break
            ex.restore(state)
        if improved:
            depth = 1
        elif depth < max_depth:
            depth += 1
        else:
            converged = True
            message = f"no excursion up to depth {max_depth} improves log det"
            break
    if bar is not None:
        bar.close()
    return converged, message, it, history


def _check_design_size(n, n_pool: int) -> int:
    n = int(n)
    if n < 1:
        raise InputError(f"n must be at least 1, got {n}")
    if n_pool < n:
        raise InputError(f"the pool has {n_pool} usable candidates, fewer than the {n} requested")
    return n


def _pool_column_scale(A: np.ndarray) -> np.ndarray:
    """Column scale (P,) giving every parameter column of the pool's Jacobian (N, 6, P)
    unit mean square (1 for a column that is zero)."""
    col = np.sqrt(np.mean(np.sum(A**2, axis=1), axis=0))
    return np.where(col > 0, col, 1.0)


def _identifiable_part(As: np.ndarray, n: int):
    """The scaled pool Jacobian (N, 6, P) restricted to the r parameter directions the pool
    determines, and r; InputError when n configurations give fewer equations than r."""
    P = As.shape[-1]
    V, r = _pool_basis(As)
    if r < P:
        log.warning("the candidate pool determines only %d of %d parameter directions; "
                    "designing for those", r, P)
    if 6 * n < r:
        raise InputError(
            f"{n} configurations give {6 * n} equations for {r} identifiable parameters; "
            f"choose at least {max(-(-P // 6), -(-r // 6))}"
        )
    return (As @ V if r < P else As), r


def _in_measuring_order(idx, A_chosen, q_all, order: bool):
    """The chosen candidates (and their Jacobian rows) in a short-travel measuring order."""
    if order:
        perm = measuring_order(q_all[idx])
        idx, A_chosen = idx[perm], A_chosen[perm]
    return idx, A_chosen


@_one_blas_thread
def detmax(
    model,
    candidates_q,
    n: int,
    rng=None,
    p=None,
    sigma_pos_mm=None,
    sigma_rot_rad=None,
    max_iter: int = 500,
    init=None,
    mask=None,
    load_kg: float = 0.0,
    max_depth: int = 3,
    test_q=None,
    n_test: int = 1000,
    order: bool = True,
    progress: bool = False,
) -> DesignResult:
    """D-optimal selection of ``n`` configurations from a candidate pool (DETMAX).

    Parameters
    ----------
    model : Model, Calibration (its estimate is the default ``p``) or Robot (paper model)
    candidates_q : (N, k) rad, candidate configurations inside the joint limits
    n : number of configurations to choose
    rng : seed or Generator (test configurations of the accuracy prediction)
    p : (P,) parameters at which the Jacobian is taken (default zeros = nominal robot)
    sigma_pos_mm, sigma_rot_rad : measurement 1-sigma, scalar or per component
        (defaults 0.05 mm, 1e-4 rad); only their ratio matters for the choice
    max_iter : maximum number of excursions
    init : (n,) candidate indices to start from; default a greedy sequential D-optimal
        build-up from a regularised empty design (well conditioned even when 6n ~ P)
    mask : bool (N,) or callable q (N, k) -> bool (N,): only candidates passing it are
        used (e.g. "marker visible"); indices still refer to the full pool
    load_kg : payload for models whose effects depend on it
    max_depth : deepest excursion tried before stopping
    test_q, n_test : test configurations of the accuracy prediction
    order : return the set in a short-travel measuring order (:func:`measuring_order`)
    progress : tqdm progress bar

    Returns
    -------
    DesignResult (``indices``, ``q_rad``, ``logdet``, ``history``, ``accuracy``, ...)
    """
    t0 = time.perf_counter()
    handle, p = _resolve_model(model, p)
    model = _plain(handle)
    q_all = _check_candidates(model, candidates_q)
    pool = np.flatnonzero(_apply_mask(q_all, mask))
    n = _check_design_size(n, pool.size)
    sp = _sigma3(sigma_pos_mm, DEFAULT_SIGMA_POS_MM, "sigma_pos_mm")
    sr = _sigma3(sigma_rot_rad, DEFAULT_SIGMA_ROT_RAD, "sigma_rot_rad")
    A = design_jacobian(handle, q_all[pool], p, sp, sr, load_kg)  # (N, 6, P)
    col = _pool_column_scale(A)
    Ar, r = _identifiable_part(A / col, n)
    ex = _Exchange(Ar, REG_EPS)
    converged, message, it, history = _run_exchange(ex, n, pool.size, pool, q_all, init,
                                                    max_iter, max_depth, progress, t0)
    chosen = np.flatnonzero(ex.inside)
    ld = information_logdet(A[chosen], col)
    elapsed = time.perf_counter() - t0
    history.append(DesignStep(it, ld, "final", elapsed))
    idx, A_chosen = _in_measuring_order(pool[chosen], A[chosen], q_all, order)
    acc = predict_accuracy(handle, q_all[idx], p, sp, sr, test_q=test_q, n_test=n_test,
                           rng=rng, load_kg=load_kg, _A=A_chosen)
    return DesignResult(
        indices=idx, q_rad=q_all[idx].copy(), logdet=ld, history=tuple(history), accuracy=acc,
        param_names=tuple(model.param_names), column_scale=col, method="detmax",
        n_candidates=pool.size, converged=converged, message=message, elapsed_s=elapsed,
        sigma_pos_mm=sp, sigma_rot_rad=sr,
        settings={"max_depth": max_depth, "max_iter": max_iter, "pool_rank": r,
                  "excursions": it, "updates": ex.total_updates,
                  "load_kg": float(load_kg)},
    )


@_one_blas_thread
def random_design(model, candidates_q, n: int, rng=None, p=None, sigma_pos_mm=None,
                  sigma_rot_rad=None, mask=None, load_kg: float = 0.0, test_q=None,
                  n_test: int = 1000, column_scale=None, order: bool = True) -> DesignResult:
    """``n`` candidates chosen uniformly at random (the baseline DETMAX should beat),
    evaluated like :func:`detmax` (pass its ``column_scale`` to compare ``logdet``)."""
    t0 = time.perf_counter()
    handle, p = _resolve_model(model, p)
    model = _plain(handle)
    q_all = _check_candidates(model, candidates_q)
    pool = np.flatnonzero(_apply_mask(q_all, mask))
    if pool.size < n:
        raise InputError(f"the pool has {pool.size} usable candidates, fewer than {n}")
    rng = np.random.default_rng(rng)
    idx = rng.choice(pool, size=n, replace=False)
    if order:
        idx = idx[measuring_order(q_all[idx])]
    sp = _sigma3(sigma_pos_mm, DEFAULT_SIGMA_POS_MM, "sigma_pos_mm")
    sr = _sigma3(sigma_rot_rad, DEFAULT_SIGMA_ROT_RAD, "sigma_rot_rad")
    A = design_jacobian(handle, q_all[idx], p, sp, sr, load_kg)
    if column_scale is None:
        column_scale = _pool_column_scale(design_jacobian(handle, q_all[pool], p, sp, sr,
                                                          load_kg))
    ld = information_logdet(A, column_scale)
    acc = predict_accuracy(handle, q_all[idx], p, sp, sr, test_q=test_q, n_test=n_test,
                           rng=rng, load_kg=load_kg, _A=A)
    el = time.perf_counter() - t0
    return DesignResult(
        indices=idx, q_rad=q_all[idx].copy(), logdet=ld,
        history=(DesignStep(0, ld, "random", el),), accuracy=acc,
        param_names=tuple(model.param_names), column_scale=np.asarray(column_scale),
        method="random", n_candidates=int(pool.size), converged=True,
        message="uniform random choice", elapsed_s=el, sigma_pos_mm=sp, sigma_rot_rad=sr,
    )
