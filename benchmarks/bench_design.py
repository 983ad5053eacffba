"""Benchmarks of configuration design, inverse kinematics and compensation (printed figures).

    python benchmarks/bench_design.py              # speed: DETMAX vs pool size and k, IK vs k
    python benchmarks/bench_design.py --accuracy   # + design / compensation / multi-load studies
    python benchmarks/bench_design.py --quick      # smaller sizes (a smoke run)

Speed figures come with a baseline measured in the same run, so that load from other
processes on the machine cancels out: DETMAX against the time a naive exchange would need
(one dense log-determinant per candidate evaluation), IK against scipy's
``least_squares`` solving the same targets one by one.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from scipy.optimize import least_squares

from calib import build_model, calibrate, paper8_robot, paper12_robot, position_errors_mm
from calib.design.detmax import detmax, predict_accuracy, random_design
from calib.robot.ik import solve_ik
from calib.robot.nominal import Robot
from calib.tables.posetable import PoseTable
from calib.utils import se3


def arm(k: int, limit_deg: float = 90.0) -> Robot:
    """The paper's Table-2 pattern extended to k joints."""
    alpha = np.where(np.arange(k) % 2 == 0, -90.0, 90.0)
    a = np.where(np.arange(k) % 2 == 0, 100.0 * 12 / k, 0.0)  # same reach as k = 12
    return Robot(alpha_rad=np.radians(alpha), a_mm=a, theta_rad=np.zeros(k), d_mm=np.zeros(k),
                 min_rad=np.full(k, -math.radians(limit_deg)),
                 max_rad=np.full(k, math.radians(limit_deg)), name=f"k{k}")


def configs(q, load=0.0):
    q = np.atleast_2d(q)
    return PoseTable(config=[f"c{i}" for i in range(len(q))], seq=np.arange(1, len(q) + 1),
                     q_rad=q, load_kg=np.full(len(q), float(load)))


def slogdet_time(P: int, reps: int = 9) -> float:
    """Fastest of ``reps`` dense log-determinants of a P x P matrix (s), with one BLAS
    thread like DETMAX itself."""
    from threadpoolctl import threadpool_limits

    A = np.random.default_rng(0).standard_normal((P + 10, P))
    M = A.T @ A
    best = np.inf
    with threadpool_limits(limits=1, user_api="blas"):
        for _ in range(reps):
            t = time.perf_counter()
            np.linalg.slogdet(M)
            best = min(best, time.perf_counter() - t)
    return best


def bench_detmax(pools, ks, n_fixed: int = 60):
    print("\n## DETMAX time (k=12, n=60) vs pool size")
    print(f"{'pool':>6s} {'time s':>8s} {'excursions':>10s} {'evaluations':>11s} "
          f"{'naive est. s':>12s} {'speed-up':>9s}")
    robot = paper12_robot()
    model = build_model(robot)
    t_ld = slogdet_time(model.n_params)
    for N in pools:
        cand = robot.random_configurations(N, np.random.default_rng(N))
        t = time.perf_counter()
        res = detmax(model, cand, n_fixed, rng=0, n_test=200)
        dt = time.perf_counter() - t
        # every add/remove step scores all N candidates: a naive method takes a log det each
        steps = res.settings["updates"]
        naive = steps * N * t_ld
        print(f"{N:6d} {dt:8.2f} {res.settings['excursions']:10d} {steps * N:11d} "
              f"{naive:12.1f} {naive / dt:8.0f}x")
    print("\n## DETMAX time vs number of joints k (pool 2000, n = max(60, 1.5 P / 6))")
    print(f"{'k':>3s} {'P':>5s} {'n':>4s} {'time s':>8s} {'naive est. s':>12s} {'speed-up':>9s}")
    for k in ks:
        robot = arm(k)
        model = build_model(robot)
        P = model.n_params
        n = max(60, math.ceil(1.5 * P / 6))
        cand = robot.random_configurations(2000, np.random.default_rng(k))
        t = time.perf_counter()
        res = detmax(model, cand, n, rng=0, n_test=200)
        dt = time.perf_counter() - t
        naive = res.settings["updates"] * 2000 * slogdet_time(P)
        print(f"{k:3d} {P:5d} {n:4d} {dt:8.2f} {naive:12.1f} {naive / dt:8.0f}x")


