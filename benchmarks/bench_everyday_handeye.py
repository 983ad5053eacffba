"""The everyday hand-eye (``elastocal handeye --setup eye-in-hand``) on its own synthetic
world (elastocal.worlds.eye_in_hand_world) and on the real UR10 set.

Prints, for 20 poses per data set:

1. Monte Carlo on one fixed geometry (``--seeds`` noise draws): X's error (RMS of the
   position / rotation error norms, and their 95th percentile), and per component the
   spread of the estimates over the mean reported 1-sigma (1 = the uncertainty is right);
2. random geometries (a new world and new views per seed): the same error figures and the
   share of results whose error is within the reported covariance (chi-square 6 at 99 %);
3. 1 of 20 pose pairs (5 %) corrupted, gross (3-30 mm, 0.5-5 deg), subtle (0.05-1 mm,
   0.01-0.2 deg, i.e. 1-20 robot sigmas) and near the detection limit (0.05-0.3 mm,
   0.005-0.03 deg: mostly not detectable), each against the same world and noise without the
   corruption (the clean twin): how many corrupted pairs are named as outliers, good pairs
   wrongly named, the mean inflation of X's sigma, and whether the reported covariance is
   honest: the share of trusted results whose X error is beyond it at p 0.05 and 0.01 and
   the mean chi-square 6 (0.05, 0.01, 6 when it is right), and the count trusted while
   wrong (beyond p 1e-3, chi-square 6 > 22.5, and p 1e-4, > 27.9) with the count an honest
   covariance gives by chance (n x 1e-3);
4. eye-to-hand, the same Monte Carlo on fewer seeds;
5. the UR10 set of tests/data/ur10_handeye (camera in the board frame, joints,
   URDF to wrist_3_link) with the default sigmas and with 1 mm / 1 mrad and 3 mm / 6 mrad
   on the robot side (the nominal kinematics' level).

Run: ``OMP_NUM_THREADS=1 python benchmarks/bench_everyday_handeye.py [--seeds 200]``
(about 4 minutes at 200 seeds on one core).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import tempfile
from pathlib import Path

import numpy as np
from scipy.stats import chi2 as chi2_dist

# this checkout's packages, not an installed copy's (as the other benchmarks)
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib.robot.urdf_convert import load_robot_description
from calib.utils import se3
from elastocal.worlds.eye_in_hand_world import default_eye_in_hand_world
from handeye.everyday import solve_everyday
from handeye.everyday_io import read_camera_poses, read_joint_poses, read_robot_poses

UR10 = Path(__file__).resolve().parents[1] / "tests" / "data" / "ur10_handeye"
WRONG = chi2_dist.isf(1e-3, 6)
WRONG_4 = chi2_dist.isf(1e-4, 6)
COVER = chi2_dist.isf(0.01, 6)


def _error(T, T_true):
    """[dp mm, dw rad] of T against the truth, in the solver's reported convention."""
    return np.concatenate([T[:3, 3] - T_true[:3, 3],
                           se3.log_so3(T[:3, :3] @ T_true[:3, :3].T)])


def run_once(world, rng, corrupt=0, poses=None, n=20, setup="eye-in-hand"):
    """Solve one sample through the files a user would write. Returns (result, sample)."""
    s = world.sample(n, rng, corrupt=corrupt, poses=poses)
    with tempfile.TemporaryDirectory() as d:
        p = s.write(d)
        cam, rob = read_camera_poses(p["camera"]), read_robot_poses(p["robot"])
    res = solve_everyday(setup, cam.ids, rob.T, rob.cov, cam.T, cam.cov,
                         noise={"camera": cam.sigma_source, "robot": rob.sigma_source})
    return res, s


def _stats(errs, sigmas, maha):
    e = np.array(errs)
    pos, rot = np.linalg.norm(e[:, :3], axis=1), 1e3 * np.linalg.norm(e[:, 3:], axis=1)
    ratio = e.std(axis=0) / np.mean(sigmas, axis=0) * np.array([1, 1, 1, 1e3, 1e3, 1e3])
    comp = np.sqrt(np.mean(e ** 2, axis=0)) * [1, 1, 1, 1e3, 1e3, 1e3]
    return (f"X error RMS (norm) {math.sqrt(np.mean(pos ** 2)):.4f} mm / "
            f"{math.sqrt(np.mean(rot ** 2)):.4f} mrad, 95% {np.percentile(pos, 95):.4f} mm / "
            f"{np.percentile(rot, 95):.4f} mrad; within the reported covariance (99%) "
            f"{np.mean(np.array(maha) < COVER):.1%}\n  X error RMS per component (x y z mm, "
            f"rx ry rz mrad): " + " ".join(f"{v:.4f}" for v in comp)), ratio


