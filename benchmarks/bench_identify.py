"""Benchmark of the identification methods (printed figures, not a timed test).

    python benchmarks/bench_identify.py            # everything (about 2-4 minutes)
    python benchmarks/bench_identify.py --quick    # smaller sizes

1. Every method on the paper's k=12 problem (60 configurations, noise-free and with
   camera-sized noise), in one run: iterations, wall time, ratio to the default, accuracy.
2. The default method's wall time and peak traced memory as the number of configurations
   grows (60 ... 5000, k=12) and as the number of joints grows (6 ... 24, 1000 and 5000
   configurations). Time is also given in units of one linearisation (residual + Jacobian +
   normal equations) measured in the same run, so load from other processes cancels out;
   memory also as a multiple of the whole whitened Jacobian (6n x P doubles).
3. Gram (Cholesky of chunk-accumulated normal equations) against SVD of the whole Jacobian
   (what the default did before) at one mid size.
4. Robustness: every method when the true errors are 1, 10 and 40 times Table 3's size.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib.calibration import build_model, position_errors_mm  # noqa: E402
from calib.identify import Problem, get_method  # noqa: E402
from calib.robot.nominal import Robot, paper12_robot  # noqa: E402
from calib.tables.posetable import PoseTable  # noqa: E402
from synthetic_images.truth import paper12_truth  # noqa: E402


def alternating_robot(k: int) -> Robot:
    """Table 2's pattern (alpha -90/+90 deg, a 100/0 mm) for any number of joints."""
    idx = np.arange(k)
    return Robot(alpha_rad=np.radians(np.where(idx % 2 == 0, -90.0, 90.0)),
                 a_mm=np.where(idx % 2 == 0, 100.0, 0.0), theta_rad=np.zeros(k),
                 d_mm=np.zeros(k), min_rad=np.full(k, -math.pi / 2),
                 max_rad=np.full(k, math.pi / 2), name=f"Table 2 pattern, k={k}")


def make_problem(k: int, n: int, seed: int = 0, noise=(0.0, 0.0)):
    robot = paper12_robot() if k == 12 else alternating_robot(k)
    truth = paper12_truth(robot)
    rng = np.random.default_rng(seed)
    q = robot.random_configurations(n, rng)
    table = PoseTable(config=[f"c{i}" for i in range(n)], seq=np.arange(n), q_rad=q)
    data = truth.pose_table(table, noise[0], noise[1], rng=rng)
    model = build_model(robot).bind(data)
    tv = np.array([truth.named_parameters()[nm] for nm in model.param_names])
    sig = (noise[0] or None, noise[1] or None)
    return robot, truth, model, data, tv, sig


def run_method(method, model, data, sig, **opts):
    pb = Problem(model, data, *sig)
    tracemalloc.start()
    tracemalloc.reset_peak()
    t0 = time.perf_counter()
    res = get_method(method)(pb, model.zeros(), **opts)
    wall = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return res, wall, peak


def linearisation_time(model, data, sig, repeat=2):
    pb = Problem(model, data, *sig)
    x = model.zeros()
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        pb.linearise(x)
        best = min(best, time.perf_counter() - t0)
    return best


def section_methods(n_test=1000):
    print("\n== 1. every method on the paper's k=12 problem, 60 random configurations ==")
    for label, noise in (("noise-free", (0.0, 0.0)), ("noise 0.06 mm / 2e-4 rad", (0.06, 2e-4))):
        robot, truth, model, data, tv, sig = make_problem(12, 60, seed=1, noise=noise)
        rng = np.random.default_rng(99)
        tq = robot.random_configurations(n_test, rng)
        test = PoseTable(config=[f"t{i}" for i in range(n_test)], seq=np.arange(n_test), q_rad=tq)
        T_test = truth.flange_poses(test)
        rows = {}
        run_method("default", model, data, sig)  # warm-up (imports, caches)
        for m in ("default", "gn", "iterative", "lm", "adaptive"):
            res, wall, peak = run_method(m, model, data, sig)
            e = position_errors_mm(model.predict(res.params, test), T_test)
            rows[m] = (res, wall, float(np.median(e)),
                       float(np.max(np.abs(res.params - tv) / np.abs(tv))))
        t_ref = rows["default"][1]
        print(f"\n{label}: {model.n_params} parameters")
        print(f"{'method':10s} {'conv':>5s} {'iter':>5s} {'time s':>8s} {'x default':>9s} "
              f"{'max rel err':>12s} {'test median mm':>15s}")
        for m, (res, wall, med, rel) in rows.items():
            print(f"{m:10s} {str(res.converged):>5s} {res.n_iter:5d} {wall:8.3f} "
                  f"{wall / t_ref:9.2f} {rel:12.3g} {med:15.4g}")


