"""The model lab on the second gravity world (elastocal/worlds/gravity_world.py, issue 18):
point masses of 0.25 kg at every MDH frame origin of the paper's 8- and 12-joint arms, the
payload at the flange (0/1/2 kg), every joint yielding in proportion to its gravity torque,
with and without a drifting joint zero; and TALOS's 9-joint left chain with its URDF
inertials, a soft torso and motion-capture noise (56 postures, one payload, 0.3 mm /
1 mrad; the lab starts from full geometry without the Chebyshev term there).

Per case: what the lab added, held-out RMS over the noise floor of the true sigmas at the
start and at the end, and for TALOS the fitted inertials against their priors.

    python benchmarks/bench_gravity_world.py             # 8/12 joints x drift x 3 seeds + TALOS x 3
    python benchmarks/bench_gravity_world.py --quick     # one seed each
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from calib.effects.gravity import inertial_prior  # noqa: E402
from calib.lab.loop import run_lab  # noqa: E402
from elastocal.worlds.gravity_world import point_mass_case, talos_case  # noqa: E402

RATIO_MAX = 1.3
SAG_MM = (1.0, 0.3, 3.0)


def lab_case(case, max_steps: int = 4, chebyshev: bool = True) -> dict:
    """Run the lab with the true sigmas; the final held-out / floor and the gravity term.
    ``chebyshev=False`` starts from geometry alone (TALOS: 56 postures cannot carry the
    171 parameters of a second-order Chebyshev term on 9 joints, which also takes up most of
    the sag)."""
    t0 = time.perf_counter()
    lab = run_lab(case.robot, case.poses, sigma_pos_mm=case.sigma_pos_mm, sigma_rot_rad=case.sigma_rot_rad,
                  max_steps=max_steps, chebyshev=chebyshev)
    first, last = lab.steps[0], lab.steps[-1]
    grav = [e for e in lab.final.model.effects if e.name == "gravity"]
    return {"start": first.heldout_rms_mm / first.noise_floor_mm,
            "ratio": last.heldout_rms_mm / last.noise_floor_mm,
            "added": [a.split(":")[0] for a in lab.added], "gravity": grav[0] if grav else None,
            "time_s": time.perf_counter() - t0, "lab": lab}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", choices=("arms", "talos"), default=None)
    args = ap.parse_args(argv)
    seeds = 1 if args.quick else len(SAG_MM)
    rows = []
    print(f"{'case':<28} {'start':>6} {'final':>6}  {'pass':<4} added")
    cases = []
    if args.only != "talos":
        cases += [(f"{k} joints{' + drift' if d else ''} seed {s}",
                   lambda k=k, d=d, s=s: point_mass_case(k, s, sag_mm=SAG_MM[s], drift_mm=0.15 if d else 0.0))
                  for k in (8, 12) for d in (False, True) for s in range(seeds)]
    if args.only != "arms":
        cases += [(f"TALOS seed {s}", lambda s=s: talos_case(s)) for s in range(seeds)]
    for label, make in cases:
        case = make()
        r = lab_case(case, chebyshev=not label.startswith("TALOS"))
        named = r["gravity"] is not None and (case.drift is None or "drift" in r["added"])
        r["pass"] = named and r["ratio"] <= RATIO_MAX
        rows.append(r)
        print(f"{label:<28} {r['start']:>6.2f} {r['ratio']:>6.2f}  {'ok' if r['pass'] else 'FAIL':<4} "
              f"{' + '.join(r['added']) or '-'}  [{r['time_s']:.0f} s]", flush=True)
        g = r["gravity"]
        if g is not None:
            prior = inertial_prior(g, case.robot)
            m, com = g.inertials(case.robot)
            r["inside"] = prior.inside(m, com, g.payload_com_mm)
            r["pass"] = r["pass"] and r["inside"]
            far = np.max(np.linalg.norm(com - prior.middle_mm, axis=1) / prior.radius_mm)
            print(f"    inertials inside their priors: {r['inside']} (masses {m.min():.3g}-{m.max():.3g} kg; "
                  f"centres at most {far:.2f} of their ball's radius)", flush=True)
    print(f"\ncases passing (gravity named, inertials inside priors, drift named when planted, "
          f"<= {RATIO_MAX}x the true floor): "
          f"{100 * np.mean([r['pass'] for r in rows]):.0f} % of {len(rows)} (target >= 90 %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
