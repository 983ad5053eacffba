"""Hand-eye accuracy on the synthetic world, against ground truth and Monte Carlo.

    python benchmarks/bench_handeye.py                 # 200 Monte Carlo runs (~1 min)
    python benchmarks/bench_handeye.py --runs 50       # quicker
    python benchmarks/bench_handeye.py --quick         # 20 runs, a smoke test

What it does (docs/handeye.md quotes its figures):

1. The paper's experiment world (``default_world(seed)``), 60 calibration configurations
   with marker-1 visible, the synthetic tracker job (synthetic_images/tracker.py: MPE read
   as 2 sigma, 1-sigma ~10 um per coordinate here) and camera poses simulated as the true
   poses plus the paper's repeatability over sqrt(50) frames (0.0085 / 0.0085 / 0.018 mm)
   and 0.05 mrad per rotation component (no images are rendered).
2. One full run of ``compute_handeye`` on the written files: errors against the truth
   (``T_c_0`` of each route; ``T_K_m1`` against the truth expressed in the F_8 convention
   of the procedure -- see handeye/axes.py) next to the uncertainty it reports.
3. Monte Carlo of the same chain (new tracker and camera noise each run): the spread of the
   estimates and their RMS error against the truth, next to the reported 1-sigma. Pass
   when they agree within 1.5x and the targets of issue 4 hold: ``T_c_0`` within 0.1 mm and
   0.2 mrad, ``T_K_m1`` within 0.05 mm and 0.2 mrad (the 95th percentile of the Monte Carlo
   errors is printed too).
4. The classic solvers (OpenCV AX=XB, AX=ZB) on the same elastic arm fed with the nominal
   kinematics -- and, to show the solvers themselves are fine, with the true kinematics;
   the paper's plain arcs without nests; and the pose table error each route leaves.
Timing of ``compute_handeye`` is printed against the time to read its input files in the
same run (the ratio is what to compare between machines).
"""

from __future__ import annotations

import argparse
import math
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib.tables.posetable import PoseTable
from calib.utils import se3
from calib.utils.fileio import read_json
from handeye import (
    HandEyeOptions,
    classic_hand_eye,
    compute_handeye,
    read_poses_cam,
    read_tracker,
    solve_handeye,
)
from handeye.chain import load_setup
from handeye.posechain import pose_table
from handeye.poses_cam import write_poses_cam
from synthetic_images.tracker import (
    TrackerSettings,
    setup_configurations,
    simulate_poses_cam,
    write_handeye_dataset,
    write_tracker_files,
)
from synthetic_images.world import default_world

TARGETS = {"T_c_0": (0.1, 0.2), "T_K_m1": (0.05, 0.2)}  # mm, mrad


def visible_configs(world, n, seed):
    try:
        from synthetic_images.visibility import visible_pool

        q = visible_pool(world, n, np.random.default_rng(seed), margin=0.05)
    except ImportError:
        rng = np.random.default_rng(seed)
        q = world.robot.random_configurations(20 * n, rng, margin=0.05)
        t = PoseTable([f"q{i}" for i in range(len(q))], np.arange(len(q)), q)
        q = q[world.marker1_visible(t)][:n]
    return PoseTable([f"c{i + 1:03d}" for i in range(len(q))], np.arange(1, len(q) + 1), q)


def err(T_true, T_est):
    """(position error norm mm, rotation error norm mrad, 6-vector) in the child frame."""
    e = se3.pose_error(T_true, T_est)
    return float(np.linalg.norm(e[:3])), float(1e3 * np.linalg.norm(e[3:])), e


def expected_norm(cov):
    """RMS norm (position mm, rotation mrad) of a 6-dof error with covariance ``cov``."""
    return math.sqrt(np.trace(cov[:3, :3])), 1e3 * math.sqrt(np.trace(cov[3:, 3:]))


def one_mc_run(world, configs, plan, settings, rng, tmp: Path, T_m2_0, opts):
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    write_tracker_files(world, tmp, rng, settings, plan, render_missing=False)
    rows = simulate_poses_cam(world, [configs, plan.camera], rng)
    write_poses_cam(tmp / "poses_cam.csv", rows)
    tracker = read_tracker(tmp / "tracker", k=world.robot.k, markers=world.markers)
    pc = read_poses_cam(tmp / "poses_cam.csv", world.markers)
    return solve_handeye(world.robot, tracker, pc, T_m2_0, opts)


def gauge_free_pose_error(T_true, T_meas):
    """Position / rotation error of measured flange poses after removing the constant
    rotation about and shift along Z_K that the identification absorbs (z0_K, d_K)."""
    E = se3.pose_error(T_true, T_meas)
    E[:, 2] -= E[:, 2].mean()
    E[:, 5] -= E[:, 5].mean()
    return np.linalg.norm(E[:, :3], axis=1), np.linalg.norm(E[:, 3:], axis=1)


