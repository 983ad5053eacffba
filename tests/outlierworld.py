"""Pose tables with gross rows, for tests/calib/identify/test_outliers.py and benchmarks/bench_outliers.py.

Independent of calib's model: the arm is elastocal/worlds/floor_world.py's ``World`` (its own MDH
forward kinematics, random geometric and elastic errors the paper's model can represent,
body-frame Gaussian noise). The corruptions are applied to measured poses here, in closed
form (scipy rotations), to rows chosen at random:

- ``5mm`` / ``20mm``: the position moved by that much in a random direction (base frame);
- ``5deg``: the orientation turned by 5 deg about a random axis (measured frame);
- ``flip``: turned by 180 deg about a random axis in the marker plane (x-y of the measured
  frame), the position kept: a flipped marker orientation;
- ``mixed``: the four kinds in turn.

The clean table of a seed is the same for every corruption (the corruption has its own
random stream), so a corrupted fit is compared with the clean fit of the same data; the
held-out truth is the world's pose of other random configurations, without noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from calib import PoseTable
from elastocal.worlds.floor_world import World, noisy

KINDS = ("5mm", "20mm", "5deg", "flip")


@dataclass(frozen=True)
class Corrupted:
    """A clean table, the same with ``bad`` rows corrupted, and held-out configurations
    with their true poses."""

    robot: object
    clean: PoseTable
    corrupted: PoseTable
    bad: np.ndarray
    test: PoseTable
    test_truth: np.ndarray
    kind: str

    @property
    def bad_configs(self) -> set:
        return {self.clean.config[i] for i in self.bad}

    def without_bad(self) -> PoseTable:
        """The clean table without the corrupted rows (the best a row-wise screen can do)."""
        keep = np.ones(self.clean.n, bool)
        keep[self.bad] = False
        return self.clean.subset(keep)


def _random_unit(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def corrupt(T: np.ndarray, kind: str, rng) -> np.ndarray:
    """One measured pose (4, 4) corrupted by ``kind`` (module docstring)."""
    out = T.copy()
    if kind in ("5mm", "20mm"):
        out[:3, 3] += float(kind[:-2]) * _random_unit(rng, 1)[0]
    elif kind == "5deg":
        out[:3, :3] = T[:3, :3] @ Rotation.from_rotvec(np.radians(5.0) * _random_unit(rng, 1)[0]).as_matrix()
    elif kind == "flip":
        a = rng.uniform(0, 2 * np.pi)
        axis = np.array([np.cos(a), np.sin(a), 0.0])
        out[:3, :3] = T[:3, :3] @ Rotation.from_rotvec(np.pi * axis).as_matrix()
    else:
        raise ValueError(f"unknown corruption {kind!r}")
    return out


def sigma_columns(rng, n, sigma_pos_mm, sigma_rot_rad, frames):
    """Per-row noise levels (0.6-1.6x) and their estimates from ``frames`` frames (3 (F-1)
    dof per row, as a frame spread gives): ``(true_pos, true_rot, est_pos, est_rot, dof)``."""
    level = rng.uniform(0.6, 1.6, n)
    dof = 3.0 * (frames - 1)
    est = np.sqrt(rng.chisquare(dof, (2, n)) / dof)
    sp, sr = sigma_pos_mm * level, sigma_rot_rad * level
    return sp, sr, sp * est[0], sr * est[1], np.full(n, dof)


def make_case(robot, kind: str = "none", n_bad: int = 0, seed: int = 0, n: int = 60, n_test: int = 300,
              sigma_pos_mm: float = 0.02, sigma_rot_rad: float = 5e-5, frames: int = 0) -> Corrupted:
    """A seed's clean table of ``n`` configurations and ``n_bad`` rows of it corrupted by
    ``kind`` (one of :data:`KINDS`, "mixed", or "none"). ``frames`` > 1 gives the table
    per-row sigma columns estimated from that many frames (``sigma_dof`` 3 (frames - 1))."""
    rng = np.random.default_rng(seed)
    world = World.random(robot, rng)
    q = robot.random_configurations(n, rng)
    q_test = robot.random_configurations(n_test, rng)
    cols = {}
    if frames > 1:
        sp, sr, est_p, est_r, dof = sigma_columns(rng, n, sigma_pos_mm, sigma_rot_rad, frames)
        T = noisy(world.pose(q), sp, sr, rng)
        cols = {"sigma_pos_mm": est_p, "sigma_rot_rad": est_r, "sigma_dof": dof}
    else:
        T = noisy(world.pose(q), sigma_pos_mm, sigma_rot_rad, rng)
    clean = PoseTable(config=[f"c{i:02d}" for i in range(n)], seq=np.arange(n), q_rad=q, T_0_K=T,
                      source=f"elastocal.worlds.outlier_world:{seed}", **cols)
    crng = np.random.default_rng([seed, KINDS.index(kind) if kind in KINDS else 7, n_bad])
    bad = np.sort(crng.choice(n, n_bad, replace=False)) if n_bad else np.zeros(0, int)
    T_bad = T.copy()
    for j, i in enumerate(bad):
        T_bad[i] = corrupt(T[i], KINDS[j % len(KINDS)] if kind == "mixed" else kind, crng)
    test = PoseTable(config=[f"t{i}" for i in range(n_test)], seq=np.arange(n_test), q_rad=q_test)
    return Corrupted(robot, clean, clean.with_poses(T_bad), bad, test, world.pose(q_test), kind)


def heldout_median_mm(cal, case: Corrupted) -> float:
    """Median position error (mm) of ``cal`` on the held-out configurations."""
    d = cal.predict(case.test)[:, :3, 3] - case.test_truth[:, :3, 3]
    return float(np.median(np.linalg.norm(d, axis=1)))
