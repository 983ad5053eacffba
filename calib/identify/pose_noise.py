"""Correlated pose noise: the measured pose's error turns about a pivot point.

A camera that measures its pose from a board reads the board's orientation with an error
``w`` (rad) about a point near the board's centre; that rotation moves the camera by
``w x lever``, so its position and orientation errors are correlated. With pose errors
``e = [R^T dp, log R]`` of the measured frame (mm, rad; :func:`calib.utils.se3.pose_error`),
a rotation ``w`` about the point ``c`` (mm, in the measured frame: the tool frame C of pose
rows in a measuring frame, frame K of base-frame pose rows) gives ``e_pos = c x w``, and
the pivot model is

    e_pos = c x w + n,    e_rot = w,    w ~ N(0, sigma_turn^2 I),  n ~ N(0, sigma_pos^2 I)

(``n``: the isotropic position noise of the point ``c``). Its covariance per row is
``A diag(sigma^2) A^T`` with ``A = [[I, [c]x], [0, I]]``; the whitening ``A^-1 e / sigma``
weighs the position error *at the pivot*, ``e_pos - c x e_rot``, and the rotation.

- :class:`PivotNoise`: that model (pivot given, or estimated by :func:`estimate_pivot`
  from the residuals of a first fit);
- :class:`CovarianceNoise`: a full 6x6 covariance per row (mm^2, mm rad, rad^2);
- :func:`pivot_finding`: the pivot of a fit's residuals in words, the measuring-side
  systematic error that the summary of ``calibrate`` names.

Point rows keep their independent per-coordinate sigmas in every model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.utils import se3
from calib.utils.errors import InputError

#: a pivot is named in the summary when it lowers the position residual RMS below this
#: fraction of the one at the tool frame and lies this many standard errors from it
FINDING_RATIO = 0.8
FINDING_Z = 3.0


@dataclass(frozen=True)
class PivotNoise:
    """Pose rows whose errors turn about ``pivot_mm`` (3,) mm of the measured frame.

    sigma_pos_mm : 1-sigma per coordinate of the position at the pivot (None: the
        problem's, i.e. the table's columns or ``--sigma-pos-mm``)
    sigma_turn_rad : 1-sigma per axis of the rotation about it (None: the problem's)
    estimated : whether the pivot and the sigmas come from the residuals of a first fit
    """

    pivot_mm: tuple[float, float, float]
    sigma_pos_mm: float | None = None
    sigma_turn_rad: float | None = None
    estimated: bool = False

    def __post_init__(self):
        c = np.asarray(self.pivot_mm, dtype=float).reshape(-1)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise InputError(f"the pose pivot must be 3 finite numbers (mm), got {self.pivot_mm!r}")
        for name in ("sigma_pos_mm", "sigma_turn_rad"):
            v = getattr(self, name)
            if v is not None and not (np.isfinite(v) and v > 0):
                raise InputError(f"pose noise {name} must be positive, got {v!r}")
        object.__setattr__(self, "pivot_mm", tuple(float(x) for x in c))

    def mixing(self, data, sigma):
        """``(A^-1 (n, 6, 6), sigma (n, 6))`` of ``data``'s rows: the pivot transform on pose
        rows, the identity on point rows; ``sigma`` (n, 6) the problem's, with this model's
        sigmas on the pose rows where given."""
        pose = ~np.asarray(data.is_point, bool)
        D = np.tile(np.eye(6), (data.n, 1, 1))
        D[pose, :3, 3:] = -se3.hat(np.asarray(self.pivot_mm))
        sig = np.array(sigma, dtype=float, copy=True)
        if self.sigma_pos_mm is not None:
            sig[pose, :3] = self.sigma_pos_mm
        if self.sigma_turn_rad is not None:
            sig[pose, 3:] = self.sigma_turn_rad
        return D, sig

    def to_dict(self) -> dict:
        return {"model": "pivot", "pivot_mm": list(self.pivot_mm),
                "sigma_pos_mm": self.sigma_pos_mm, "sigma_turn_rad": self.sigma_turn_rad,
                "estimated": self.estimated}


@dataclass(frozen=True)
class CovarianceNoise:
    """A full covariance ``cov`` (n, 6, 6) per row, in (mm, rad) units of the pose error.

    Each row is factored ``cov = A diag(sigma^2) A^T`` with ``A`` unit lower triangular
    (from its Cholesky factor). Point rows keep the problem's sigmas (their block is
    ignored).
    """

    cov: np.ndarray

    def mixing(self, data, sigma):
        """``(A^-1 (n, 6, 6), sigma (n, 6))``; a pose row's covariance must be positive
        definite."""
        cov = np.asarray(self.cov, dtype=float)
        if cov.shape != (data.n, 6, 6):
            raise InputError(f"the pose covariance must be ({data.n}, 6, 6), got {cov.shape}")
        pose = ~np.asarray(data.is_point, bool)
        D = np.tile(np.eye(6), (data.n, 1, 1))
        sig = np.array(sigma, dtype=float, copy=True)
        try:
            L = np.linalg.cholesky(0.5 * (cov[pose] + np.swapaxes(cov[pose], -1, -2)))
        except np.linalg.LinAlgError as e:
            raise InputError("a pose row's 6x6 covariance is not positive definite") from e
        d = np.diagonal(L, axis1=-2, axis2=-1)
        D[pose] = np.linalg.inv(L / d[:, None, :])
        sig[pose] = d
        return D, sig

    def to_dict(self) -> dict:
        return {"model": "covariance", "rows": int(np.asarray(self.cov).shape[0])}


def estimate_pivot(errors, rows=None) -> dict:
    """The point about which pose errors turn, from a fit's residuals.

    errors : (n, 6) pose errors (mm, rad) of pose rows; rows : (n,) bool, the rows to use
    Returns ``pivot_mm`` (3,) (least squares of ``e_pos ~= c x e_rot``), ``pivot_std_mm`` (3,),
    ``distance_mm`` and its std, ``sigma_pos_mm`` (RMS per coordinate at the pivot),
    ``sigma_turn_rad`` (RMS per axis of the rotation), ``rms_tool_mm`` / ``rms_pivot_mm``
    (position error RMS at the tool frame and at the pivot) and the rows used.
    """
    e = np.asarray(errors, dtype=float)
    use = np.ones(e.shape[0], bool) if rows is None else np.asarray(rows, bool)
    e = e[use]
    if e.shape[0] < 3:
        raise InputError(f"a pivot needs at least 3 pose rows, got {e.shape[0]}")
    A = -se3.hat(e[:, 3:]).reshape(-1, 3)
    b = e[:, :3].reshape(-1)
    c, *_ = np.linalg.lstsq(A, b, rcond=None)
    at = (b - A @ c).reshape(-1, 3)
    dof = max(b.size - 3, 1)
    cov = float(at.ravel() @ at.ravel()) / dof * np.linalg.pinv(A.T @ A)
    dist = float(np.linalg.norm(c))
    u = c / dist if dist > 0 else np.zeros(3)
    rms = lambda v: float(np.sqrt(np.mean(np.sum(v**2, axis=1))))  # noqa: E731
    return {"pivot_mm": c, "pivot_std_mm": np.sqrt(np.diag(cov)), "distance_mm": dist,
            "distance_std_mm": float(np.sqrt(u @ cov @ u)),
            "sigma_pos_mm": float(np.sqrt(np.mean(at**2))),
            "sigma_turn_rad": float(np.sqrt(np.mean(e[:, 3:] ** 2))),
            "rms_tool_mm": rms(e[:, :3]), "rms_pivot_mm": rms(at), "rows": int(e.shape[0])}


def pivot_finding(est: dict) -> list[str] | None:
    """The measuring-side effect in words when the pivot explains the position errors
    (RMS at the pivot below ``FINDING_RATIO`` of the one at the tool frame, the pivot
    ``FINDING_Z`` standard errors away from it), else None."""
    if not (est["rms_pivot_mm"] < FINDING_RATIO * est["rms_tool_mm"]
            and est["distance_mm"] > FINDING_Z * est["distance_std_mm"]):
        return None
    return describe_pivot(est)


def describe_pivot(est: dict) -> list[str]:
    """``pose errors turn about a point 431 +/- 38 mm from the tool frame ...``: where, the
    orientation noise (RMS of the rotation error's norm, with its chi-square standard
    error), the position errors at the tool frame and at the pivot, and the floor that
    noise puts on a held-out position at the tool frame (:func:`noise_floor_mm`)."""
    c = est["pivot_mm"]
    where = " ahead of it (+z)" if c[2] > 0.8 * est["distance_mm"] else ""
    turn = 1e3 * np.sqrt(3) * est["sigma_turn_rad"]
    turn_se = turn / np.sqrt(2 * 3 * est["rows"])
    return [f"pose errors turn about a point {est['distance_mm']:.0f} +/- "
            f"{est['distance_std_mm']:.0f} mm from the tool frame{where} (at "
            f"{', '.join(f'{v:.0f}' for v in c)} mm): orientation noise {turn:.1f} +/- "
            f"{turn_se:.1f} mrad RMS",
            f"position errors {est['rms_tool_mm']:.2f} mm at the tool frame, "
            f"{est['rms_pivot_mm']:.2f} mm at that point (training rows); as measurement noise "
            f"they alone put {noise_floor_mm(est):.2f} mm on every held-out tool position"]


def noise_floor_mm(est: dict) -> float:
    """RMS (mm) of the tool frame's position error that the pivot noise alone gives:
    ``sqrt(2 sigma_turn^2 |c|^2 + 3 sigma_pos^2)`` (an isotropic turn ``w`` about ``c``
    moves the tool frame by ``c x w``)."""
    return float(np.sqrt(2 * (est["sigma_turn_rad"] * est["distance_mm"]) ** 2
                         + 3 * est["sigma_pos_mm"] ** 2))


def finding_dict(est: dict) -> dict:
    """:func:`estimate_pivot`'s result for model.json (lists, floats)."""
    return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in est.items()}