@dataclass(frozen=True)
class Bench:
    """The synthetic world, its configurations and the dataset every section uses."""

    world: object
    K: int
    configs: PoseTable
    settings: TrackerSettings
    plan: object
    work: Path
    ds: Path
    T_conv: np.ndarray  # true T_K_m1 in the F_K convention of the procedure

    @property
    def T_c_0_true(self) -> np.ndarray:
        return self.world.T_c_0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=200, help="Monte Carlo runs")
    ap.add_argument("--quick", action="store_true", help="20 runs")
    ap.add_argument("--seed", type=int, default=0, help="world seed")
    ap.add_argument("--configs", type=int, default=60, help="calibration configurations")
    args = ap.parse_args(argv)
    runs = 20 if args.quick else args.runs
    world = default_world(args.seed)
    K = world.robot.k
    configs = visible_configs(world, args.configs, args.seed + 1)
    settings = TrackerSettings()
    plan = setup_configurations(world, settings)
    work = Path(tempfile.mkdtemp(prefix="bench_handeye_"))
    try:
        return _run(world, K, configs, settings, plan, work, runs, args)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _run(world, K, configs, settings, plan, work, runs, args) -> int:
    ds = work / "dataset"
    write_handeye_dataset(world, ds, configs, np.random.default_rng(100), settings, plan)
    tt = read_json(ds / "truth" / "tracker_truth.json")
    b = Bench(world, K, configs, settings, plan, work, ds, np.asarray(tt["T_K_m1_convention"]))
    print(f"# hand-eye on the synthetic paper world (seed {args.seed}): {configs.n} calibration "
          f"configurations, {plan.configs.n} tracker configurations ({plan.camera.n} "
          "photographed)")
    s = TrackerSettings().sigma_mm(np.array([[1300.0, 0, 0]]))[0]
    print(f"tracker noise: MPE 15 um + 5 um/m read as 2 sigma -> {1e3 * s:.1f} um per coordinate "
          "at 1.3 m; nests averaged over 100 readings")
    res = full_run(b)
    all_ok = monte_carlo(b, res, runs)
    pc = read_poses_cam(ds / "poses_cam.csv", world.markers)
    classic_solvers(b, res, pc)
    variants(b)
    # the poses chain, once
    out = pose_table(configs, pc, res.transforms(), world.robot)
    p, r = gauge_free_pose_error(world.truth.frame_poses(out.table)[:, -1], out.table.T_0_K)
    print(f"\npose table from the tracker route: {out.table.n} rows, position error median "
          f"{1e3 * np.median(p):.1f} um (reported sigma_pos_mm median "
          f"{1e3 * np.median(out.table.sigma_pos_mm):.1f} um per component, i.e. "
          f"{1e3 * math.sqrt(3) * np.median(out.table.sigma_pos_mm):.1f} um as a norm)")
    print(f"\nRESULT: {'PASS' if all_ok else 'FAIL'}")
    return 0 if all_ok else 1


def full_run(b: Bench):
    """One run of compute_handeye on the written files: errors against the truth next to
    the reported uncertainty, and its time against reading the inputs."""
    K = b.K
    t0 = time.perf_counter()
    read_tracker(b.ds / "tracker", k=K, markers=b.world.markers)
    read_poses_cam(b.ds / "poses_cam.csv", b.world.markers)
    t_read = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = compute_handeye(b.ds, markers=b.world.markers)
    t_he = time.perf_counter() - t0
    print(f"\n## one run of compute_handeye ({t_he:.2f} s = {t_he / t_read:.0f} x the time to "
          "read its inputs)")
    print(f"{'transform':22s} {'err mm':>9s} {'err mrad':>9s} {'1-sigma mm':>11s} "
          f"{'1-sigma mrad':>12s}")
    rows = [(f"T_c_0 {k}", b.T_c_0_true, r) for k, r in res.routes.items() if r is not None]
    rows.append((f"T_{K}_m1", b.T_conv, res.T_K_m1))
    for name, Tt, est in rows:
        ep, er, _ = err(Tt, est.T)
        sp, sr = expected_norm(est.cov)
        print(f"{name:22s} {ep:9.4f} {er:9.4f} {sp:11.4f} {sr:12.4f}")
    print(f"(T_c_0 used downstream: {res.T_c_0.method}; dual-target vs direct: chi2(6) = "
          f"{res.consistency.get('chi2', float('nan')):.2f}, p = "
          f"{res.consistency.get('p_value', float('nan')):.3f})")
    T_w = np.asarray(b.world.T_K_m1)
    ep, er, _ = err(T_w, res.T_K_m1.T)
    print(f"T_{K}_m1 against the world's own F_{K} (includes the F_{K} convention: d_{K} and "
          f"theta_{K} error): {ep:.3f} mm, {er:.3f} mrad")
    return res