def cramer_rao(world, poses, setup):
    """The bound (norm of X's position / rotation 1-sigma, mm / mrad) of the world's noise at
    its true poses: the inverse Fisher information of the pose equations, whitened by the
    true covariances (the solver's first-order model, evaluated at the truth)."""
    from handeye.everyday import _jacobian
    from handeye.everyday_io import camera_rows

    s = world.sample(len(poses[0]), np.random.default_rng(0), poses=poses, noise=False)
    u = np.array([1, 1, 1, 1e-3, 1e-3, 1e-3])
    cam = camera_rows(s.ids, s.T_cam_board, np.einsum("ni,ij->nij", (s.sigma_camera * u) ** 2,
                                                        np.eye(6)), "", "")
    SA = np.einsum("ni,ij->nij", (s.sigma_robot * u) ** 2, np.eye(6))
    B, SB = cam.T, cam.cov
    if setup == "eye-to-hand":
        B, Ad = se3.inv(cam.T), se3.adjoint(cam.T)
        SB = Ad @ cam.cov @ np.swapaxes(Ad, 1, 2)
    _, J = _jacobian(world.X, world.Z, s.T_base_flange, B, SA, SB)
    C = np.linalg.inv(np.einsum("nik,nil->kl", J, J))
    return math.sqrt(np.trace(C[:3, :3])), 1e3 * math.sqrt(np.trace(C[3:6, 3:6]))


def monte_carlo(seeds, setup="eye-in-hand"):
    world = default_eye_in_hand_world(0, setup=setup)
    poses = world.true_poses(20, np.random.default_rng(12345))
    errs, sig, maha, sig_z, errs_z, trusted = [], [], [], [], [], 0
    for seed in range(seeds):
        res, s = run_once(world, np.random.default_rng(seed), poses=poses, setup=setup)
        e = _error(res.X, s.X_true)
        errs.append(e)
        errs_z.append(_error(res.Z, s.Z_true))
        sig.append(res.sigma("X"))
        sig_z.append(res.sigma("Z"))
        maha.append(float(e @ np.linalg.solve(res.cov[:6, :6], e)))
        trusted += res.trusted
    text, ratio = _stats(errs, sig, maha)
    _, ratio_z = _stats(errs_z, sig_z, maha)
    print(f"[{setup}, fixed geometry, {seeds} noise seeds] {text}; trusted {trusted}/{seeds}")
    sg = np.array(sig)
    crb_mm, crb_mrad = cramer_rao(world, poses, setup)
    norm = np.sqrt(np.mean(np.sum(sg[:, :3] ** 2, 1))), np.sqrt(np.mean(np.sum(sg[:, 3:] ** 2, 1)))
    print(f"  reported 1-sigma as a norm (RMS over the seeds) {norm[0]:.4f} mm / {norm[1]:.4f} "
          "mrad; Cramer-Rao bound at the truth "
          f"{crb_mm:.4f} mm / {crb_mrad:.4f} mrad")
    print("  MC spread / reported sigma, X (x y z rx ry rz): "
          + " ".join(f"{v:.3f}" for v in ratio) + "; Z: " + " ".join(f"{v:.3f}" for v in ratio_z))
    print(f"  largest deviation from 1: X {np.max(np.abs(ratio - 1)):.1%}, "
          f"Z {np.max(np.abs(ratio_z - 1)):.1%}")


def random_geometries(seeds):
    errs, sig, maha, trusted = [], [], [], 0
    for seed in range(seeds):
        world = default_eye_in_hand_world(1000 + seed)
        res, s = run_once(world, np.random.default_rng(seed))
        e = _error(res.X, s.X_true)
        errs.append(e)
        sig.append(res.sigma("X"))
        maha.append(float(e @ np.linalg.solve(res.cov[:6, :6], e)))
        trusted += res.trusted
    text, _ = _stats(errs, sig, maha)
    z = np.array(errs) / np.array(sig) * np.array([1, 1, 1, 1e3, 1e3, 1e3])
    print(f"[eye-in-hand, random geometry, {seeds} seeds] {text}; trusted {trusted}/{seeds}")
    print("  RMS of error / reported sigma (x y z rx ry rz): "
          + " ".join(f"{v:.3f}" for v in np.sqrt(np.mean(z ** 2, axis=0))))


def _tails(m, t):
    """Shares of the trusted results (m: chi2_6 of X's error, t: trusted) beyond p 0.05 / 0.01,
    their mean (6 when the covariance is right) and the counts beyond p 1e-3 / 1e-4."""
    mt = m[t] if np.any(t) else np.array([np.nan])
    return (f"beyond p 0.05 {np.mean(mt > chi2_dist.isf(0.05, 6)):.3f}, 0.01 "
            f"{np.mean(mt > chi2_dist.isf(0.01, 6)):.3f}, mean chi2_6 {np.mean(mt):.2f}; trusted "
            f"while wrong {int(np.sum(t & (m > WRONG)))} at p 1e-3 (chance {t.sum() * 1e-3:.2f}), "
            f"{int(np.sum(t & (m > WRONG_4)))} at p 1e-4; largest chi2_6 of a trusted X {np.max(mt):.1f}")


