"""The everyday hand-eye: a camera, a board and a robot (docs/handeye.md, "Eye-in-hand and
eye-to-hand").

Set-ups and unknowns (``A_i = T_base_flange`` of pose i, ``C_i = T_cam_board``):

- eye-in-hand (camera on the flange, board fixed): ``X = T_flange_cam``,
  ``Z = T_base_board``, and ``A_i X C_i = Z``;
- eye-to-hand (camera fixed, board on the flange): ``X = T_flange_board``,
  ``Z = T_base_cam``, and ``A_i X inv(C_i) = Z``.

Both are ``A_i X B_i = Z``. The starts are OpenCV's ``calibrateHandEye`` (AX=XB: Tsai, Park,
Horaud, Andreff, Daniilidis; Z then the chordal mean) and ``calibrateRobotWorldHandEye``
(AX=ZB: Shah, Li), the one with the smallest robust (median) whitened misfit wins. Then one
joint refinement of X and Z (``scipy.optimize.least_squares``, soft-L1 loss) of the pose
residuals ``r_i = err(Z, A_i X B_i)`` whitened by their first-order covariance
``Ad(inv(X B_i)) S_A Ad^T + S_B`` (robot and camera covariances). Poses whose studentised
residual (against its own covariance under the fit: ``I - H_ii`` for a kept pose, whose
leverage hides part of its error, ``I + J_i C J_i^T`` for a left-out one) is beyond what the
noise explains (p < ``p_outlier`` / n of chi-square 6 after the robust scale) are named and
left out; the final fit (plain least squares on the rest) gives X, Z and their covariance
``(J^T J)^-1``, scaled by the checks (:mod:`handeye.trust`):

- "pose fit": chi-square of all kept residuals against 6 m - 12 dof (a noise-level check:
  refused at a Birge ratio >= 3, inflated by R^2 below);
- "halves": X from the even against the odd poses, chi-square 6 against the sum of the two
  covariances;
- "motion": the relative rotations must turn about at least two distinct axes;
- "outliers": more than ``max_outlier_fraction`` of the poses left out refuses;
- "jackknife": X left one pose out at a time (linearised, HC2) spreads as its covariance
  says: ``q = tr(C_X^-1 sum_i d_i d_i^T)`` with its exact null mean (6) and a scaled
  chi-square p (inflates at p < 1e-3, refuses at p < 1e-6). Its ratio ``sqrt(q / 6)``, when
  above 1, also scales X's 1-sigma (and Z's by its own ratio) on every result: an error that
  the fit absorbed (a high-leverage pose a little off, not detectable as an outlier) moves X
  when that pose is left out, and the reported covariance carries it (about +3 % on good
  data with 20 poses).

Covariance convention (reported): ``X = (p + dp, exp(dw) R)``: dp (mm) along the parent
frame's axes (the flange for X, the base for Z), dw (rad) about the parent axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from calib.utils import se3
from calib.utils.errors import InputError
from handeye.trust import Check, TrustPolicy, judge, quadratic_form

__all__ = ["EverydayOptions", "EverydayResult", "SETUPS", "solve_everyday"]

SETUPS = {"eye-in-hand": ("T_flange_cam", "T_base_board"),
          "eye-to-hand": ("T_flange_board", "T_base_cam")}


@dataclass(frozen=True)
class EverydayOptions:
    """Solver settings: ``p_outlier`` (family-wise p of a pose being called an outlier),
    ``max_outlier_fraction``, ``f_scale`` (soft-L1 scale of the whitened residuals) and the
    trust ``policy``."""

    p_outlier: float = 1e-3
    max_outlier_fraction: float = 0.2
    f_scale: float = 3.0
    policy: TrustPolicy = field(default_factory=TrustPolicy)


def _retract(T0, d):
    """T0 moved by d = [dp mm, dw rad] in the parent frame: (p + dp, exp(dw) R)."""
    return se3.make_T(se3.exp_so3(d[3:]) @ T0[:3, :3], T0[:3, 3] + d[:3])


def _chart(T, T0):
    """The inverse of :func:`_retract`: d (6,) with T = _retract(T0, d)."""
    return np.concatenate([T[:3, 3] - T0[:3, 3], se3.log_so3(T[:3, :3] @ T0[:3, :3].T)])


def _residual_cov(X, B, SA, SB):
    """(n, 6, 6) covariance of r_i = err(Z, A_i X B_i) from the robot's body covariance SA
    and the body covariance SB of B_i."""
    Ad = se3.adjoint(se3.inv(X[None] @ B))
    return Ad @ SA @ np.swapaxes(Ad, 1, 2) + SB


def _whitener(S):
    """(n, 6, 6) W with W S W^T = I (inverse Cholesky factors)."""
    L = np.linalg.cholesky(S)
    return np.linalg.inv(L)


def _residuals(params, X0, Z0, A, B, W):
    X, Z = _retract(X0, params[:6]), _retract(Z0, params[6:])
    r = se3.pose_error(Z[None], A @ X[None] @ B)
    return np.einsum("nij,nj->ni", W, r).ravel()


def _starts(A, B):
    """[(name, X, Z)] of the OpenCV solvers on A_i X B_i = Z."""
    import cv2

    Ainv = se3.inv(A)
    out = []
    for m in ("TSAI", "PARK", "HORAUD", "ANDREFF", "DANIILIDIS"):
        # A_i X B_i = Z  <=>  (A_j^-1 A_i) X = X (B_j B_i^-1): gripper2base = A, target2cam = B
        try:
            R, t = cv2.calibrateHandEye(list(A[:, :3, :3]), list(A[:, :3, 3:]),
                                        list(B[:, :3, :3]), list(B[:, :3, 3:]),
                                        method=getattr(cv2, f"CALIB_HAND_EYE_{m}"))
        except cv2.error:
            continue
        if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
            continue
        X = _project(se3.make_T(R, np.ravel(t)))
        M = A @ X[None] @ B
        Z = se3.make_T(se3.chordal_mean_rotation(M[:, :3, :3]), M[:, :3, 3].mean(axis=0))
        out.append((f"AX=XB/{m}", X, Z))
    for m in ("SHAH", "LI"):
        # OpenCV: world2cam_i base2world = gripper2cam base2gripper_i; with world2cam = B_i
        # and base2gripper = A_i^-1 that is A_i X B_i = Z, X = gripper2cam^-1,
        # Z = base2world^-1
        try:
            R_bw, t_bw, R_gc, t_gc = cv2.calibrateRobotWorldHandEye(
                list(B[:, :3, :3]), list(B[:, :3, 3:]),
                list(Ainv[:, :3, :3]), list(Ainv[:, :3, 3:]),
                method=getattr(cv2, f"CALIB_ROBOT_WORLD_HAND_EYE_{m}"))
        except cv2.error:
            continue
        if not all(np.all(np.isfinite(v)) for v in (R_bw, t_bw, R_gc, t_gc)):
            continue
        Zi = _project(se3.make_T(R_bw, np.ravel(t_bw)))   # base2world: T_world_base = Z^-1
        Xi = _project(se3.make_T(R_gc, np.ravel(t_gc)))   # gripper2cam: X^-1
        out.append((f"AX=ZB/{m}", se3.inv(Xi), se3.inv(Zi)))
    return [s for s in out if np.all(np.isfinite(s[1])) and np.all(np.isfinite(s[2]))]


def _project(T):
    U, _, Vt = np.linalg.svd(T[:3, :3])
    R = U @ Vt
    if np.linalg.det(R) < 0:
        R = U @ np.diag([1, 1, -1]) @ Vt
    T = T.copy()
    T[:3, :3] = R
    return T


def _pose_chi2(X, Z, A, B, SA, SB):
    """(n,) chi-square (6 dof) of each pose's residual and the residuals (n, 6)."""
    r = se3.pose_error(Z[None], A @ X[None] @ B)
    S = _residual_cov(X, B, SA, SB)
    return np.einsum("ni,ni->n", r, np.linalg.solve(S, r[..., None])[..., 0]), r


