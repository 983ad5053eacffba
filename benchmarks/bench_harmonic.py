"""The fitted harmonic number: how close to the truth, how sure, and the fit it gives.

A gear harmonic is planted on joints 1, 3 and 4 with 1, 2 and 3 cycles per revolution, on
two worlds: the independent test world (elastocal/worlds/floor_world.py: its own geometry code, the
paper's 8-joint arm with +/-60 deg joints and the 12-joint arm with +/-90 deg; amplitude
2e-3 rad) and the planted-effect world of the lab benchmarks (synthetic_images.planted,
8 joints, RMS signature 0.3 mm); 200 configurations, noise 0.02 mm / 5e-5 rad (given).
The default model is calibrated and diagnosed; per case it prints the top suggestion's
harmonic number with its standard error (from the refit's covariance), its distance to the
truth, and the held-out RMS with the suggestion over the noise floor.

    python benchmarks/bench_harmonic.py              # 18 cases, a few minutes
    python benchmarks/bench_harmonic.py --worlds floor12
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from calib import calibrate, paper8_robot, paper12_robot  # noqa: E402
from calib.lab.diagnose import diagnose  # noqa: E402
from elastocal.worlds.floor_world import make_case  # noqa: E402
from synthetic_images.planted import planted_dataset  # noqa: E402

SIGMA = {"sigma_pos_mm": 0.02, "sigma_rot_rad": 5e-5}
WORLDS = ("floor8", "floor12", "planted8")


def case_data(world: str, joint: int, cycles: float, seed: int):
    """(robot, poses, camera pose or None) of one planted harmonic."""
    if world == "planted8":
        ds = planted_dataset("harmonic", k=8, joints=joint, seed=seed, signature_mm=0.3, harmonic=cycles)
        return ds.robot, ds.poses, None
    robot = paper8_robot() if world == "floor8" else paper12_robot()
    c = make_case(robot, case="harmonic", seed=seed, joint=joint, cycles=cycles, harmonic_rad=2e-3)
    return c.robot, c.poses, c.T_c_0


def one(world: str, joint: int, cycles: float, seed: int) -> dict:
    robot, poses, T_c_0 = case_data(world, joint, cycles, seed)
    cal = calibrate(robot, poses, **SIGMA)
    d = diagnose(cal, poses, camera_T_c_0=T_c_0, **SIGMA)
    top = d.suggestions[0] if d.suggestions else None
    after = top.heldout_after_mm if top is not None else d.heldout_rms_mm
    row = {"world": world, "joint": joint, "cycles": cycles, "top": top.spec if top else "-",
           "ratio": after / d.noise_floor_mm, "h": np.nan, "se": np.nan}
    if top is not None and top.name == "harmonic" and joint in top.joints:
        row["h"] = float(top.cand.term.harmonics)
        row["se"] = float(top.shape_stderr[0]) if top.shape_stderr else np.nan
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--worlds", default=",".join(WORLDS))
    ap.add_argument("--joints", default="1,3,4")
    ap.add_argument("--cycles", default="1,2,3")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    rows = []
    print(f"{'world':<9} {'joint':>5} {'true':>5} {'fitted':>7} {'stderr':>7} {'|error|':>8} "
          f"{'held-out/floor':>14}  top suggestion")
    for world in args.worlds.split(","):
        for j in (int(x) for x in args.joints.split(",")):
            for h in (float(x) for x in args.cycles.split(",")):
                r = one(world, j, h, args.seed)
                rows.append(r)
                print(f"{world:<9} {j:>5} {h:>5g} {r['h']:>7.3f} {r['se']:>7.3f} {abs(r['h'] - h):>8.3f} "
                      f"{r['ratio']:>14.3f}  {r['top'][:60]}", flush=True)
    found = [r for r in rows if np.isfinite(r["h"])]
    fixed = [r for r in found if r["se"] <= 0.05]
    worst = max(r["ratio"] for r in rows)
    print(f"\nharmonic named on the right joint in {len(found)} of {len(rows)} cases; held-out <= 1.05x the "
          f"floor in {sum(r['ratio'] <= 1.05 for r in rows)} of {len(rows)} (worst {worst:.3f})")
    if fixed:
        err = [abs(r["h"] - r["cycles"]) for r in fixed]
        print(f"where the data fix the number (standard error <= 0.05): {len(fixed)} cases, "
              f"within 0.05 cycles/rev in {sum(e <= 0.05 for e in err)}, worst error {max(err):.3f}")
    z = [abs(r["h"] - r["cycles"]) / r["se"] for r in found if r["se"] > 0]
    if z:
        print(f"|error| / stderr: median {np.median(z):.2f}, max {np.max(z):.2f} (over {len(z)} cases)")
    print(f"total {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
