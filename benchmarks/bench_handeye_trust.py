"""Does the hand-eye result deserve its ``trusted`` flag and its sigma? Coverage on an
independent tracker simulation (elastocal/worlds/tracker_world.py, written apart from
synthetic_images/tracker.py).

    python benchmarks/bench_handeye_trust.py              # 20 seeds per case (~8 min here)
    python benchmarks/bench_handeye_trust.py --seeds 5    # quicker

Cases: with / without nests on the links before the swept joints, tracker noise 1x, 2x and
3x the data sheet's (declared as such in tracker.json), and a tracker 1.5x noisier than it
declares. Each seed draws a new elastic arm (its compliance log-uniform from nearly rigid
to 3x the base arm's), set-up configuration, tracker and camera placement, and noise.

Per case and transform part (``T_c_0`` / ``T_K_m1``, position / rotation) it prints:
how many results were trusted; the fraction of trusted results whose error against the
truth lies within 3 reported sigma (3-dof Mahalanobis distance as an equivalent normal z);
how many trusted results miss the goal by more than 3 sigma (error above the goal *and*
z > 3: there must be none); the median error and reported 1-sigma (norms); and how often
the summary says the goal is met given the sigma. Targets: >= 95 % within 3 sigma, no bad
trusted result. Then the distribution of every check's statistic on the good-data cases
(with nests), against what its chi-square distribution predicts -- the justification of
the warn / refuse thresholds (handeye/trust.py).
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from elastocal.worlds.tracker_world import GOALS, Case, coverage_rows, outcome_of, write_dataset  # noqa: E402
from handeye import HandEyeOptions, compute_handeye  # noqa: E402

CASES = (Case(nests=True, noise_scale=1.0), Case(nests=True, noise_scale=2.0),
         Case(nests=True, noise_scale=3.0),
         Case(nests=True, noise_scale=1.5, declared_scale=1.0),
         Case(nests=False, noise_scale=1.0), Case(nests=False, noise_scale=3.0))


def run(case: Case, seeds, work: Path):
    """Outcomes and results of one case over ``seeds``."""
    outs, results = [], []
    opts = HandEyeOptions(classic=False, force=True)
    for s in seeds:
        d = work / f"s{s}"
        shutil.rmtree(d, ignore_errors=True)
        truth = write_dataset(case, s, d)
        res = compute_handeye(d, d / "poses_cam.csv", opts)
        outs.append(outcome_of(case, s, truth, res))
        results.append(res)
    return outs, results


def print_case(case: Case, outs: list, dt: float) -> bool:
    rows = coverage_rows(outs)
    n_tr = rows[("T_c_0", "pos")]["trusted"]
    print(f"\n## {case.label}: {n_tr}/{len(outs)} trusted ({dt / len(outs):.1f} s per run)")
    print(f"{'':8s} {'part':4s} {'within 3 sigma':>15s} {'bad trusted':>12s} {'median err':>11s} "
          f"{'median sigma':>13s} {'max err trusted':>16s} {'goal':>6s} {'goal met':>9s}")
    ok = True
    for (name, part), r in rows.items():
        unit, f = ("um", 1e3) if part == "pos" else ("mrad", 1.0)
        goal = GOALS[name][0 if part == "pos" else 1] * f
        met = np.mean([o.goals_met.get(name, False) for o in outs])
        print(f"{name:8s} {part:4s} {100 * r['within_3sigma']:14.0f}% {r['bad_trusted']:12d} "
              f"{f * r['err_median']:8.3g} {unit:4s}{f * r['sigma_median']:8.3g} {unit:4s}"
              f"{f * r['err_max_trusted']:11.3g} {unit:4s} {goal:6.3g} {100 * met:8.0f}%")
        if r["trusted"]:
            ok &= r["within_3sigma"] >= 0.95 and r["bad_trusted"] == 0
    untrusted = [o for o in outs if not o.trusted]
    if untrusted:
        names = {}
        for o in untrusted:
            for c in o.refused:
                names[c] = names.get(c, 0) + 1
        print("refused by: " + ", ".join(f"{k} ({v})" for k, v in sorted(names.items())))
    if not case.nests:
        quiet = [o for o in outs if not o.refused]
        off = [o for o in quiet if not o.covered("T_K_m1")]
        miss = [o for o in quiet if o.misses_goal("T_K_m1")]
        print(f"without the no-nests rule: {len(quiet)} of {len(outs)} pass every statistical "
              f"check; of those {len(off)} have T_K_m1 beyond 3 sigma and {len(miss)} miss the "
              "goal by more than 3 sigma" + (f" (worst {max(1e3 * o.err['T_K_m1'][0] for o in off):.0f}"
                                             f" um, {max(o.err['T_K_m1'][1] for o in off):.2f} "
                                             "mrad)" if off else ""))
    infl = [o.factor_K for o in outs if o.trusted and o.factor_K > 1.0]
    if infl:
        print(f"trusted results with an inflated T_K_m1 sigma: {len(infl)} (factor "
              f"{min(infl):.2f}..{max(infl):.2f})")
    return ok


SCATTER_CHECKS = ("tracker noise", "marker fit")  # noise-level checks: refused by ratio only


def check_statistics(results: list) -> None:
    """Every check's chi-square probability on the good-data cases against its
    distribution: about n x 1e-3 of them should fall below 1e-3 and none below 1e-6."""
    from collections import defaultdict

    by = defaultdict(list)
    for res in results:
        for c in res.checks:
            if math.isfinite(c.p_value):
                by[c.name].append((c.p_value, c.ratio))
    print(f"\n## check statistics on the cases with nests ({len(results)} runs of good data)")
    print(f"{'check':28s} {'n':>5s} {'median p':>9s} {'min p':>9s} {'p<1e-3 (expected)':>19s} "
          f"{'p<1e-6':>7s} {'ratio median':>13s} {'max':>6s}  refuses at")
    for name, v in sorted(by.items()):
        p = np.array([a for a, _ in v])
        r = np.array([b for _, b in v])
        rule = "ratio >= 3" if name in SCATTER_CHECKS else "p < 1e-6 or ratio >= 10"
        print(f"{name:28s} {len(p):5d} {np.median(p):9.3f} {p.min():9.2g} {np.sum(p < 1e-3):9d} "
              f"({1e-3 * len(p):5.2f})  {np.sum(p < 1e-6):7d} {np.median(r):13.2f} "
              f"{r.max():6.2f}  {rule}")
    worst = [min((c.p_value for c in res.checks
                  if math.isfinite(c.p_value) and c.name not in SCATTER_CHECKS), default=1.0)
             for res in results]
    print(f"smallest p of the checks refused by p, per run: median {np.median(worst):.2g}, min "
          f"{min(worst):.2g}; runs with one below 1e-3: {sum(w < 1e-3 for w in worst)}, below "
          f"1e-6 (a false refusal): {sum(w < 1e-6 for w in worst)}")
    print("(the tracker's noise is anisotropic here (line of sight 0.6x, across 1.15x MPE/2): a "
          "plate's scatter ratio is not exactly 1 -- the noise-level checks' p < 1e-3 rows, "
          "which inflate the sigma by a few per cent and never refuse)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=20, help="seeds per case")
    ap.add_argument("--first-seed", type=int, default=1000)
    args = ap.parse_args(argv)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    work = Path(tempfile.mkdtemp(prefix="bench_handeye_trust_"))
    all_ok, good = True, []
    print(f"# hand-eye trust on the independent tracker simulation: {args.seeds} seeds per case; "
          f"goals T_c_0 {GOALS['T_c_0']} and T_K_m1 {GOALS['T_K_m1']} (mm, mrad)")
    try:
        for case in CASES:
            t0 = time.perf_counter()
            outs, results = run(case, seeds, work)
            all_ok &= print_case(case, outs, time.perf_counter() - t0)
            if case.nests and case.declared_scale is None:
                good.extend(results)
        check_statistics(good)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print("\n(within 3 sigma: the error's 3-dof Mahalanobis distance under the reported "
          "covariance, as the equivalent two-sided normal z; bad trusted: trusted with the error "
          "above the goal and beyond 3 sigma; goal met: the summary's verdict, expected RMS "
          "error sqrt(trace) of the reported covariance within the goal)")
    print(f"\nRESULT: {'PASS' if all_ok else 'FAIL'} (>= 95 % of trusted results within 3 sigma "
          "and no bad trusted result in every case)")
    return 0 if all_ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