def _fit(X, Z, A, B, SA, SB, loss="linear", f_scale=3.0, passes=2):
    """Refine X, Z (passes re-linearise the whitening at the current X). Returns X, Z and
    the last least_squares solution (its ``jac``: whitened residuals per chart step)."""
    from scipy.optimize import least_squares

    for _ in range(passes):
        W = _whitener(_residual_cov(X, B, SA, SB))
        sol = least_squares(_residuals, np.zeros(12), args=(X, Z, A, B, W), loss=loss,
                            f_scale=f_scale, method="trf", x_scale="jac", max_nfev=50)
        X, Z = _retract(X, sol.x[:6]), _retract(Z, sol.x[6:])
    return X, Z, sol


def _covariance(J):
    """(12, 12) covariance of the chart steps [dX, dZ] from the whitened Jacobian."""
    JTJ = J.T @ J
    try:
        return np.linalg.inv(JTJ)
    except np.linalg.LinAlgError:
        return np.full((12, 12), np.nan)


def _jacobian(X, Z, A, B, SA, SB, step=1e-6):
    """Whitened residuals f (n, 6) at (X, Z) and their Jacobian J (n, 6, 12) per chart
    step [dX, dZ] (mm, rad; central differences of ``step``)."""
    W = _whitener(_residual_cov(X, B, SA, SB))
    f = _residuals(np.zeros(12), X, Z, A, B, W)
    J = np.empty((f.size, 12))
    for k in range(12):
        d = np.zeros(12)
        d[k] = step
        J[:, k] = (_residuals(d, X, Z, A, B, W) - _residuals(-d, X, Z, A, B, W)) / (2 * step)
    return f.reshape(-1, 6), J.reshape(-1, 6, 12)