def section_scaling(ns, ks, n_for_k):
    print("\n== 2. default method: time and peak memory ==")
    print(f"{'k':>3s} {'n':>6s} {'P':>5s} {'iter':>4s} {'time s':>8s} {'lin s':>7s} "
          f"{'time/lin':>8s} {'peak MB':>8s} {'J MB':>7s} {'peak/J':>6s} {'route':>6s} "
          f"{'max rel err':>11s}")
    cases = [(12, n) for n in ns] + [(k, n) for n in n_for_k for k in ks if (k, n) != (12, n)]
    for k, n in cases:
        robot, truth, model, data, tv, sig = make_problem(k, n, seed=2)
        t_lin = linearisation_time(model, data, sig)
        res, wall, peak = run_method("default", model, data, sig)
        jmb = 6 * n * model.n_params * 8 / 1e6
        rel = float(np.max(np.abs(res.params - tv) / np.abs(tv)))
        print(f"{k:3d} {n:6d} {model.n_params:5d} {res.n_iter:4d} {wall:8.2f} {t_lin:7.3f} "
              f"{wall / t_lin:8.1f} {peak / 1e6:8.1f} {jmb:7.1f} {peak / 1e6 / jmb:6.2f} "
              f"{res.extra.get('decomposition', ''):>6s} {rel:11.2g}", flush=True)


def section_routes(k, n):
    print(f"\n== 3. Gram route (chunked) vs SVD of the whole Jacobian, k={k}, n={n} ==")
    robot, truth, model, data, tv, sig = make_problem(k, n, seed=3)
    out = {}
    for route, chunk in (("auto", None), ("svd", 1e9)):
        res, wall, peak = run_method("default", model, data, sig, route=route, chunk_mb=chunk)
        out[route] = (wall, peak, res)
        print(f"route {route:4s} ({res.extra['decomposition']}): {wall:7.2f} s, peak "
              f"{peak / 1e6:7.1f} MB, {res.n_iter} iterations, max rel err "
              f"{np.max(np.abs(res.params - tv) / np.abs(tv)):.2g}")
    print(f"SVD / Gram: time x{out['svd'][0] / out['auto'][0]:.1f}, "
          f"memory x{out['svd'][1] / out['auto'][1]:.1f}")


def section_robustness(scales=(1, 10, 40), seeds=(0, 1, 2)):
    print("\n== 4. robustness: random errors s x Table 3's size, k=12, 80 configurations ==")
    print("(each cell: converged / iterations / max relative parameter error / time s)")
    from synthetic_images.truth import random_truth

    methods = ("default", "gn", "iterative", "lm", "adaptive")
    print(f"{'s':>3s} {'seed':>4s} " + " ".join(f"{m:>26s}" for m in methods))
    for scale in scales:
        for seed in seeds:
            robot = paper12_robot()
            truth = random_truth(robot, rng=seed, d_alpha_rad=0.01 * scale,
                                 d_length_mm=2.0 * scale, z0_rad=0.01 * scale,
                                 elastic_rad=0.002 * scale)
            rng = np.random.default_rng(seed)
            q = robot.random_configurations(80, rng)
            data = truth.pose_table(PoseTable(config=[f"c{i}" for i in range(80)],
                                              seq=np.arange(80), q_rad=q))
            model = build_model(robot).bind(data)
            tv = np.array([truth.named_parameters()[nm] for nm in model.param_names])
            cells = []
            for m in methods:
                res, wall, _ = run_method(m, model, data, (None, None))
                err = np.max(np.abs(res.params - tv) / np.abs(tv))
                cells.append(f"{'yes' if res.converged else 'NO'}/{res.n_iter}/{err:.0e}/"
                             f"{wall:.2f}")
            print(f"{scale:3d} {seed:4d} " + " ".join(f"{c:>26s}" for c in cells), flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller sizes")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    section_methods(300 if args.quick else 1000)
    if args.quick:
        section_scaling([60, 250, 1000], [6, 24], [500])
        section_routes(12, 500)
        section_robustness(scales=(40,), seeds=(1,))
    else:
        section_scaling([60, 250, 1000, 5000], [6, 12, 18, 24], [1000, 5000])
        section_routes(18, 1000)
        section_robustness()
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
