"""The model lab on physics written independently of the project (issue 11).

Data sets from elastocal/worlds/physics_world.py (its own chain, static gravity recursion, time
laws; see there): gravity sag of the whole arm, friction growing with the joint load,
thermal growth of one link, gravity + a drifting joint zero, gravity + load friction, on
the paper's 8- and 12-joint arms and a 7-axis arm, 200 configurations, payloads 0/1/2 kg,
noise 0.02 mm / 5e-5 rad. The lab runs with the true sigmas (the independent noise
estimate) and the default starting model; per case it prints what it added, the final
held-out RMS over the noise floor of the true sigmas, and whether it passes: every planted
effect named (by its library name, on the planted joint for one-joint effects) and the
ratio at most 1.3. Clean data sets (no planted effect) count false alarms (any suggestion
of the first diagnosis). An effect added twice is a term whose inertials the lab
re-estimated once the other effect was in the model.

    python benchmarks/bench_lab_physics.py               # the full set (about 40 min here)
    python benchmarks/bench_lab_physics.py --quick       # one case per kind and arm
    python benchmarks/bench_lab_physics.py --kinds gravity --arms seven -v
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from calib import calibrate  # noqa: E402
from calib.lab.diagnose import diagnose  # noqa: E402
from calib.lab.loop import run_lab  # noqa: E402
from elastocal.worlds.physics_world import ARMS, planted_case  # noqa: E402

#: signature of the gravity sag per seed (mm RMS at the measured frame)
GRAVITY_MM = (0.3, 1.0, 3.0, 0.12)
#: signature of the one-joint effects (alone, or next to gravity: at seed 3 the second
#: effect is the larger, so that the lab meets the two in the other order)
SECOND_MM = (0.08, 0.15, 0.3, 0.3)
PLANTED_KINDS = ("gravity", "load-friction", "thermal", "gravity+drift", "gravity+load-friction")
RATIO_MAX = 1.3


def expected(case) -> dict:
    """Library name -> joints that must be among the added term's (empty: any)."""
    return {name: ([] if name == "gravity" else js) for name, js in case.joints.items()}


def named_right(case, added_specs: list[str], final_effects) -> tuple[bool, str]:
    """Whether every planted effect is in the final model (on its joint), and what is missing."""
    missing = []
    for name, js in expected(case).items():
        terms = [e for e in final_effects if e.name == name]
        ok = bool(terms) and (not js or any(set(js) <= set(t.joints_of(case.robot)) for t in terms))
        if not ok:
            missing.append(name + (f" j{js[0]}" if js else ""))
    return not missing, ", ".join(missing)


def run_case(kind, arm, seed, max_steps):
    size = GRAVITY_MM[seed % len(GRAVITY_MM)]
    second = SECOND_MM[seed % len(SECOND_MM)]
    case = planted_case(kind, arm, seed, signature_mm=size, second_mm=second)
    t0 = time.perf_counter()
    lab = run_lab(case.robot, case.poses, sigma_pos_mm=case.sigma_pos_mm, sigma_rot_rad=case.sigma_rot_rad,
                  max_steps=max_steps)
    last = lab.steps[-1]
    ratio = last.heldout_rms_mm / last.noise_floor_mm
    ok_name, missing = named_right(case, lab.added, lab.final.model.effects)
    return {"kind": kind, "arm": arm, "seed": seed, "ratio": ratio, "named": ok_name, "missing": missing,
            "pass": ok_name and ratio <= RATIO_MAX, "added": lab.added, "start_ratio":
            lab.steps[0].heldout_rms_mm / lab.steps[0].noise_floor_mm, "time_s": time.perf_counter() - t0,
            "planted": case.joints, "stop": lab.stop_reason}


def clean_case(arm, seed):
    case = planted_case("none", arm, seed)
    cal = calibrate(case.robot, case.poses, sigma_pos_mm=case.sigma_pos_mm, sigma_rot_rad=case.sigma_rot_rad)
    d = diagnose(cal, case.poses, sigma_pos_mm=case.sigma_pos_mm, sigma_rot_rad=case.sigma_rot_rad)
    return {"arm": arm, "seed": seed, "alarm": bool(d.suggestions),
            "top": d.suggestions[0].spec if d.suggestions else "-",
            "ratio": d.heldout_rms_mm / d.noise_floor_mm}


def _short(spec: str) -> str:
    parts = spec.split(":")
    return ":".join([parts[0]] + [p for p in parts[1:] if p.split("=")[0] in ("joints", "variable", "order",
                                                                           "channel", "pairs", "dofs")])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--kinds", default=",".join(PLANTED_KINDS))
    ap.add_argument("--arms", default=",".join(ARMS))
    ap.add_argument("--seeds", type=int, default=len(GRAVITY_MM))
    ap.add_argument("--clean-seeds", type=int, default=20)
    ap.add_argument("--max-steps", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="one seed per kind and arm, 5 clean seeds")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args(argv)
    kinds, arms = args.kinds.split(","), args.arms.split(",")
    seeds = 1 if args.quick else args.seeds
    n_clean = 5 if args.quick else args.clean_seeds
    t_all = time.perf_counter()
    print(f"200 configurations, loads 0/1/2 kg, noise 0.02 mm / 5e-5 rad (given to the lab); "
          f"gravity {GRAVITY_MM} mm, one-joint effects {SECOND_MM} mm by seed")
    print(f"{'arm':<8} {'kind':<22} {'seed':>4} {'start':>6} {'final':>6}  {'pass':<4} added")
    rows = []
    for arm in arms:
        for kind in kinds:
            for seed in range(seeds):
                r = run_case(kind, arm, seed, args.max_steps)
                rows.append(r)
                note = "" if r["named"] else f"  (missing {r['missing']})"
                if args.verbose:
                    note += f"  [planted {r['planted']}; {r['stop']}; {r['time_s']:.0f} s]"
                added = " + ".join(_short(a) for a in r["added"]) or "-"
                print(f"{arm:<8} {kind:<22} {seed:>4} {r['start_ratio']:>6.2f} {r['ratio']:>6.2f}  "
                      f"{'ok' if r['pass'] else 'FAIL':<4} {added}{note}", flush=True)
    clean = []
    for arm in arms:
        for seed in range(100, 100 + n_clean):
            c = clean_case(arm, seed)
            clean.append(c)
            if c["alarm"] or args.verbose:
                print(f"clean {arm:<8} seed {seed}: {'ALARM ' + c['top'] if c['alarm'] else 'ok'} "
                      f"(held-out / floor {c['ratio']:.2f})", flush=True)
    print()
    print(f"{'kind':<22} {'cases':>5} {'named':>6} {'<=1.3x':>7} {'pass':>5} {'median ratio':>12}")
    for kind in kinds:
        sub = [r for r in rows if r["kind"] == kind]
        if sub:
            print(f"{kind:<22} {len(sub):>5} {sum(r['named'] for r in sub):>6} "
                  f"{sum(r['ratio'] <= RATIO_MAX for r in sub):>7} {sum(r['pass'] for r in sub):>5} "
                  f"{np.median([r['ratio'] for r in sub]):>12.2f}")
    if rows:
        print(f"\nplanted cases passing (named and <= {RATIO_MAX}x the true floor): "
              f"{100 * np.mean([r['pass'] for r in rows]):.1f} % of {len(rows)} (target >= 90 %)")
    if clean:
        print(f"clean data without a false alarm: {100 * np.mean([not c['alarm'] for c in clean]):.1f} % "
              f"of {len(clean)} seeds (target >= 95 %)")
    print(f"total {time.perf_counter() - t_all:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