def _studentized(X, Z, A, B, SA, SB, kept):
    """(n,) chi-square (6 dof) of each pose's whitened residual against its own covariance
    under the linearised fit on the ``kept`` poses: ``I - H_ii`` for a kept pose (its
    leverage hides part of its error), ``I + J_i C J_i^T`` for a left-out one (predicted)."""
    f, J = _jacobian(X, Z, A, B, SA, SB)
    Jk = J[kept].reshape(-1, 12)
    C = _covariance(Jk)
    P = np.einsum("nik,kl,njl->nij", J, C, J)
    S = np.eye(6) + np.where(kept[:, None, None], -P, P)
    return np.einsum("ni,ni->n", f, np.linalg.solve(S, f[..., None])[..., 0])


def _outliers(X, Z, A, B, SA, SB, p_outlier, kept):
    """Boolean (n,) of the poses whose studentised chi-square (6 dof, :func:`_studentized`
    against the fit on ``kept``) is beyond the family-wise ``p_outlier`` after the robust
    scale (median chi-square over its expectation, >= 1), and that scale."""
    from scipy.stats import chi2 as chi2_dist

    c2 = _studentized(X, Z, A, B, SA, SB, kept)
    if not np.all(np.isfinite(c2)):  # singular fit: the plain chi-square
        c2, _ = _pose_chi2(X, Z, A, B, SA, SB)
    scale = max(1.0, float(np.median(c2)) / chi2_dist.median(6))
    return c2 > scale * chi2_dist.isf(p_outlier / len(c2), 6), scale


def _robust_solution(A, B, SA, SB, opts):
    """Best start, robust refinement, outlier rejection. Returns (X, Z, kept mask (n,),
    starts table, name of the best start, robust scale)."""
    starts = _starts(A, B)
    if not starts:
        raise InputError("every OpenCV hand-eye start failed (degenerate motion?)")
    table, best = [], None
    for name, Xs, Zs in starts:
        c2, r = _pose_chi2(Xs, Zs, A, B, SA, SB)
        med = float(np.median(c2))
        table.append({"method": name, "median_chi2": med,
                      "pos_rms_mm": float(np.sqrt(np.mean(np.sum(r[:, :3] ** 2, 1)))),
                      "rot_rms_mrad": 1e3 * float(np.sqrt(np.mean(np.sum(r[:, 3:] ** 2, 1))))})
        if best is None or med < best[0]:
            best = (med, Xs, Zs, name)
    X, Z, _ = _fit(best[1], best[2], A, B, SA, SB, loss="soft_l1", f_scale=opts.f_scale)
    kept = np.ones(len(A), bool)
    scale = 1.0
    for _ in range(6):  # the outlier set settles in 1-2 rounds on data the model fits
        out, scale = _outliers(X, Z, A, B, SA, SB, opts.p_outlier, kept)
        if np.array_equal(~out, kept) or np.sum(~out) < 4 or scale > 100.0:
            break  # scale > 100: the model does not fit at all (refused by "pose fit")
        if np.mean(out) > 2 * opts.max_outlier_fraction:  # refused anyway: keep all
            kept = ~out
            break
        kept = ~out
        X, Z, _ = _fit(X, Z, A[kept], B[kept], SA[kept], SB[kept], loss="soft_l1",
                       f_scale=opts.f_scale)
    return X, Z, kept, table, best[3], scale