def corrupted(seeds, classes):
    """Per seed one world, solved clean and with 1 of 20 pairs corrupted by each class
    (label, mm range, deg range); prints one line per class and the clean twin's."""
    rows = {lab: [] for lab in ["clean"] + [c[0] for c in classes]}
    for seed in range(seeds):
        for lab, mm, deg in [("clean", (3.0, 30.0), (0.5, 5.0))] + list(classes):
            world = default_eye_in_hand_world(2000 + seed, corrupt_mm=mm, corrupt_deg=deg)
            res, s = run_once(world, np.random.default_rng(seed), corrupt=int(lab != "clean"))
            e = _error(res.X, s.X_true)
            rows[lab].append((float(e @ np.linalg.solve(res.cov[:6, :6], e)), res.trusted,
                              set(s.corrupted) <= set(res.outliers),
                              len(set(res.outliers) - set(s.corrupted)), res.factor))
    for lab, (_, mm, deg) in zip(rows, [("clean", None, None)] + list(classes)):
        m, t, named, false, f = (np.array(v) for v in zip(*rows[lab]))
        what = "clean twins" if lab == "clean" else f"1 of 20 pairs off by {mm[0]:g}-{mm[1]:g} mm, "\
            f"{deg[0]:g}-{deg[1]:g} deg"
        named_txt = ("no corrupted pair" if lab == "clean"
                     else f"corrupted pair named {int(named.sum())}/{seeds}")
        print(f"[{lab}: {what}, {seeds} seeds] {named_txt}, "
              f"good pairs named {int(false.sum())}, trusted {int(t.sum())}, X sigma inflated "
              f"x{np.mean(f):.3f} on average")
        print("  " + _tails(m, t.astype(bool)))


def _ur10_files(folder):
    rows = list(csv.DictReader((UR10 / "calibration.csv").open()))
    joints = [k for k in rows[0] if k.endswith("_joint")]
    cam = ["pose,x_m,y_m,z_m,roll_rad,pitch_rad,yaw_rad"]
    jl = ["pose," + ",".join(f"{j}_rad" for j in joints)]
    for i, r in enumerate(rows, start=1):
        cam.append(",".join([f"u{i:02d}"] + [r[k] for k in ("x1", "y1", "z1", "phix1", "phiy1",
                                                            "phiz1")]))
        jl.append(",".join([f"u{i:02d}"] + [r[j] for j in joints]))
    (folder / "camera.csv").write_text("\n".join(cam) + "\n")
    (folder / "joints.csv").write_text("\n".join(jl) + "\n")


def ur10():
    if not (UR10 / "calibration.csv").is_file():
        print("[UR10] data not found, skipped")
        return
    robot = load_robot_description(UR10 / "ur10_robot.urdf", None, "wrist_3_link")
    with tempfile.TemporaryDirectory() as d:
        _ur10_files(Path(d))
        cam = read_camera_poses(Path(d) / "camera.csv", "camera-in-board")
        for label, rsig in (("default sigmas", None), ("robot 1 mm / 1 mrad", (1.0, 1.0)),
                            ("robot 3 mm / 6 mrad", (3.0, 6.0))):
            rob, _ = read_joint_poses(Path(d) / "joints.csv", robot,
                                      *(() if rsig is None else (rsig,)))
            res = solve_everyday("eye-in-hand", cam.ids, rob.T, rob.cov, cam.T, cam.cov,
                                 noise={"camera": cam.sigma_source, "robot": rob.sigma_source})
            kept = [p for p in res.poses if not p["outlier"]]
            allp = res.poses
            rms = lambda ps, k: math.sqrt(np.mean([p[k] ** 2 for p in ps]))  # noqa: E731
            print(f"[UR10, 23 postures, {label}] camera position residual RMS "
                  f"{rms(kept, 'pos_mm'):.2f} mm / {rms(kept, 'rot_mrad'):.2f} mrad on the "
                  f"{len(kept)} kept ({rms(allp, 'pos_mm'):.2f} mm / {rms(allp, 'rot_mrad'):.2f}"
                  f" mrad on all); outliers {', '.join(res.outliers) or 'none'}; "
                  f"{'trusted' if res.trusted else 'NOT trusted'}")
            for c in res.checks:
                print(f"    {c.level}: {c.name}: {c.message}"[:160])
            print(f"    X = T_flange_cam xyz {' '.join(f'{v:.1f}' for v in res.X[:3, 3])} mm, "
                  f"sigma {' '.join(f'{v:.2f}' for v in res.sigma('X')[:3])} mm")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--parts", default="mc,random,corrupted,eye-to-hand,ur10",
                    help="comma-separated parts to run (default all)")
    a = ap.parse_args()
    parts = set(a.parts.split(","))
    if "mc" in parts:
        monte_carlo(a.seeds)
    if "random" in parts:
        random_geometries(a.seeds // 2)
    if "corrupted" in parts:
        corrupted(a.seeds // 2, [("gross", (3.0, 30.0), (0.5, 5.0)),
                                 ("subtle", (0.05, 1.0), (0.01, 0.2)),
                                 ("near the detection limit", (0.05, 0.3), (0.005, 0.03))])
    if "eye-to-hand" in parts:
        monte_carlo(max(a.seeds // 4, 10), setup="eye-to-hand")
    if "ur10" in parts:
        ur10()


if __name__ == "__main__":
    main()
