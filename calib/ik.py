"""Inverse kinematics of (redundant) serial arms: damped least squares, vectorised over
many targets, inside the joint limits.

Every target gets its own Levenberg-Marquardt loop (all run together as one batch): the
step ``dq = J^T (J J^T + lambda^2 I)^-1 e`` on the pose error ``e`` (frame-K translation in
mm and rotation vector scaled by ``rot_scale_mm``), with ``lambda`` raised after a step that
does not lower the error and lowered after one that does, so it is robust far from the
solution and converges quadratically near it. Joint limits: a joint at its limit whose
step points outwards is frozen for that step (its column is removed and the step
re-solved), and every trial is projected into the limits. Redundancy: a null-space pull
``(I - J# J) k_null (q_rest - q)`` moves the arm towards a rest posture (the seed when one
is given, otherwise mid-range) without disturbing the task; it acts while the position
error is above ``null_until_mm`` (1e-3 mm), so the last iterations are plain damped
Gauss-Newton and converge quadratically to 1e-8 mm.

The kinematics is any callable ``kin(q (m, k), rows=None) -> (T (m, 4, 4), J (m, 6, k))``
with ``J`` the body-twist Jacobian w.r.t. the joint commands; ``rows`` (indices of the
targets in ``q``) is passed when the callable has ``rowwise = True`` (rows independent, so
only the unfinished ones are evaluated), otherwise all rows are evaluated every time.
:func:`chain_kinematics` gives the MDH chain of a robot (optionally with fixed MDH
offsets, e.g. identified geometry) and :func:`model_kinematics` the complete identified
model (joint-dependent errors included).

    >>> res = solve_ik(robot, T_targets, q_seed)   # doctest: +SKIP
    >>> res.q_rad, res.converged, res.pos_err_mm, res.status
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, replace

import numpy as np

from calib.robot.kinematics import frames_and_jacobian
from calib.utils import se3

__all__ = ["IKResult", "chain_kinematics", "model_kinematics", "solve_ik"]

#: status strings of :class:`IKResult`
CONVERGED = "converged"
AT_LIMIT = "unreachable within joint limits"
SINGULAR = "not reached: stuck at a singular configuration (workspace boundary?)"
NOT_CONVERGED = "not converged"
#: smallest / largest singular value of the weighted Jacobian below this counts as singular
SINGULAR_RTOL = 1e-3


@dataclass(frozen=True)
class IKResult:
    """Solutions of a batch of IK problems.

    q_rad : (n, k) joint commands (best found, inside the limits)
    converged : (n,) bool, pose error below the tolerances
    pos_err_mm, rot_err_rad : (n,) remaining position / rotation error at ``q_rad``
    n_iter : (n,) iterations used
    at_limit : (n, k) bool, joints at a limit in the solution
    status : (n,) str: ``"converged"``, ``"unreachable within joint limits"`` (not converged
        with joints at a limit), ``"not reached: stuck at a singular configuration ..."``
        (the error is outside the range of the Jacobian: usually the target lies beyond
        the workspace boundary) or ``"not converged"``
    elapsed_s : wall time
    """

    q_rad: np.ndarray
    converged: np.ndarray
    pos_err_mm: np.ndarray
    rot_err_rad: np.ndarray
    n_iter: np.ndarray
    at_limit: np.ndarray
    status: tuple[str, ...]
    elapsed_s: float

    @property
    def n(self) -> int:
        return self.q_rad.shape[0]

    @property
    def all_converged(self) -> bool:
        return bool(np.all(self.converged))

    def failed_rows(self) -> np.ndarray:
        """Indices of targets that did not converge."""
        return np.flatnonzero(~self.converged)


def chain_kinematics(robot, mdh_offsets=None):
    """Kinematics callable of ``robot``'s MDH chain with fixed ``mdh_offsets`` (k, 4) or
    (k, 6) joint-channel offsets added (default none: the nominal robot; columns in
    :mod:`calib.robot.kinematics`)."""
    off = None
    if mdh_offsets is not None:
        off = np.asarray(mdh_offsets, dtype=float)
        off = off.reshape(robot.k, off.size // robot.k)

    def kin(q, rows=None):
        _, T, J = frames_and_jacobian(robot, q, off)
        return T, J[:, :, :, 2]

    kin.rowwise = True
    return kin


def model_kinematics(model, p, template, h: float = 1e-7):
    """Kinematics callable of the complete identified model at parameters ``p``.

    ``template`` is a PoseTable giving ``seq``, ``load_kg``, ``time_s`` of the rows (effects
    such as backlash or drift need them); its joint angles are replaced by the argument.
    The Jacobian is exact for the command -> joint angle channel; the dependence of the
    model's joint errors on the commands is added by forward differences of the offsets
    (step ``h`` rad), and pose-channel effects transform it as the model does.
    """
    robot = model.robot
    p = np.asarray(p, dtype=float)
    k = robot.k
    maps = [(e, model.slice_of(e.label)) for e in model.terms if e.has_pose_map]

    rowwise = not any("seq" in e.needs for e in model.terms)

    def kin(q, rows=None):
        base = template if rows is None else template.subset(rows)

        def data_of(qq):
            return replace(base, q_rad=qq, T_0_K=None)

        data = data_of(q)
        off = model.mdh_offsets(p, data)
        _, T, Jm = frames_and_jacobian(robot, q, off)
        Jq = Jm[:, :, :, 2].copy()
        for j in range(k):
            qh = q.copy()
            qh[:, j] += h
            doff = (model.mdh_offsets(p, data_of(qh)) - off) / h
            Jq[:, :, j] += np.einsum("nrkc,nkc->nr", Jm, doff)
        for e, s in maps:
            Jq = e.map_twist(robot, data, p[s], T, Jq)
            T = e.map_pose(robot, data, p[s], T)
        return T, Jq

    kin.rowwise = rowwise
    return kin


def _errors(T, T_target, rot_scale):
    e = se3.pose_error(T, T_target)  # (n, 6) [mm, rad] in frame K of T
    pos = np.linalg.norm(e[:, :3], axis=1)
    rot = np.linalg.norm(e[:, 3:], axis=1)
    ew = e.copy()
    ew[:, 3:] *= rot_scale
    return ew, pos, rot


def solve_ik(
    robot,
    T_target,
    q_seed=None,
    *,
    kinematics=None,
    rest=None,
    lower=None,
    upper=None,
    null_gain: float = 0.1,
    null_until_mm: float = 1e-3,
    rot_scale_mm: float = 100.0,
    tol_mm: float = 1e-8,
    tol_rad: float = 1e-10,
    max_iter: int = 100,
    restarts: int | None = None,
    rng=None,
    progress: bool = False,
) -> IKResult:
    """Joint commands (n, k) that put the measured frame at the targets ``T_target``.

    Parameters
    ----------
    robot : Robot (joint limits; nominal kinematics unless ``kinematics`` is given)
    T_target : (n, 4, 4) or (4, 4) target poses of the measured frame, mm
    q_seed : (n, k) or (k,) rad starting guesses (default mid-range); clipped into limits
    kinematics : callable ``q -> (T, J)``, see the module docstring
    rest : (n, k) or (k,) posture the null-space pull aims at (default: the seed if given,
        else mid-range); ``null_gain`` 0 switches the pull off, which acts only while the
        position error is above ``null_until_mm``
    lower, upper : (k,) limits to respect instead of the robot's
    rot_scale_mm : weight of rotation errors in the step (mm per rad)
    tol_mm, tol_rad : convergence tolerances of position and rotation error
    max_iter : iterations per attempt
    restarts : extra attempts from random configurations for targets that failed
        (default 5 without a seed, 0 with one: a seed asks for a solution near it)
    rng : seed or Generator for the restarts

    Returns :class:`IKResult`; targets that cannot be reached are flagged, never dropped.
    """
    t0 = time.perf_counter()
    kin = kinematics if kinematics is not None else chain_kinematics(robot)
    T_target = np.asarray(T_target, dtype=float)
    if T_target.ndim == 2:
        T_target = T_target[None]
    n, k = T_target.shape[0], robot.k
    lo = robot.min_rad if lower is None else np.asarray(lower, float)
    hi = robot.max_rad if upper is None else np.asarray(upper, float)
    mid = 0.5 * (lo + hi)
    q0 = np.broadcast_to(mid if q_seed is None else np.asarray(q_seed, float), (n, k))
    q0 = np.clip(q0, lo, hi)
    q_rest = np.broadcast_to(q0 if rest is None else np.asarray(rest, float), (n, k)).copy()
    rng = np.random.default_rng(rng)
    if restarts is None:
        restarts = 5 if q_seed is None else 0
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=max_iter * (1 + restarts), desc="IK", unit="it", leave=False)
    attempt = functools.partial(_attempt, kin, T_target, q_rest=q_rest, lo=lo, hi=hi,
                                null_gain=null_gain, rot_scale=rot_scale_mm, tol_mm=tol_mm,
                                tol_rad=tol_rad, max_iter=max_iter, bar=bar,
                                null_until_mm=null_until_mm)
    best = _with_restarts(attempt, attempt(q0=q0), restarts, rng, lo, hi)
    if bar is not None:
        bar.close()
    return _result(kin, best, lo, hi, rot_scale_mm, t0)


def _with_restarts(attempt, best: dict, restarts: int, rng, lo, hi) -> dict:
    """Retry the targets that failed from random configurations in the limits, keeping a
    trial where it converges or lowers the cost."""
    for _ in range(restarts):
        fail = ~best["converged"]
        if not fail.any():
            break
        qr = best["q"].copy()
        qr[fail] = rng.uniform(lo, hi, size=(int(fail.sum()), qr.shape[1]))
        trial = attempt(q0=qr, active=fail)
        better = fail & (trial["converged"] | (trial["cost"] < best["cost"]))
        for key in best:
            best[key][better] = trial[key][better]
        best["n_iter"][fail] += trial["n_iter"][fail]
    return best


def _result(kin, best: dict, lo, hi, rot_scale_mm: float, t0: float) -> IKResult:
    """IKResult of the best attempts, with joints at a limit and the status of each row
    (``t0``: the start, for the wall time)."""
    q = best["q"]
    span = hi - lo
    at_lim = (q <= lo + 1e-9 * span) | (q >= hi - 1e-9 * span)
    conv = best["converged"]
    singular = _singular(kin, q, conv, rot_scale_mm)
    status = tuple(
        CONVERGED if c else (AT_LIMIT if a.any() else SINGULAR if sg else NOT_CONVERGED)
        for c, a, sg in zip(conv, at_lim, singular)
    )
    return IKResult(
        q_rad=q,
        converged=conv,
        pos_err_mm=best["pos"],
        rot_err_rad=best["rot"],
        n_iter=best["n_iter"],
        at_limit=at_lim,
        status=status,
        elapsed_s=time.perf_counter() - t0,
    )


def _singular(kin, q, conv, rot_scale_mm) -> np.ndarray:
    """(n,) bool: the rows that did not converge and sit at a singular configuration (the
    smallest singular value of the weighted Jacobian below SINGULAR_RTOL x the largest)."""
    singular = np.zeros(q.shape[0], dtype=bool)
    fail = np.flatnonzero(~conv)
    if fail.size:
        rowwise = bool(getattr(kin, "rowwise", False))
        _, Jf = kin(q[fail], fail) if rowwise else kin(q)
        Jf = (Jf if rowwise else Jf[fail]).copy()
        Jf[:, 3:] *= rot_scale_mm
        sv = np.linalg.svd(Jf, compute_uv=False)
        singular[fail] = sv[:, -1] < SINGULAR_RTOL * sv[:, 0]
    return singular


def _attempt(kin, T_target, q0, q_rest, lo, hi, null_gain, rot_scale, tol_mm, tol_rad,
             max_iter, bar, active=None, null_until_mm=1e-3):
    """One damped-least-squares run for all targets (``active`` ones move)."""
    n, k = q0.shape
    q = q0.copy()
    rowwise = bool(getattr(kin, "rowwise", False))
    T, J = kin(q, np.arange(n)) if rowwise else kin(q)
    e, pos, rot = _errors(T, T_target, rot_scale)
    cost = np.sum(e**2, axis=1)
    lam2 = np.full(n, 1e-3 * rot_scale**2)  # damping, squared, in (mm)^2 units
    use_null = np.full(n, null_gain > 0)
    n_iter = np.zeros(n, dtype=int)
    conv = (pos < tol_mm) & (rot < tol_rad)
    moving = ~conv if active is None else (active & ~conv)
    I6 = np.eye(6)
    span = hi - lo
    for _ in range(max_iter):
        if not moving.any():
            break
        m = np.flatnonzero(moving)
        Jm, em, qm = J[m], e[m], q[m]
        Jm = Jm.copy()
        Jm[:, 3:] *= rot_scale
        dq = _dls(Jm, em, lam2[m], I6)
        # freeze joints at a limit that the step would push outwards, then re-solve
        push = ((qm <= lo + 1e-12 * span) & (dq < 0)) | ((qm >= hi - 1e-12 * span) & (dq > 0))
        if push.any():
            Jm = np.where(push[:, None, :], 0.0, Jm)
            dq = _dls(Jm, em, lam2[m], I6)
        pull = use_null[m] & ((pos[m] > null_until_mm) | (rot[m] > null_until_mm / rot_scale))
        if pull.any():
            A = Jm @ np.swapaxes(Jm, 1, 2)
            A = A + (lam2[m] + 1e-9 * np.trace(A, axis1=1, axis2=2) / 6.0)[:, None, None] * I6
            z = null_gain * (q_rest[m] - qm)
            z = np.where(push, 0.0, z)
            Jz = np.einsum("nrk,nk->nr", Jm, z)
            z = z - np.einsum("nrk,nr->nk", Jm, np.linalg.solve(A, Jz[..., None])[..., 0])
            dq = dq + np.where(pull[:, None], z, 0.0)
        q_trial = np.clip(qm + dq, lo, hi)
        if rowwise:
            T_t, J_t = kin(q_trial, m)
        else:
            T_t, J_t = kin(_merge(q, m, q_trial))
            T_t, J_t = T_t[m], J_t[m]
        e_t, pos_t, rot_t = _errors(T_t, T_target[m], rot_scale)
        cost_t = np.sum(e_t**2, axis=1)
        ok_t = (pos_t < tol_mm) & (rot_t < tol_rad)
        accept = (cost_t < cost[m]) | ok_t
        a = m[accept]
        q[a], T[a], J[a], e[a] = q_trial[accept], T_t[accept], J_t[accept], e_t[accept]
        pos[a], rot[a], cost[a] = pos_t[accept], rot_t[accept], cost_t[accept]
        lam2[a] = np.maximum(lam2[a] * 0.1, 1e-12)
        use_null[a] = null_gain > 0
        r = m[~accept]
        lam2[r] = np.minimum(lam2[r] * 10.0, 1e12)
        use_null[r] = False
        n_iter[m] += 1
        conv[m] = (pos[m] < tol_mm) & (rot[m] < tol_rad)
        moving = moving & ~conv & (lam2 < 1e12)
        if bar is not None:
            bar.update(1)
    return {"q": q, "converged": conv, "pos": pos, "rot": rot, "cost": cost, "n_iter": n_iter}


def _merge(q, m, qm):
    out = q.copy()
    out[m] = qm
    return out


def _dls(J, e, lam2, I6):
    """Damped least-squares step ``J^T (J J^T + lam2 I)^-1 e`` for a batch (n, 6, k)."""
    A = J @ np.swapaxes(J, 1, 2)
    floor = 1e-12 * np.trace(A, axis1=1, axis2=2) / 6.0 + 1e-300
    A = A + (lam2 + floor)[:, None, None] * I6
    y = np.linalg.solve(A, e[..., None])[..., 0]
    return np.einsum("nrk,nr->nk", J, y)