def _motion_check(A, kept) -> Check:
    """Whether the flange turns about at least two distinct axes between kept poses."""
    Ak = A[kept]
    i, j = np.triu_indices(len(Ak), 1)
    w = se3.log_so3(np.swapaxes(Ak[i, :3, :3], 1, 2) @ Ak[j, :3, :3])
    ang = np.linalg.norm(w, axis=1)
    u = w[ang > 0.05] / ang[ang > 0.05, None]
    s2 = float(np.linalg.svd(u, compute_uv=False)[1] / math.sqrt(len(u))) if len(u) > 1 else 0.0
    spread = math.degrees(math.asin(min(1.0, s2 * math.sqrt(2))))
    ok = s2 >= 0.1
    return Check("motion", "all poses", math.nan, 0, math.nan, math.nan,
                 "ok" if ok else "refuse", (),
                 f"relative rotations turn about axes spread by ~{spread:.0f} deg"
                 + ("" if ok else " (need two distinct axes of rotation, > 3 deg per pose pair)"),
                 {"axis_spread_deg": spread, "largest_rotation_deg": math.degrees(ang.max())})


def _fit_check(chi2, dof, policy, robot_src, cam_src) -> Check:
    level, p, R = judge(chi2, dof, policy, scatter=True)
    msg = (f"pose residuals: chi2 {chi2:.1f} on {dof} dof (Birge ratio {R:.2f}) against the "
           f"camera sigmas ({cam_src}) and the robot sigmas ({robot_src})")
    if level != "ok":
        msg += ("; the residuals are larger than those sigmas explain: give the real ones "
                "(robot nominal kinematics, camera depth) or find what moved")
    return Check("pose fit", "kept poses", chi2, dof, p, R, level, ("X", "Z"), msg)


def _halves_check(X, Z, A, B, SA, SB, kept, policy, fit_ratio) -> Check:
    idx = np.flatnonzero(kept)
    if len(idx) < 8 or fit_ratio > 30:
        why = "fewer than 8 kept poses" if len(idx) < 8 else "the pose fit does not fit at all"
        return Check("halves", "even/odd poses", math.nan, 0, math.nan, math.nan, "ok", (),
                     f"{why}: no split-half check")
    fits = []
    for part in (idx[0::2], idx[1::2]):
        Xh, _, sol = _fit(X, Z, A[part], B[part], SA[part], SB[part], passes=1)
        fits.append((Xh, _covariance(sol.jac)[:6, :6]))
    d = _chart(fits[0][0], fits[1][0])
    chi2, dof = quadratic_form(d, fits[0][1] + fits[1][1])
    level, p, R = judge(chi2, dof, policy)
    msg = (f"X from the even against the odd poses differs by {np.linalg.norm(d[:3]):.3f} mm "
           f"/ {1e3 * np.linalg.norm(d[3:]):.3f} mrad (chi2 {chi2:.1f} on {dof} dof)")
    return Check("halves", "even/odd poses", chi2, dof, p, R, level, ("X", "Z"), msg,
                 {"dX_mm": (1e0 * d[:3]).tolist(), "dX_mrad": (1e3 * d[3:]).tolist()})


