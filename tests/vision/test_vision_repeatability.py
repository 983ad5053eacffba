"""Pooled repeatability (vision/repeatability.py): one frame-to-frame scatter per marker.

The world here is a plain Gaussian vibration of known size, drawn apart from the code
(per-frame poses = true pose moved by a random camera-frame twist); the checks compare the
reported sigmas with the errors of the averaged poses, which only a correct pool gets
right.
"""

from dataclasses import replace

import numpy as np
import pytest

from calib.utils import se3
from vision.average import AveragedPose
from vision.repeatability import MIN_POOL_DOF, pool_marker_spreads

SIGMA = np.array([0.06, 0.06, 0.13, 1e-4, 1e-4, 1e-4])  # per frame: mm, mm, mm, rad x3
PRED = np.array([0.002, 0.002, 0.004, 5e-6, 5e-6, 5e-6])  # corner-noise prediction


def _config(rng, n_frames: int, scale: float = 1.0) -> tuple[AveragedPose, np.ndarray]:
    """An averaged pose of ``n_frames`` vibrating frames and its true pose."""
    T_true = se3.make_T(se3.exp_so3(rng.normal(0, 0.5, 3)), rng.normal([0, 0, 450], 50))
    frames = []
    for _ in range(n_frames):
        d = rng.normal(0.0, scale * SIGMA)
        frames.append(se3.make_T(se3.exp_so3(d[3:]) @ T_true[:3, :3], T_true[:3, 3] + d[:3]))
    frames = np.array(frames)
    T_mean = se3.make_T(se3.chordal_mean_rotation(frames[:, :3, :3]), frames[:, :3, 3].mean(0))
    dev = np.array([np.r_[T[:3, 3] - T_mean[:3, 3], se3.log_so3(T[:3, :3] @ T_mean[:3, :3].T)]
                    for T in frames])
    cov = (np.cov(dev.T, ddof=1) / n_frames if n_frames > 1 else np.diag(PRED**2))
    std = np.maximum(np.sqrt(np.diag(cov)), PRED)
    return AveragedPose(T_mean, std, PRED.copy(), cov, frames_used=tuple(range(n_frames)),
                        flags=(), frame_poses=frames), T_true


def _normalised_errors(poses, truths) -> np.ndarray:
    """(n, 6) error of each averaged pose over its reported sigma."""
    out = []
    for p, T in zip(poses, truths):
        e = np.r_[p.T_c_m[:3, 3] - T[:3, 3], se3.log_so3(p.T_c_m[:3, :3] @ T[:3, :3].T)]
        out.append(e / p.std)
    return np.array(out)


def test_pooled_sigma_is_the_vibration_and_explains_the_errors():
    rng = np.random.default_rng(3)
    made = [_config(rng, 3) for _ in range(60)]
    poses, truths = [m[0] for m in made], [m[1] for m in made]
    pooled, pool = pool_marker_spreads(poses)
    assert pool is not None and pool.dof == 120 and pool.n_configs == 60
    # 120 dof: the pooled sigma is known to +/- 6.5 % (1 sigma); 20 % is 3 sigma
    np.testing.assert_allclose(pool.std_per_frame, SIGMA, rtol=0.20)
    z_pooled = _normalised_errors(pooled, truths)
    z_own = _normalised_errors(poses, truths)
    # pooled: mean square 1 (360 values: +/- 0.075); own 3-frame sigmas: a t(2)-like
    # ratio whose mean square is unbounded (measured 3-10 here)
    assert 0.75 < np.mean(z_pooled**2) < 1.3
    assert np.mean(z_own**2) > 2.0
    # 60 x 6 tests at p = 1e-3: 0.36 "vibrates more" expected by chance
    assert sum("spread-pooled" in p.flags for p in pooled) >= 58


def test_a_configuration_that_vibrates_more_keeps_its_own_scatter():
    rng = np.random.default_rng(4)
    made = [_config(rng, 5) for _ in range(30)] + [_config(rng, 5, scale=10.0)]
    pooled, pool = pool_marker_spreads([m[0] for m in made])
    loud = pooled[-1]
    assert "spread-own" in loud.flags
    # its own scatter (10x the pool's) is kept, not the pool's
    assert loud.std[2] > 4.0 * SIGMA[2] / np.sqrt(5)
    own = sum("spread-own" in p.flags for p in pooled[:-1])
    assert own <= 2  # 30 x 6 tests at p = 1e-3: 0.18 expected by chance


