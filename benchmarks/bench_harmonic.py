"""The fitted harmonic number: how close to the truth, how sure, and the fit it gives.

A gear harmonic is planted on joints 1, 3 and 4 with 1, 2 and 3 cycles per revolution, on
two worlds: the independent test world (elastocal/worlds/floor_world.py: its own geometry code, the
paper's 8-joint arm with +/-60 deg joints and the 12-joint arm with +/-90 deg; amplitude
2e-3 rad) and the planted-effect world of the lab benchmarks (synthetic_images.planted,
8 joints, RMS signature 0.3 mm); 200 configurations, noise 0.02 mm / 5e-5 rad (given).
The default model is calibrated and diagnosed; per case it prints the top suggestion's
harmonic number with its standard error (from the refit's covariance), its distance to the
truth, and the held-out RMS with the suggestion over the noise floor.

Then the case of issue 18, item 4 (``--issue``, on by default): 2 cycles per revolution on
joint 3 of the planted-effect world with the signature benchmarks/bench_misfit.py plants
(1 mm, seed 0), with the sigmas given and with the noise estimated from the residual; it
prints the 95 % profile interval of the number too.

    python benchmarks/bench_harmonic.py              # 27 cases + the issue's, a few minutes
    python benchmarks/bench_harmonic.py --worlds floor12 --no-issue
    python benchmarks/bench_harmonic.py --worlds none  # the issue's case only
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
    """(robot, poses, camera pose or None) of one planted harmonic (``issue8``: the
    planted-effect world at bench_misfit's signature, 1 mm)."""
    if world in ("planted8", "issue8"):
        sig = 1.0 if world == "issue8" else 0.3
        ds = planted_dataset("harmonic", k=8, joints=joint, seed=seed, signature_mm=sig, harmonic=cycles)
        return ds.robot, ds.poses, None
    robot = paper8_robot() if world == "floor8" else paper12_robot()
    c = make_case(robot, case="harmonic", seed=seed, joint=joint, cycles=cycles, harmonic_rad=2e-3)
    return c.robot, c.poses, c.T_c_0


def one(world: str, joint: int, cycles: float, seed: int, given: bool = True) -> dict:
    robot, poses, T_c_0 = case_data(world, joint, cycles, seed)
    sig = SIGMA if given else {}
    cal = calibrate(robot, poses, **sig)
    t0 = time.perf_counter()
    d = diagnose(cal, poses, camera_T_c_0=T_c_0, **sig)
    top = d.suggestions[0] if d.suggestions else None
    after = top.heldout_after_mm if top is not None else d.heldout_rms_mm
    row = {"world": world, "joint": joint, "cycles": cycles, "top": top.spec if top else "-",
           "ratio": after / d.noise_floor_mm, "h": np.nan, "se": np.nan, "range": None,
           "diagnose_s": time.perf_counter() - t0}
    if top is not None and top.name == "harmonic" and joint in top.joints:
        row["h"] = float(top.cand.term.harmonics)
        row["se"] = float(top.shape_stderr[0]) if top.shape_stderr else np.nan
        row["range"] = top.shape_range[1:] if top.shape_range else None
    return row


def issue_case() -> None:
    """Issue 18, item 4: 2 cycles/rev on joint 3, bench_misfit's signature, with and without
    the sigmas (acceptance: within 0.05 cycles/rev, held-out within 1.05x the floor)."""
    print("\nissue 18 item 4: 2 cycles/rev on joint 3 (planted world, signature 1 mm, seed 0)")
    for given in (True, False):
        r = one("issue8", 3, 2.0, 0, given)
        rng = "-" if r["range"] is None else f"{r['range'][0]:.3f}-{r['range'][1]:.3f}"
        ok = abs(r["h"] - 2.0) <= 0.05 and r["ratio"] <= 1.05
        noise = "given" if given else "from the residual"
        print(f"  noise {noise:<17} fitted {r['h']:.3f} +/- {r['se']:.3f} "
              f"(95 % {rng}), |error| {abs(r['h'] - 2.0):.3f}, held-out/floor {r['ratio']:.3f}, "
              f"diagnose {r['diagnose_s']:.1f} s: {'PASS' if ok else 'FAIL'}", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--worlds", default=",".join(WORLDS))
    ap.add_argument("--joints", default="1,3,4")
    ap.add_argument("--cycles", default="1,2,3")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--issue", action=argparse.BooleanOptionalAction, default=True,
                    help="also the case of issue 18, item 4")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    rows = []
    print(f"{'world':<9} {'joint':>5} {'true':>5} {'fitted':>7} {'stderr':>7} {'|error|':>8} "
          f"{'held-out/floor':>14}  top suggestion")
    for world in [w for w in args.worlds.split(",") if w in WORLDS]:
        for j in (int(x) for x in args.joints.split(",")):
            for h in (float(x) for x in args.cycles.split(",")):
                r = one(world, j, h, args.seed)
                rows.append(r)
                print(f"{world:<9} {j:>5} {h:>5g} {r['h']:>7.3f} {r['se']:>7.3f} {abs(r['h'] - h):>8.3f} "
                      f"{r['ratio']:>14.3f}  {r['top'][:60]}", flush=True)
    if args.issue:
        issue_case()
    if not rows:
        return 0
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