def _jackknife(X, Z, A, B, SA, SB):
    """Leave-one-pose-out spread of X and of Z against their covariance, on the fitted poses.

    The linearised step of leaving pose i out, made unbiased (HC2), is
    ``d_i = C J_i^T (I - H_ii)^-1/2 f_i`` (f whitened residuals (m, 6), J their Jacobian,
    C = (J^T J)^-1, H the hat matrix); on good data ``sum_i d_i d_i^T`` has the expectation
    C. Per block b (X, Z): ``q = tr(C_b^-1 sum_i d_ib d_ib^T)``, a quadratic form of the
    residuals whose null law has the eigenvalues of ``(I - H) K (I - H)`` (mean 6); its p is
    Satterthwaite's scaled chi-square. A pose whose error the fit absorbed (high leverage,
    small residual) still moves X when left out: q carries it. Returns {"X": (q, mean, p),
    "Z": ...}, nan on a singular fit."""
    from scipy.linalg import block_diag
    from scipy.stats import chi2 as chi2_dist

    f, J = _jacobian(X, Z, A, B, SA, SB)
    m = len(f)
    C = _covariance(J.reshape(-1, 12))
    if not np.all(np.isfinite(C)):
        return {b: (math.nan, 6.0, math.nan) for b in ("X", "Z")}
    H = np.einsum("nik,kl,mjl->nimj", J, C, J).reshape(6 * m, 6 * m)
    w, V = np.linalg.eigh(np.eye(6) - np.einsum("nik,kl,njl->nij", J, C, J))   # I - H_ii
    if np.min(w) < 1e-6:  # a pose of leverage 1: the fit cannot check it, nor the jackknife
        return {b: (math.nan, 6.0, math.nan) for b in ("X", "Z")}
    Mh = V / np.sqrt(np.clip(w, 1e-12, None))[:, None, :] @ np.swapaxes(V, 1, 2)
    G = C @ np.swapaxes(J, 1, 2)                                   # (m, 12, 6)
    P = np.eye(6 * m) - H
    out = {}
    for b, sl in (("X", slice(0, 6)), ("Z", slice(6, 12))):
        Gb = G[:, sl] @ Mh                                          # (m, 6, 6)
        K = np.swapaxes(Gb, 1, 2) @ np.linalg.solve(C[sl, sl], Gb)  # (m, 6, 6)
        q = float(np.einsum("ni,nij,nj->", f, K, f))
        lam = np.linalg.eigvalsh(P @ block_diag(*K) @ P)
        mean, var = float(lam.sum()), 2.0 * float(np.sum(lam ** 2))
        g, dof = var / (2 * mean), 2 * mean ** 2 / var
        out[b] = (q, mean, float(chi2_dist.sf(q / g, dof)))
    return out


def _jackknife_check(jk, policy) -> Check:
    """Level of the leave-one-pose-out spread of X (the Z one is in the detail)."""
    q, mean, p = jk["X"]
    ratio = math.sqrt(q / mean) if math.isfinite(q) else math.nan
    if not math.isfinite(p):
        level = "ok"
    else:
        refuse = p < policy.p_refuse or ratio >= policy.ratio_refuse
        level = "refuse" if refuse else ("inflate" if p < policy.p_warn else "ok")
    msg = (f"X left one pose out at a time spreads {ratio:.2f}x its 1-sigma (q {q:.1f}, "
           f"expected {mean:.1f}, p {p:.2g})")
    if not math.isfinite(q):
        msg = "no leave-one-pose-out check (a singular fit, or a pose of leverage 1)"
    elif level != "ok":
        msg += "; some pose moves X more than its noise explains: look at the poses' residuals"
    return Check("jackknife", "kept poses", q, 6, p, ratio, level, ("X", "Z"), msg,
                 {"ratio_Z": math.sqrt(max(jk["Z"][0], 0.0) / jk["Z"][1]), "p_Z": jk["Z"][2]})


def _outlier_check(ids, kept, policy, opts) -> Check:
    n_out = int(np.sum(~kept))
    frac = n_out / len(kept)
    ok = frac <= opts.max_outlier_fraction
    names = ", ".join(ids[i] for i in np.flatnonzero(~kept)) or "none"
    return Check("outliers", "all poses", math.nan, 0, math.nan, math.nan,
                 "ok" if ok else "refuse", (),
                 f"{n_out} of {len(kept)} poses left out as outliers ({names})"
                 + ("" if ok else f"; more than {opts.max_outlier_fraction:.0%}: the data or the "
                    "set-up (eye-in-hand / eye-to-hand, pose directions, pairing) is wrong"),
                 {"outliers": [ids[i] for i in np.flatnonzero(~kept)]})


