"""The honest noise floor on data the project did not write (elastocal/worlds/floor_world.py).

Per case: the floor the diagnosis claims over the true floor (the floor computed with the
true sigmas), the held-out error over the true floor, the noise source, and the verdict;
then the false-alarm rate on clean seeds (a suggestion, unexplained structure, or a verdict
other than "at the floor" with frame-spread sigma columns).

    python benchmarks/bench_lab_floor.py                 # 50 clean seeds + the cases
    python benchmarks/bench_lab_floor.py --clean-seeds 10
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from calib import calibrate, paper8_robot, paper12_robot  # noqa: E402
from calib.lab.diagnose import diagnose  # noqa: E402
from elastocal.worlds.floor_world import make_case  # noqa: E402

#: (label, arm, case options, how the noise is made known)
CASES = [
    ("gross misfit, no sigma", 8, dict(case="triple", triple_rad=2e-3), "none"),
    ("gross misfit, sigma given", 8, dict(case="triple", triple_rad=2e-3), "given"),
    ("gross misfit, 20 repeats", 8, dict(case="triple", triple_rad=2e-3, repeats=20), "none"),
    ("gross misfit, 3-frame columns", 8, dict(case="triple", triple_rad=2e-3, frames=3), "none"),
    ("radial distortion k1=2e-3", 8, dict(case="lens", k1=2e-3), "given"),
    ("radial distortion k1=2e-3, k12", 12, dict(case="lens", k1=2e-3), "given"),
    ("radial distortion k1=4e-3", 8, dict(case="lens", k1=4e-3), "given"),
    ("radial distortion k1=-3e-3,k2", 8, dict(case="lens", k1=-3e-3, k2=0.02), "given"),
    ("first harmonic, k12", 12, dict(case="harmonic", joint=4, cycles=1.0, harmonic_rad=2e-3), "given"),
]


def _run(robot, opts, noise, seed):
    c = make_case(robot, seed=seed, **opts)
    cal = calibrate(c.robot, c.poses)
    given = {"sigma_pos_mm": c.sigma_pos_mm, "sigma_rot_rad": c.sigma_rot_rad}
    d = diagnose(cal, c.poses, camera_T_c_0=c.T_c_0, **(given if noise == "given" else {}))
    true = d if noise == "given" else diagnose(cal, c.poses, camera_T_c_0=c.T_c_0, **given)
    return c, d, true.noise_floor_mm


def _verdict(d) -> str:
    if d.suggestions:
        s = d.suggestions[0]
        return f"add {s.spec[:40]} -> {s.heldout_after_mm / d.noise_floor_mm:.2f}x floor"
    if d.unexplained:
        return f"unexplained ({d.floor_check.kind})"
    return d.floor_check.kind


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--clean-seeds", type=int, default=50)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    arms = {8: paper8_robot(), 12: paper12_robot()}
    print(f"{'case':<32} {'source':<9} {'claimed/true floor':>18} {'held-out/true floor':>20}  verdict")
    for label, k, opts, noise in CASES:
        c, d, true_floor = _run(arms[k], opts, noise, args.seed)
        print(f"{label:<32} {d.noise.source:<9} {d.noise_floor_mm / true_floor:>18.2f} "
              f"{d.heldout_rms_mm / true_floor:>20.2f}  {_verdict(d)}")
    t0 = time.perf_counter()
    alarms, ratios = [], []
    for seed in range(100, 100 + args.clean_seeds):
        c, d, true_floor = _run(arms[8], dict(case="none", frames=3), "none", seed)
        ok = not d.suggestions and not d.unexplained and d.at_noise_floor
        ratios.append(d.noise_floor_mm / true_floor)
        if not ok:
            alarms.append((seed, _verdict(d)))
    n = args.clean_seeds
    print(f"\nclean data (8 joints, 200 configurations, 3-frame sigma columns): {n - len(alarms)} of {n} "
          f"seeds at the floor with nothing to add ({100 * (n - len(alarms)) / n:.0f} %); false alarms: "
          f"{alarms or 'none'}")
    ratios.sort()
    print(f"claimed floor / true floor on clean seeds: median {ratios[n // 2]:.3f}, range "
          f"{ratios[0]:.3f}-{ratios[-1]:.3f}; {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
