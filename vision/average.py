"""Multi-frame averaging of one marker in one configuration.

Steps (:func:`average_marker`):

1. Every frame's corners are solved alone (IPPE_SQUARE, both planar solutions refined).
2. Flips: the reference attitude is the chordal mean of the best solutions of the frames
   that are not ambiguous (all frames if every one is); each frame keeps the solution
   closer to it. Frames where that is the second-best solution are counted as
   ``flip-corrected``; if every frame is ambiguous the row is flagged ``ambiguous-pose``.
3. Rejection: frames whose corners disagree with the per-corner median (vibration, a wrong
   detection) are rejected. A frame's score is its chi-square against the median with its
   own corner covariance; a frame is rejected when its score exceeds both ``reject_chi2``
   (8 dof, p ~ 1e-6) and ``(5 x median(sqrt(score)))^2`` -- five times the typical
   disagreement of the set, so that vibration common to all frames (whose scores are far
   above the corner noise) does not reject the ordinary frames. Needs 3 frames.
4. The corners of the frames kept are averaged and solved once (the pose).
5. Spread: 1-sigma of that pose from the per-frame pose scatter / sqrt(N) (N >= 3), but
   never below the prediction from the corner covariance (``predicted_std``, kept for
   comparison); with fewer frames the prediction alone (flag ``spread-from-model``).
   Vibration and other frame-to-frame motion show in the scatter, not in the prediction.
6. Check: the pose-space mean (chordal rotation mean, mean translation) of the per-frame
   poses must agree with the corner-averaged pose within 3 sigma (else
   ``pose-mean-mismatch``).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from calib.utils import se3
from vision.camera import Camera
from vision.pose import SquarePose, solve_planar

REJECT_CHI2 = 40.0
REJECT_SCALE = 5.0


@dataclass(frozen=True)
class FrameCorners:
    """Points of one marker in one frame: ideal px (n, 2) (the 4 corners of a square
    marker, or the chessboard corners of a charuco board seen in that frame), covariance
    (2n, 2n) or None, ``point_ids`` (n,) (None: 0..n-1)."""

    frame: str
    corners_ideal: np.ndarray
    cov_ideal: np.ndarray | None = None
    point_ids: tuple | None = None


@dataclass(frozen=True)
class AveragedPose:
    """Pose of one marker from the frames of one configuration.

    ``T_c_m`` (4, 4) mm or None; ``std`` (6,) [x, y, z mm, rx, ry, rz rad] 1-sigma of the
    averaged pose (camera frame); ``predicted_std`` (6,) the same from the corner noise
    alone; ``cov`` (6, 6) (scatter-based when N >= 3); ``frames_used``/``frames_rejected``
    names; ``reproj_rms_px`` mean per-frame reprojection RMS (ideal px); ``T_c_m_pose_mean``
    pose-space mean; ``frame_poses`` (N, 4, 4) per-frame poses of the frames used;
    ``cov_bias`` (6, 6) or None: a bias common to the frames that averaging cannot reduce
    (a ``noise-unverified`` marker's response bias, vision/unverified.py), already in
    ``cov`` and ``std`` and added again whenever they are recomputed (vision/repeatability.py)."""

    T_c_m: np.ndarray | None
    std: np.ndarray | None
    predicted_std: np.ndarray | None
    cov: np.ndarray | None
    frames_used: tuple = ()
    frames_rejected: tuple = ()
    reproj_rms_px: float = float("nan")
    flags: tuple = ()
    T_c_m_pose_mean: np.ndarray | None = None
    frame_poses: np.ndarray | None = None
    rejected_reasons: dict = field(default_factory=dict)
    cov_bias: np.ndarray | None = None

    @property
    def std_rot_rad(self) -> float:
        """RMS of the three rotation sigmas (rad), the ``std_rot_rad`` of poses_cam.csv."""
        return float("nan") if self.std is None else float(np.sqrt(np.mean(self.std[3:] ** 2)))


def _rot_angle(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.linalg.norm(se3.log_so3(Ra @ Rb.T)))


def pose_deviation(T: np.ndarray, T_ref: np.ndarray) -> np.ndarray:
    """[dt, dw] (6,) with T = [exp(dw) R_ref, t_ref + dt] (camera-frame perturbation)."""
    return np.concatenate([T[:3, 3] - T_ref[:3, 3], se3.log_so3(T[:3, :3] @ T_ref[:3, :3].T)])


def choose_consistent(sols: list[SquarePose]) -> tuple[list[int], np.ndarray, bool]:
    """Index (0 best, 1 alternative) of the solution kept for each frame, the reference
    rotation (3, 3), and whether every frame was ambiguous."""
    clear = [s for s in sols if not s.ambiguous]
    all_ambiguous = not clear
    ref_set = clear if clear else sols
    R_ref = se3.chordal_mean_rotation(np.array([s.best.T_c_m[:3, :3] for s in ref_set]))
    # one refinement of the reference with the majority's choice
    choice = []
    for s in sols:
        opts = s.solutions()
        d = [_rot_angle(o.T_c_m[:3, :3], R_ref) for o in opts]
        choice.append(int(np.argmin(d)))
    R_ref = se3.chordal_mean_rotation(np.array(
        [s.solutions()[k].T_c_m[:3, :3] for s, k in zip(sols, choice)]))
    choice = [int(np.argmin([_rot_angle(o.T_c_m[:3, :3], R_ref) for o in s.solutions()]))
              for s in sols]
    return choice, R_ref, all_ambiguous


def average_marker(camera: Camera, size_mm: float, frames: list[FrameCorners],
                   reject_chi2: float = REJECT_CHI2,
                   nominal_sigma_px: float = 0.05) -> AveragedPose:
    """Averaged pose of one square marker (side ``size_mm``) from its corners in several
    frames; see the module docstring. ``nominal_sigma_px`` stands in for a missing corner
    covariance (e.g. OpenCV's refinements)."""
    h = size_mm / 2.0
    X = {0: [-h, h, 0.0], 1: [h, h, 0.0], 2: [h, -h, 0.0], 3: [-h, -h, 0.0]}
    return average_target(camera, X, frames, reject_chi2, nominal_sigma_px, square=True)


@dataclass(frozen=True)
class _Points:
    """The frames' points on a common grid: ``C`` (F, n, 2) ideal px (NaN where a frame
    does not see a point), per frame the point ids it sees and their covariance."""

    X: np.ndarray  # (n, 3) reference points, mm, in ``ids`` order
    ids: list
    col: dict  # point id -> column of C
    C: np.ndarray
    frame_ids: list
    covs: list

    @classmethod
    def of(cls, X_by_id: dict, frames: list[FrameCorners], nominal_sigma_px: float) -> _Points:
        all_ids = sorted(X_by_id)
        col = {pid: j for j, pid in enumerate(all_ids)}
        C = np.full((len(frames), len(all_ids), 2), np.nan)
        fids, covs = [], []
        for i, f in enumerate(frames):
            ids = list(f.point_ids) if f.point_ids is not None else all_ids[: len(f.corners_ideal)]
            fids.append(ids)
            C[i, [col[p] for p in ids]] = np.asarray(f.corners_ideal, float).reshape(-1, 2)
            covs.append(f.cov_ideal if f.cov_ideal is not None
                        else np.eye(2 * len(ids)) * nominal_sigma_px**2)
        X = np.array([X_by_id[p] for p in all_ids], dtype=float)
        return cls(X, all_ids, col, C, fids, covs)

    def rows(self, i: int) -> list[int]:
        """Columns of C that frame ``i`` sees."""
        return [self.col[p] for p in self.frame_ids[i]]


def _solve_frames(camera: Camera, pts: _Points, square: bool):
    """Every frame's pose on its own: (solutions, indices of the frames that have one)."""
    sols: list[SquarePose] = []
    good = []
    for i in range(pts.C.shape[0]):
        rows = pts.rows(i)
        try:
            sols.append(solve_planar(camera, pts.X[rows], pts.C[i, rows], pts.covs[i],
                                     square=square))
            good.append(i)
        except (ValueError, np.linalg.LinAlgError):
            pass
    return sols, good


def _outlier_frames(pts: _Points, idx: np.ndarray, reject_chi2: float) -> np.ndarray:
    """Which of the frames ``idx`` to keep (bool): a frame whose points disagree with the
    per-point median by more than both ``reject_chi2`` and 5 x the typical disagreement is
    rejected (see the module docstring). Needs 3 frames."""
    keep = np.ones(len(idx), bool)
    if len(idx) < 3:
        return keep
    if np.isnan(pts.C[idx]).any():
        with warnings.catch_warnings():  # points seen in no used frame stay NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            med = np.nanmedian(pts.C[idx], axis=0)
    else:
        med = np.median(pts.C[idx], axis=0)
    score = []
    for i in idx:
        rows = pts.rows(i)
        d = (pts.C[i, rows] - med[rows]).ravel()
        score.append((d @ np.linalg.pinv(pts.covs[i]) @ d) * 8.0 / len(d))  # per 8 dof
    score = np.array(score)
    typical = float(np.median(np.sqrt(score)))
    return score <= max(reject_chi2, (REJECT_SCALE * typical) ** 2)


def _mean_points(pts: _Points, used: np.ndarray):
    """Mean of every point over the frames ``used`` that saw it: (columns seen, means
    (m, 2) px, covariance (2m, 2m) of those means)."""
    cnt = np.sum(np.isfinite(pts.C[used, :, 0]), axis=0)
    seen = np.flatnonzero(cnt > 0)
    Cm = np.nanmean(pts.C[used][:, seen], axis=0)
    pos = {j: k for k, j in enumerate(seen)}
    cov_mean = np.zeros((2 * len(seen), 2 * len(seen)))
    for i in used:
        rows = pts.rows(i)
        w = np.repeat(1.0 / cnt[rows], 2)
        tgt = np.ravel([[2 * pos[r], 2 * pos[r] + 1] for r in rows])
        cov_mean[np.ix_(tgt, tgt)] += pts.covs[i] * np.outer(w, w)
    return seen, Cm, cov_mean


def _spread(Tf: np.ndarray, final, flags: list):
    """Covariance (6, 6) and 1-sigma (6,) of the averaged pose from the per-frame scatter
    (3 frames or more, never below the corner-noise prediction), else the prediction."""
    pred_std = np.sqrt(np.diag(final.cov))
    N = Tf.shape[0]
    if N >= 3:
        dev = np.array([pose_deviation(T, final.T_c_m) for T in Tf])
        cov = np.cov(dev.T, ddof=1) / N
        # a scatter of a few frames can undershoot by chance (N = 5: -35 % often): never
        # report less than the corner noise alone implies
        return cov, np.maximum(np.sqrt(np.diag(cov)), pred_std), pred_std
    flags.append("spread-from-model")
    return final.cov, pred_std, pred_std


def _pose_mean_check(Tf: np.ndarray, final, std, pred_std, flags: list) -> np.ndarray:
    """The pose-space mean of the per-frame poses; flags ``pose-mean-mismatch`` when it is
    more than 3 sigma from the corner-averaged pose."""
    T_pm = se3.make_T(se3.chordal_mean_rotation(Tf[:, :3, :3]), Tf[:, :3, 3].mean(axis=0))
    dv = pose_deviation(T_pm, final.T_c_m)
    tol = 3.0 * np.maximum(std, pred_std) + np.array([1e-6] * 3 + [1e-9] * 3)
    if np.any(np.abs(dv) > tol):
        flags.append("pose-mean-mismatch")
    return T_pm


def average_target(camera: Camera, X_by_id: dict, frames: list[FrameCorners],
                   reject_chi2: float = REJECT_CHI2, nominal_sigma_px: float = 0.05,
                   square: bool = False) -> AveragedPose:
    """Averaged pose of a planar target with reference points ``X_by_id`` {point id: (3,)
    mm} from frames that see some of them (``FrameCorners.point_ids``; None = the ids
    0..n-1 in order). Steps as in the module docstring; the chi-square threshold scales
    with the number of points a frame sees."""
    if not frames:
        return AveragedPose(None, None, None, None, flags=("no-marker",))
    pts = _Points.of(X_by_id, frames, nominal_sigma_px)
    flags = []
    # 1. each frame alone
    sols, good = _solve_frames(camera, pts, square)
    rejected = {frames[i].frame: "no-pose" for i in range(len(frames)) if i not in good}
    if not sols:
        return AveragedPose(None, None, None, None, frames_rejected=tuple(rejected),
                            flags=("no-pose",), rejected_reasons=rejected)
    # 2. flips
    choice, R_ref, all_amb = choose_consistent(sols)
    if all_amb:
        flags.append("ambiguous-pose")
    if any(k == 1 for k in choice):
        flags.append("flip-corrected")
    # 3. point-based rejection against the per-point median
    idx = np.array(good)
    keep = _outlier_frames(pts, idx, reject_chi2)
    for i in idx[~keep]:
        rejected[frames[i].frame] = "outlier"
    if rejected:
        flags.append("rejected-frames")
    used = idx[keep]
    sols_used = [s for s, k in zip(sols, keep) if k]
    choice_used = [c for c, k in zip(choice, keep) if k]
    # 4. the pose of the averaged points
    seen, Cm, cov_mean = _mean_points(pts, used)
    sq = solve_planar(camera, pts.X[seen], Cm, cov_mean, square=square and len(seen) == 4)
    k = int(np.argmin([_rot_angle(o.T_c_m[:3, :3], R_ref) for o in sq.solutions()]))
    final = sq.solutions()[k]
    if k == 1:
        flags.append("flip-corrected")
    # 5. spread from the per-frame poses of the frames used (their chosen solution)
    Tf = np.array([s.solutions()[c].T_c_m for s, c in zip(sols_used, choice_used)])
    rms = float(np.mean([s.solutions()[c].rms_px for s, c in zip(sols_used, choice_used)]))
    cov, std, pred_std = _spread(Tf, final, flags)
    # 6. pose-space mean as a check
    T_pm = _pose_mean_check(Tf, final, std, pred_std, flags)
    return AveragedPose(final.T_c_m, std, pred_std, cov,
                        frames_used=tuple(frames[i].frame for i in used),
                        frames_rejected=tuple(rejected), reproj_rms_px=rms,
                        flags=tuple(dict.fromkeys(flags)), T_c_m_pose_mean=T_pm,
                        frame_poses=Tf, rejected_reasons=rejected)