def _scipy_ik(robot, T_target, q0):
    def fun(q):
        e = se3.pose_error(robot.fk(q[None])[0], T_target)
        return np.r_[e[:3], 100.0 * e[3:]]

    # tolerances that reach about 1e-9 mm, like solve_ik's
    r = least_squares(fun, q0, bounds=(robot.min_rad, robot.max_rad), xtol=1e-12, ftol=1e-12,
                      gtol=1e-12)
    return r.x


def bench_ik(ks, n_targets: int):
    print(f"\n## IK throughput ({n_targets} reachable targets, seeds 0.15 rad away)")
    print(f"{'k':>3s} {'targets/s':>10s} {'converged':>9s} {'median it':>9s} "
          f"{'max err mm':>10s} {'scipy targets/s':>15s} {'ratio':>7s}")
    for k in ks:
        robot = arm(k)
        rng = np.random.default_rng(k)
        q = robot.random_configurations(n_targets, rng, margin=0.05)
        T = robot.fk(q)
        seed = np.clip(q + rng.normal(scale=0.15, size=q.shape), robot.min_rad, robot.max_rad)
        t = time.perf_counter()
        res = solve_ik(robot, T, seed)
        dt = time.perf_counter() - t
        m = min(20, n_targets)
        t = time.perf_counter()
        for i in range(m):
            _scipy_ik(robot, T[i], seed[i])
        ds = (time.perf_counter() - t) / m
        ok = res.converged
        print(f"{k:3d} {n_targets / dt:10.0f} {ok.mean():9.3f} {np.median(res.n_iter):9.0f} "
              f"{res.pos_err_mm[ok].max():10.1e} {1 / ds:15.1f} {ds * n_targets / dt:6.0f}x")


def study_design(n_noise: int = 5):
    from synthetic_images.truth import paper12_truth

    print("\n## DETMAX vs random on the simulator (paper k=12 truth, 60 configurations, "
          "pool 3000, noise 0.05 mm / 1e-4 rad)")
    robot = paper12_robot()
    model = build_model(robot)
    truth = paper12_truth(robot)
    cand = robot.random_configurations(3000, np.random.default_rng(0))
    test_q = robot.random_configurations(1000, np.random.default_rng(5))
    T_test = truth.flange_poses(configs(test_q))
    d = detmax(model, cand, 60, rng=1, test_q=test_q)

    def actual(q, seed):
        tab = truth.pose_table(configs(q), 0.05, 1e-4, rng=seed)
        cal = calibrate(robot, tab)
        return float(np.median(position_errors_mm(cal.predict(configs(test_q)), T_test)))

    rows = [("DETMAX", d, [actual(d.q_rad, s) for s in range(n_noise)])]
    for i in range(3):
        r = random_design(model, cand, 60, rng=100 + i, test_q=test_q, column_scale=d.column_scale)
        rows.append((f"random #{i + 1}", r, [actual(r.q_rad, s) for s in range(n_noise)]))
    print(f"{'selection':<11s} {'log det':>8s} {'predicted median mm':>20s} "
          f"{'actual median mm':>17s}")
    for name, r, act in rows:
        print(f"{name:<11s} {r.logdet:8.1f} {r.accuracy.pos_median_mm:20.4f} "
              f"{np.mean(act):17.4f}")
    rnd = np.mean([np.mean(a) for _, _, a in rows[1:]])
    print(f"actual held-out median error: DETMAX {np.mean(rows[0][2]):.4f} mm vs random "
          f"{rnd:.4f} mm ({100 * (1 - np.mean(rows[0][2]) / rnd):.0f} % lower; "
          f"{n_noise} noise draws each)")
    print("predicted accuracy for other set sizes (DETMAX from the same pool):")
    for n in (120, 300):
        dn = detmax(model, cand, n, rng=1, test_q=test_q)
        rn = predict_accuracy(model, cand[np.random.default_rng(3).choice(3000, n, False)],
                              test_q=test_q)
        print(f"  n={n:4d}: DETMAX {dn.accuracy.pos_median_mm:.4f} mm, random "
              f"{rn.pos_median_mm:.4f} mm")


