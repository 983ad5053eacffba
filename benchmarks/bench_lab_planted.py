"""Planted-effect matrix of the model lab: hit rates, held-out ratio and false alarms.

Every library effect (and the two outside the library) is planted on the paper's 8- and
12-joint arms, 200 configurations, noise 0.02 mm and 5e-5 rad, on several joints and seeds;
clean data (no planted effect) check false alarms. For each data set the default model is
calibrated and diagnosed, and the top suggestion is compared with the truth:

- hit: it names the planted effect and (for joint effects) one of its joints;
- ratio: its held-out RMS over the noise floor (done: at most 1.3);
- outside the library: no library effect named, structure localised to the right joint
  (and variable);
- clean data: no suggestion at all.

    python benchmarks/bench_lab_planted.py                 # the full matrix (a few minutes)
    python benchmarks/bench_lab_planted.py --quick         # one seed, fewer joints
    python benchmarks/bench_lab_planted.py --effects backlash,drift --seeds 5 --arms 8
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from calib import calibrate  # noqa: E402
from calib.lab.diagnose import diagnose  # noqa: E402
from synthetic_images.planted import (  # noqa: E402
    LIBRARY_PLANTS,
    MEASUREMENT_SIDE,
    NON_LIBRARY_PLANTS,
    planted_dataset,
)

#: joints to plant on per arm (all that move the measured frame's position or orientation)
JOINTS = {8: (2, 3, 4, 5, 6, 7), 12: (2, 4, 6, 8, 10, 11)}
QUICK_JOINTS = {8: (3, 6), 12: (4, 9)}


def one(effect, k, joint, seed, signature, known_sigma=False, loads=(0.0, 1.0, 2.0)):
    ds = planted_dataset(effect, k=k, joints=joint, seed=seed, signature_mm=signature, loads=loads)
    cal = calibrate(ds.robot, ds.poses)
    t0 = time.perf_counter()
    d = diagnose(cal, ds.poses, **({"sigma_pos_mm": 0.02, "sigma_rot_rad": 5e-5} if known_sigma else {}))
    dt = time.perf_counter() - t0
    top = d.suggestions[0] if d.suggestions else None
    if effect == "none":
        hit = top is None
    elif effect in NON_LIBRARY_PLANTS:
        hit = top is None and bool(d.unexplained) and d.unexplained[0].joints[0] in ds.joints
    elif top is None:
        hit = False
    else:
        hit = top.name == effect and (effect in MEASUREMENT_SIDE or bool(set(top.joints) & set(ds.joints)))
    after = top.heldout_after_mm if top is not None else d.heldout_rms_mm
    ratio = after / d.noise_floor_mm
    return {
        "effect": effect, "k": k, "joint": joint, "seed": seed, "hit": bool(hit), "ratio": ratio,
        "top": top.spec if top else ("unexplained: " + d.unexplained[0].spec if d.unexplained else "-"),
        "time_s": dt,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--effects", default=None, help="comma list (default: all + outside + none)")
    ap.add_argument("--arms", default="8,12")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--clean-seeds", type=int, default=20)
    ap.add_argument("--signature-mm", type=float, default=0.1,
                    help="RMS pose change of the planted effect (mm; rotations at 400 mm/rad)")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--known-sigma", action="store_true", help="give the true sigmas to diagnose")
    ap.add_argument("--loads", default="0,1,2", help="payloads the configurations cycle through (kg)")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args(argv)
    effects = (args.effects.split(",") if args.effects else
               list(LIBRARY_PLANTS) + list(NON_LIBRARY_PLANTS) + ["none"])
    arms = [int(a) for a in args.arms.split(",")]
    seeds = 1 if args.quick else args.seeds
    rows = []
    t_all = time.perf_counter()
    print(f"signature {args.signature_mm} mm, noise 0.02 mm / 5e-5 rad, 200 configurations, "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")
    for k in arms:
        for eff in effects:
            if eff == "none":
                cases = [(None, s) for s in range(100, 100 + (5 if args.quick else args.clean_seeds))]
            elif eff in MEASUREMENT_SIDE:
                cases = [(None, s) for s in range(seeds * 2)]
            else:
                js = (QUICK_JOINTS if args.quick else JOINTS)[k]
                if eff == "coupling":
                    js = [j for j in js if j < k]
                cases = [(j, s) for j in js for s in range(seeds)]
            for joint, seed in cases:
                try:
                    r = one(eff, k, joint, seed, args.signature_mm, args.known_sigma,
                            tuple(float(x) for x in args.loads.split(",")))
                except ValueError as e:  # the effect is invisible on that joint of that arm
                    if args.verbose:
                        print(f"  n/a  k={k} {eff} joint={joint}: {e}")
                    continue
                rows.append(r)
                if args.verbose or not r["hit"]:
                    print(f"  {'ok ' if r['hit'] else 'MISS'} k={k} {eff:12s} joint={joint} seed={seed} "
                          f"-> {r['top']}  ratio {r['ratio']:.2f}  ({r['time_s']:.1f} s)", flush=True)
    print()
    print(f"{'arm':>3} {'effect':<13} {'cases':>5} {'hits':>5} {'hit %':>6} {'ratio<=1.3 %':>12} "
          f"{'median ratio':>12}")
    for k in arms:
        for eff in effects:
            sub = [r for r in rows if r["k"] == k and r["effect"] == eff]
            if not sub:
                continue
            hits = sum(r["hit"] for r in sub)
            ok_ratio = [r["ratio"] <= 1.3 for r in sub if r["hit"]]
            lib_row = eff in LIBRARY_PLANTS and ok_ratio
            print(f"{k:>3} {eff:<13} {len(sub):>5} {hits:>5} {100 * hits / len(sub):>5.0f}% "
                  + (f"{100 * np.mean(ok_ratio):>11.0f}% " if lib_row else f"{'-':>12} ")
                  + f"{np.median([r['ratio'] for r in sub]):>12.2f}")
    lib = [r for r in rows if r["effect"] in LIBRARY_PLANTS]
    if lib:
        both = [r["hit"] and r["ratio"] <= 1.3 for r in lib]
        print(f"\nlibrary effects: top suggestion right in {100 * np.mean([r['hit'] for r in lib]):.1f} % "
              f"of {len(lib)} cases; right and held-out <= 1.3x noise floor in {100 * np.mean(both):.1f} %")
    out = [r for r in rows if r["effect"] in NON_LIBRARY_PLANTS]
    if out:
        print(f"outside the library: no wrong effect named and localised to the right joint in "
              f"{100 * np.mean([r['hit'] for r in out]):.1f} % of {len(out)} cases")
    clean = [r for r in rows if r["effect"] == "none"]
    if clean:
        print(f"clean data: no suggestion in {100 * np.mean([r['hit'] for r in clean]):.1f} % of "
              f"{len(clean)} seeds")
    times = [r["time_s"] for r in rows]
    slow = max(rows, key=lambda r: r["time_s"])
    print(f"diagnose time: median {np.median(times):.2f} s, max {np.max(times):.2f} s "
          f"(k={slow['k']} {slow['effect']} joint {slow['joint']} seed {slow['seed']}); "
          f"total {time.perf_counter() - t_all:.0f} s")
    print("(ratio: held-out RMS with the top suggestion over the noise floor; without a "
          "suggestion, the current model's)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