@dataclass
class EverydayResult:
    """X and Z of one set-up with their covariances and the checks.

    setup : "eye-in-hand" or "eye-to-hand"; names : (name of X, name of Z)
    X, Z : ndarray (4, 4), mm; cov : ndarray (12, 12) of [dX, dZ] (mm, rad; the module's
        convention), already inflated; factor : the 1-sigma inflation of X; factors : of X
        and Z ({"X": f, "Z": f}: the checks' factor or the leave-one-pose-out spread's)
    checks : list of Check; poses : per pose dicts (residuals, chi2, outlier);
    starts : the OpenCV starts; noise : where the sigmas came from; unpaired : ids of one
    side only
    """

    setup: str
    names: tuple
    X: np.ndarray
    Z: np.ndarray
    cov: np.ndarray
    factor: float
    checks: list
    poses: list
    starts: list
    best_start: str
    noise: dict
    unpaired: dict
    factors: dict = field(default_factory=dict)

    @property
    def trusted(self) -> bool:
        return all(c.level != "refuse" for c in self.checks)

    @property
    def untrusted_reasons(self) -> list:
        return [c.text() for c in self.checks if c.level == "refuse"]

    @property
    def outliers(self) -> list:
        return [p["pose"] for p in self.poses if p["outlier"]]

    def sigma(self, which: str) -> np.ndarray:
        """1-sigma (6,) of X or Z: [mm x3, mrad x3]."""
        k = 0 if which == "X" else 6
        s = np.sqrt(np.clip(np.diag(self.cov)[k:k + 6], 0, None))
        return s * np.array([1, 1, 1, 1e3, 1e3, 1e3])

    def _transform_json(self, which):
        T = self.X if which == "X" else self.Z
        k = 0 if which == "X" else 6
        u = np.array([1, 1, 1, 1e3, 1e3, 1e3])
        xyz, rpy = se3.xyz_rpy_from_transform(T)
        return {"name": self.names[0 if which == "X" else 1], "T": T.tolist(),
                "xyz_mm": xyz.tolist(), "quat_wxyz": se3.quat_wxyz_from_matrix(T[:3, :3]).tolist(),
                "rpy_deg": np.degrees(rpy).tolist(), "sigma_mm": self.sigma(which)[:3].tolist(),
                "sigma_mrad": self.sigma(which)[3:].tolist(),
                "cov_mm_mrad": (self.cov[k:k + 6, k:k + 6] * np.outer(u, u)).tolist()}

    def to_json(self) -> dict:
        return {"kind": "elastocal everyday hand-eye", "setup": self.setup,
                "equation": ("T_base_flange X T_cam_board = Z" if self.setup == "eye-in-hand"
                             else "T_base_flange X inv(T_cam_board) = Z"),
                "covariance_convention": "T = (p + dp, exp(dw) R): dp mm along, dw about the "
                "parent frame's axes (X: flange, Z: base)",
                "trusted": self.trusted, "untrusted_reasons": self.untrusted_reasons,
                "X": self._transform_json("X"), "Z": self._transform_json("Z"),
                "sigma_factor": self.factor, "sigma_factors": self.factors, "noise": self.noise,
                "outliers": self.outliers, "unpaired": self.unpaired,
                "checks": [c.to_json() for c in self.checks], "best_start": self.best_start,
                "starts": self.starts, "poses": self.poses}

    def summary(self) -> str:
        """A few console lines (<= 160 characters)."""
        kept = [p for p in self.poses if not p["outlier"]]
        rms = lambda k: math.sqrt(np.mean([p[k] ** 2 for p in kept]))  # noqa: E731
        lines = [f"{self.setup}: {len(kept)} of {len(self.poses)} poses used (start "
                 f"{self.best_start}); residual RMS {rms('pos_mm'):.3f} mm / "
                 f"{rms('rot_mrad'):.3f} mrad"]
        for which in ("X", "Z"):
            T = self.X if which == "X" else self.Z
            s = self.sigma(which)
            lines.append(f"{which} = {self.names[0 if which == 'X' else 1]}: xyz "
                         + " ".join(f"{v:.3f}" for v in T[:3, 3]) + " mm, sigma "
                         + " ".join(f"{v:.3f}" for v in s[:3]) + " mm / "
                         + " ".join(f"{v:.3f}" for v in s[3:]) + " mrad")
        if self.outliers:
            lines.append(f"outliers left out: {', '.join(self.outliers)}"[:160])
        for c in self.checks:
            if c.level != "ok":
                lines.append(f"{c.level}: {c.name}: {c.text()}")  # whole: the command wraps it
        lines.append(f"verdict: {'trusted' if self.trusted else 'NOT trusted'}"
                     + (f" (1-sigma of X inflated x{self.factor:.2f}, of Z "
                        f"x{self.factors.get('Z', self.factor):.2f})"
                        if max(self.factor, *self.factors.values()) > 1 else ""))
        return "\n".join(lines)