def monte_carlo_estimates(b: Bench, res, runs: int) -> dict:
    """The estimates of ``runs`` runs of the chain with new tracker and camera noise;
    the combined route with the weights of the full run ``res``."""
    setup = load_setup(b.ds / "setup.json")
    opts = HandEyeOptions(uncertainty=False, classic=False)
    rng = np.random.default_rng(12345)
    ests = {"T_c_0 combined": [], "T_c_0 dual-target": [], "T_c_0 direct": [],
            f"T_{b.K}_m1": []}
    W = res.consistency.get("combine_weight_W")
    W = None if W is None else np.asarray(W)
    try:
        from tqdm import tqdm

        it = tqdm(range(runs), desc="Monte Carlo", unit="run", leave=False)
    except ImportError:
        it = range(runs)
    for _ in it:
        r = one_mc_run(b.world, b.configs, b.plan, b.settings, rng, b.work / "mc",
                       setup["T_m2_0"], opts)
        for k in ("dual-target", "direct"):
            if r.routes.get(k) is not None:
                ests[f"T_c_0 {k}"].append(r.routes[k].T)
        if W is not None and r.routes.get("dual-target") is not None \
                and r.routes.get("direct") is not None:
            # the combined route with the weights of the full run
            a = r.routes["dual-target"].T
            wd = W @ se3.pose_error(a, r.routes["direct"].T)
            ests["T_c_0 combined"].append(a @ se3.make_T(se3.exp_so3(wd[3:]), wd[:3]))
        ests[f"T_{b.K}_m1"].append(r.T_K_m1.T)
    return ests


def mc_row(name: str, Ts: np.ndarray, Tt, cov, tgt) -> bool:
    """Print one transform's Monte Carlo figures; True when it passes."""
    E = se3.pose_error(Tt, Ts)
    ep = np.linalg.norm(E[:, :3], axis=1)
    er = 1e3 * np.linalg.norm(E[:, 3:], axis=1)
    rms = math.sqrt(np.mean(ep**2)), math.sqrt(np.mean(er**2))
    Ec = E - E.mean(axis=0)
    std = (math.sqrt(np.mean(np.sum(Ec[:, :3] ** 2, axis=1))),
           1e3 * math.sqrt(np.mean(np.sum(Ec[:, 3:] ** 2, axis=1))))
    sig = expected_norm(cov)
    ratio = (std[0] / sig[0], std[1] / sig[1])
    rratio = (rms[0] / sig[0], rms[1] / sig[1])
    p95 = (float(np.percentile(ep, 95)), float(np.percentile(er, 95)))
    ok = (all(1 / 1.5 <= x <= 1.5 for x in ratio + rratio)
          and rms[0] <= tgt[0] and rms[1] <= tgt[1])
    print(f"{name:20s} {rms[0]:10.4f} {rms[1]:10.4f}  {std[0]:10.4f} {std[1]:10.4f}  "
          f"{sig[0]:10.4f} {sig[1]:10.4f}  {ratio[0]:5.2f} {ratio[1]:5.2f}  "
          f"{p95[0]:7.4f} {p95[1]:7.4f}  {tgt[0]:5.2f} {tgt[1]:5.2f}  "
          f"{'yes' if ok else 'NO'}")
    # per-component check of the reported covariance
    zc = Ec / np.sqrt(np.diag(cov))
    print(f"{'':20s} per-component MC std / reported sigma: "
          + " ".join(f"{v:.2f}" for v in zc.std(axis=0)))
    return ok


def monte_carlo(b: Bench, res, runs: int) -> bool:
    """Monte Carlo spread and error against the reported 1-sigma and issue 4's targets."""
    t0 = time.perf_counter()
    ests = monte_carlo_estimates(b, res, runs)
    t_mc = time.perf_counter() - t0
    print(f"\n## Monte Carlo: {runs} runs of the chain with new tracker and camera noise "
          f"({t_mc / runs:.2f} s per run, no uncertainty propagation)")
    print("(combined: the Monte Carlo estimates of both routes, weighted as in the full run)")
    print(f"{'transform':20s} {'MC RMS err':>22s} {'MC std':>22s} {'reported 1-sigma':>22s} "
          f"{'ratio':>13s} {'95% err':>17s} {'target':>13s} {'pass':>5s}")
    print(f"{'':20s} {'mm     mrad':>22s} {'mm     mrad':>22s} {'mm     mrad':>22s} "
          f"{'std/sig':>13s} {'mm    mrad':>17s}")
    all_ok = True
    for name in ("T_c_0 combined", "T_c_0 dual-target", "T_c_0 direct", f"T_{b.K}_m1"):
        Ts = np.array(ests[name])
        if not len(Ts):
            continue
        if name.startswith("T_c_0"):
            key = name.split(" ", 1)[1]
            all_ok &= mc_row(name, Ts, b.T_c_0_true, res.routes[key].cov, TARGETS["T_c_0"])
        else:
            all_ok &= mc_row(name, Ts, b.T_conv, res.T_K_m1.cov, TARGETS["T_K_m1"])
    print("(ratio: Monte Carlo spread over the reported 1-sigma; 'pass': spread and RMS error "
          "within 1.5x of the reported sigma and the RMS error within the target)")
    return all_ok