def study_compensation(n_targets: int = 500):
    from calib.design.compensation import compensate
    from synthetic_images.truth import paper12_truth, random_truth

    print(f"\n## Compensation on the simulator ({n_targets} targets = nominal poses at random "
          "commands inside 85 % of the range; errors measured on the true robot)")
    print(f"{'arm / identification':<34s} {'method':<13s} {'ok':>5s} {'median mm':>10s} "
          f"{'95% mm':>9s} {'max mm':>9s} {'max rot rad':>11s} {'time s':>7s}")
    cases = [("paper k=12, noise-free", paper12_robot(), paper12_truth, 0.0),
             ("paper k=12, noise 0.05 mm, n=60", paper12_robot(), paper12_truth, 0.05),
             ("paper k=8 random truth, noise-free", paper8_robot(),
              lambda r: random_truth(r, np.random.default_rng(1)), 0.0)]
    for name, robot, make_truth, noise in cases:
        truth = make_truth(robot)
        rng = np.random.default_rng(0)
        train = truth.pose_table(configs(robot.random_configurations(60, rng)), noise,
                                 2e-3 * noise, rng=1)
        cal = calibrate(robot, train)
        q_nom = robot.random_configurations(n_targets, rng, margin=0.075)
        targets = configs(q_nom).with_poses(robot.fk(q_nom))

        def errs(q, targets=targets, truth=truth):
            e = se3.pose_error(targets.T_0_K, truth.flange_poses(configs(q)))
            return np.linalg.norm(e[:, :3], axis=1), np.linalg.norm(e[:, 3:], axis=1)

        results = [("uncompensated", np.ones(n_targets, bool), *errs(q_nom), 0.0)]
        for method in ("classified", "full"):
            t = time.perf_counter()
            res = compensate(cal, targets, method=method)
            dt = time.perf_counter() - t
            results.append((method, res.ok, *errs(res.q_cmd_rad), dt))
        ok = results[1][1] & results[2][1]
        for method, good, pe, re, dt in results:
            print(f"{name:<34s} {method:<13s} {good.mean():5.3f} {np.median(pe[ok]):10.3g} "
                  f"{np.percentile(pe[ok], 95):9.3g} {pe[ok].max():9.3g} {re[ok].max():11.3g} "
                  f"{dt:7.2f}")


def study_multiload():
    from calib.design.multiload import calibrate_multiload
    from synthetic_images.truth import random_truth

    print("\n## Several loads (k=8, truth elasticity changing 0.003 rad/kg, loads 0, 0.5, 1, "
          "1.5 kg, 60 configurations each, noise 0.02 mm / 5e-5 rad)")
    robot = paper8_robot()
    truth = random_truth(robot, np.random.default_rng(11), elastic_per_kg=0.003)
    rng = np.random.default_rng(0)
    loads = (0.0, 0.5, 1.0, 1.5)
    tables = [truth.pose_table(configs(robot.random_configurations(60, rng), m), 0.02, 5e-5,
                               rng=i) for i, m in enumerate(loads)]
    ml = calibrate_multiload(robot, tables)
    test_q = robot.random_configurations(1000, np.random.default_rng(9))
    print(f"{'tool mass kg':>12s} {'interpolated mm':>16s} {'nearest load mm':>16s} "
          f"{'zero-load model mm':>18s}")
    for m in (0.25, 0.75, 1.25, 1.5):
        test = configs(test_q, m)
        T_true = truth.flange_poses(test)
        e_i = np.median(position_errors_mm(ml.predict(test), T_true))
        near = loads[int(np.argmin(np.abs(np.array(loads) - m + 1e-9)))]
        e_n = np.median(position_errors_mm(ml.calibration_at(near).predict(test), T_true))
        e_0 = np.median(position_errors_mm(ml.calibration_at(0.0).predict(test), T_true))
        print(f"{m:12.2f} {e_i:16.4f} {e_n:16.4f} {e_0:18.4f}")
    m = 2.0
    test = configs(test_q, m)
    T_true = truth.flange_poses(test)
    for mode in ("clamp", "extrapolate"):
        e = np.median(position_errors_mm(ml.predict(test, outside=mode), T_true))
        print(f"{m:12.2f} {e:16.4f}  ({mode}, outside the measured range)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes")
    ap.add_argument("--accuracy", action="store_true", help="also the simulator studies")
    args = ap.parse_args()
    if args.quick:
        bench_detmax([1000, 2000], [6, 8], n_fixed=60)
        bench_ik([6, 12], 500)
    else:
        bench_detmax([1000, 2000, 3000, 5000], [6, 8, 12, 16, 24])
        bench_ik([6, 8, 12, 16, 24], 5000)
    if args.accuracy:
        study_design(3 if args.quick else 5)
        study_compensation(100 if args.quick else 500)
        study_multiload()


if __name__ == "__main__":
    main()