def test_no_pool_below_its_minimum_dof_and_single_frames_get_the_pool():
    rng = np.random.default_rng(5)
    few = [_config(rng, 3)[0] for _ in range(MIN_POOL_DOF // 2 - 1)]
    out, pool = pool_marker_spreads(few)
    assert pool is None and all(a is b for a, b in zip(out, few))
    # a single frame: its corner-noise sigma misses the vibration; the pool's replaces it
    one = replace(_config(rng, 1)[0], std=PRED.copy(), cov=np.diag(PRED**2))
    out, pool = pool_marker_spreads([_config(rng, 3)[0] for _ in range(10)] + [one])
    assert pool is not None and "spread-pooled" in out[-1].flags
    np.testing.assert_allclose(out[-1].std, pool.std_per_frame)
    # 20 dof: +/- 16 % per sigma; 50 % is 3 sigma
    np.testing.assert_allclose(out[-1].std, SIGMA, rtol=0.5)


def test_the_floor_is_the_corner_noise_prediction():
    rng = np.random.default_rng(6)
    quiet = []
    for _ in range(20):
        p, _T = _config(rng, 3, scale=1e-3)
        quiet.append(p)
    pooled, _pool = pool_marker_spreads(quiet)
    for p in pooled:
        assert np.all(p.std >= PRED)
        np.testing.assert_allclose(p.std, PRED)


@pytest.mark.parametrize("n_configs", [12])
def test_vision_result_pools_per_marker(n_configs):
    from vision.folder import ConfigResult, MarkerResult, VisionResult

    rng = np.random.default_rng(7)
    configs = []
    for i in range(n_configs):
        arm, _ = _config(rng, 3)
        post, _ = _config(rng, 3, scale=0.01)
        configs.append(ConfigResult(f"{i:03d}", "", 3, (
            MarkerResult(f"{i:03d}", 1, "marker-1", 3, arm, ("ok",)),
            MarkerResult(f"{i:03d}", 2, "marker-2", 3, post, ("ok",)))))
    vr = VisionResult.from_configs(configs, [])
    assert set(vr.repeatability) == {1, 2}
    # one pool per marker: the post's is 100x smaller than the arm's
    ratio = vr.repeatability[1].std_per_frame[:3] / vr.repeatability[2].std_per_frame[:3]
    assert np.all((ratio > 60) & (ratio < 160))
    rows = vr.rows()
    assert sum("spread-pooled" in r["flags"] for r in rows) >= len(rows) - 2
    assert "repeatability of one frame" in vr.summary()


def test_a_common_bias_stays_in_cov_and_std_after_pooling():
    """A bias common to a configuration's frames (a noise-unverified marker's response
    bias, vision/unverified.py: drawn once per configuration, 0.4 mm of depth, 7x the
    5-frame vibration) is invisible to the frame scatter; kept as ``cov_bias`` it stays in
    the pooled ``cov`` and ``std`` alike: the depth errors over their sigma have an RMS
    in 0.7-1.35 (40 configurations: +- 0.11 at 1 sigma; measured 1.03), against 7.1
    without it."""
    rng = np.random.default_rng(11)
    B = np.diag([0.0, 0.0, 0.4**2, 0.0, 0.0, 0.0])
    poses, truths = [], []
    for _ in range(40):
        p, T = _config(rng, 5)
        b = np.array([0.0, 0.0, rng.normal(0.0, 0.4)])
        Tf = p.frame_poses.copy()
        Tf[:, :3, 3] += b
        Tm = p.T_c_m.copy()
        Tm[:3, 3] += b
        poses.append(replace(p, T_c_m=Tm, frame_poses=Tf, cov=p.cov + B, cov_bias=B,
                             std=np.sqrt(p.std**2 + np.diag(B))))
        truths.append(T)
    pooled, pool = pool_marker_spreads(poses)
    assert pool is not None
    z = _normalised_errors(pooled, truths)[:, 2]
    assert 0.7 < np.sqrt(np.mean(z**2)) < 1.35, z
    for p in pooled:
        assert p.cov[2, 2] == pytest.approx(p.std[2] ** 2, rel=1e-9)
    plain, _ = pool_marker_spreads([replace(p, cov_bias=None) for p in poses])
    assert np.sqrt(np.mean(_normalised_errors(plain, truths)[:, 2] ** 2)) > 3.0