def classic_solvers(b: Bench, res, pc) -> None:
    """The classic solvers on the same elastic arm, with the nominal and the true
    kinematics, against the tracker route."""
    world, configs = b.world, b.configs
    cam = pc.by_role("marker-1")
    ids = [c for c in configs.config if c in cam]
    sub = configs.subset(np.array([configs.config.index(c) for c in ids]))
    T_c_m1 = np.array([cam[c].T_c_m for c in ids])
    from calib.robot.kinematics import frames_of

    T_nom = frames_of(world.robot, sub.q_rad)[:, -1]
    T_true = world.truth.frame_poses(sub)[:, -1]
    print(f"\n## classic hand-eye on the same elastic arm ({len(ids)} configurations), errors "
          "against the truth")
    print(f"{'method':22s} {'kinematics':>10s} {'T_c_0 mm':>9s} {'mrad':>8s} "
          f"{'T_K_m1 mm':>10s} {'mrad':>8s} {'pose table mm (median/max)':>27s}")
    true_cfg = world.truth.frame_poses(sub)[:, -1]

    def pose_err(T_c_0, T_K_m1):
        T_meas = se3.inv(T_c_0) @ T_c_m1 @ se3.inv(T_K_m1)
        p, _ = gauge_free_pose_error(true_cfg, T_meas)
        return np.median(p), p.max()

    pm, px = pose_err(res.T_c_0.T, res.T_K_m1.T)
    ep, er, _ = err(b.T_c_0_true, res.T_c_0.T)
    ep2, er2, _ = err(b.T_conv, res.T_K_m1.T)
    print(f"{'tracker (this package)':22s} {'-':>10s} {ep:9.4f} {er:8.4f} {ep2:10.4f} "
          f"{er2:8.4f} {pm:13.4f} / {px:.4f}")
    for label, TK in (("nominal", T_nom), ("true", T_true)):
        for c in classic_hand_eye(TK, T_c_m1):
            if not np.all(np.isfinite(c.T_c_0)):
                print(f"{c.name:22s} {label:>10s}  failed")
                continue
            ep, er, _ = err(b.T_c_0_true, c.T_c_0)
            ep2, er2, _ = err(world.T_K_m1, c.T_K_m1)
            pm, px = pose_err(c.T_c_0, c.T_K_m1)
            print(f"{c.name:22s} {label:>10s} {ep:9.3f} {er:8.3f} {ep2:10.3f} {er2:8.3f} "
                  f"{pm:13.3f} / {px:.3f}")
    print("(pose table error: flange poses from the camera through each T_c_0 / T_K_m1 against "
          "the true ones, after removing the constant rotation about and shift along Z8 that "
          "the identification absorbs)")


def variants(b: Bench) -> None:
    """Variants of the tracker procedure: axis from the marker frame or its origin, and the
    paper's plain arcs without nests."""
    print("\n## variants of the tracker procedure (one run each, same noise seed)")
    print(f"{'variant':44s} {'T_K_m1 mm':>10s} {'mrad':>8s} {'1-sigma mrad':>13s}")
    for label, st, ap in (("nests, axis from the marker frame (default)", b.settings, "frame"),
                          ("nests, axis from the marker origin only", b.settings, "origin"),
                          ("no nests (the paper's plain arcs)",
                           TrackerSettings(nests=False), "frame")):
        d = b.work / f"variant_{ap}_{st.nests}"
        write_handeye_dataset(b.world, d, b.configs, np.random.default_rng(100), st, b.plan)
        try:
            r = compute_handeye(d, options=HandEyeOptions(axis_points=ap, classic=False,
                                                          force=True), markers=b.world.markers)
        except Exception as e:  # report and go on
            print(f"{label:44s} failed: {e}")
            continue
        ep, er, _ = err(b.T_conv, r.T_K_m1.T)
        print(f"{label:44s} {ep:10.4f} {er:8.4f} {expected_norm(r.T_K_m1.cov)[1]:13.4f}")
    print("(without nests the arcs carry the arm's elastic deflection while the joint turns: "
          "not trusted; forced, the 1-sigma is inflated by the angle check's Birge ratio)")


if __name__ == "__main__":
    raise SystemExit(main())