def solve_everyday(setup, ids, T_base_flange, cov_robot, T_cam_board, cov_camera,
                   noise=None, unpaired=None, options=None) -> EverydayResult:
    """Solve one set-up (``SETUPS``) from paired poses.

    ids : list of str (n); T_base_flange, T_cam_board : ndarray (n, 4, 4), mm; cov_robot,
    cov_camera : ndarray (n, 6, 6), body-twist covariances (mm, rad) of those poses;
    noise : where the sigmas came from (for the record); unpaired : ids of one side only.
    """
    from scipy.stats import chi2 as chi2_dist

    opts = options or EverydayOptions()
    if setup not in SETUPS:
        raise InputError(f"unknown set-up '{setup}' (known: {', '.join(SETUPS)})")
    A = np.asarray(T_base_flange, float)
    C = np.asarray(T_cam_board, float)
    n = len(ids)
    if n < 4:
        raise InputError(f"the hand-eye needs at least 4 paired poses, got {n}")
    if setup == "eye-in-hand":
        B, SB = C, np.asarray(cov_camera, float)
    else:  # B = inv(C): inv(C exp(d)) = inv(C) exp(-Ad(C) d)
        B = se3.inv(C)
        Ad = se3.adjoint(C)
        SB = Ad @ cov_camera @ np.swapaxes(Ad, 1, 2)
    SA = np.asarray(cov_robot, float)
    X, Z, kept, starts, best, scale = _robust_solution(A, B, SA, SB, opts)
    X, Z, sol = _fit(X, Z, A[kept], B[kept], SA[kept], SB[kept])
    cov = _covariance(sol.jac)
    chi2_tot, dof = float(np.sum(sol.fun ** 2)), 6 * int(kept.sum()) - 12
    noise = noise or {}
    fit = _fit_check(chi2_tot, dof, opts.policy, noise.get("robot", "?"), noise.get("camera", "?"))
    jk = _jackknife(X, Z, A[kept], B[kept], SA[kept], SB[kept])
    checks = [fit, _halves_check(X, Z, A, B, SA, SB, kept, opts.policy, fit.ratio),
              _motion_check(A, kept), _outlier_check(list(ids), kept, opts.policy, opts),
              _jackknife_check(jk, opts.policy)]
    if not np.all(np.isfinite(cov)):
        checks.append(Check("covariance", "X, Z", math.nan, 0, math.nan, math.nan, "refuse",
                            (), "the fit's normal matrix is singular (degenerate motion)"))
    factor = max([c.factor for c in checks if "X" in c.inflates] or [1.0])
    # the 1-sigma of X (Z) is at least the leave-one-pose-out spread's: an error the fit
    # absorbed is carried even when no check sees it
    factors = {b: max(factor, math.sqrt(max(1.0, q / mean)) if math.isfinite(q) else factor)
               for b, (q, mean, _) in jk.items()}
    D = np.repeat([factors["X"], factors["Z"]], 6)
    c2, _ = _pose_chi2(X, Z, A, B, SA, SB)
    # reported residual: the moving frame (camera / board) as the robot side puts it
    # (A X) against the camera side (Z inv(B)), in the moving frame's axes
    r = se3.pose_error(A @ X[None], Z[None] @ se3.inv(B))
    poses = [{"pose": str(ids[i]), "pos_mm": float(np.linalg.norm(r[i, :3])),
              "rot_mrad": 1e3 * float(np.linalg.norm(r[i, 3:])),
              "residual_mm_mrad": (r[i] * [1, 1, 1, 1e3, 1e3, 1e3]).tolist(),
              "chi2": float(c2[i]), "p_value": float(chi2_dist.sf(c2[i], 6)),
              "outlier": bool(not kept[i])} for i in range(n)]
    noise = {**noise, "robust_scale": scale}
    return EverydayResult(setup, SETUPS[setup], X, Z, cov * np.outer(D, D), factors["X"],
                          checks, poses, starts, best, noise, unpaired or {}, factors)
