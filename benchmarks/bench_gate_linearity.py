"""Vision's linear-response rule (vision/gate.py, docs/vision.md "Linear response") on a
read-noise-limited, a shot-noise-limited and a gamma camera.

World (elastocal/worlds/linearity_world.py): one 50 mm ArUco marker, the paper's 5120 x 5120 camera
(``--scale`` of it), configurations at 300-600 mm and 0-50 deg of tilt, ``--frames``
frames each, rendered by synthetic_images; measured with ``MarkerDetector`` and
``average_marker`` as a dataset's folders are.

    python benchmarks/bench_gate_linearity.py                 # 6 configurations x 5 frames
    python benchmarks/bench_gate_linearity.py --scale 0.5 --seeds 2
    python benchmarks/bench_gate_linearity.py --column-step 1

Columns per case: frames kept / frames, the linearity verdicts of the frames (declared,
linear, unverified, nonlinear = dropped), ``rms dz`` the RMS depth error (um) of the
configurations' averaged poses, ``rms1/sqrt(n)`` the RMS of the single-frame depth errors
over sqrt(frames) (the same figure, steadier), the median depth sigma (um) of the poses'
``std`` and of their ``cov``, the largest |dz| / sigma of a kept pose, ``bad`` the kept
poses off by more than 5 sigma, and the detector's median time per frame (ms).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import elastocal.worlds.linearity_world as W  # noqa: E402

#: (label, sensor key, declared response)
CASES = [
    ("shot noise", "shot", None),
    ("read 2 DN, declared linear", "read-2DN", W.LINEAR_RESPONSE),
    ("read 2 DN, no response", "read-2DN", None),
    ("gamma 2.2", "gamma-2.2", None),
    ("gamma 2.2, declared linear", "gamma-2.2", W.LINEAR_RESPONSE),
    ("read 2 DN + gamma 2.2", "read-2DN+gamma-2.2", None),
]


def run(scale: float, n_configs: int, n_frames: int, seed: int, column_step: int | None) -> list:
    """Rows (label, [ConfigResult]) of every case on one world seed (the images of a
    sensor rendered once, measured by each case that uses it)."""
    cam = W.camera(scale)
    poses = W.poses(n_configs, seed)
    images = {}
    for key in dict.fromkeys(c[1] for c in CASES):
        rng = np.random.default_rng(1000 + seed)
        images[key] = [W.render(cam, T, W.SENSORS[key], n_frames, rng) for T in poses]
    return [(label, [W.measure(cam, T, ims, declared, column_step)
                     for T, ims in zip(poses, images[key])]) for label, key, declared in CASES]


def line(label: str, res: list) -> str:
    kept = sum(r.n_kept for r in res)
    total = sum(r.n_frames for r in res)
    verdicts: dict = {}
    for r in res:
        for v in r.linearity:
            v = "nonlinear" if v == "dropped" else v
            verdicts[v] = verdicts.get(v, 0) + 1
    ok = [r for r in res if r.n_kept]
    dz = np.array([r.dz_um for r in ok])
    sig = np.array([r.sigma_z_um for r in ok])
    sig_cov = np.array([r.cov_sigma_z_um for r in ok])
    ms = 1e3 * np.median([r.detect_s for r in res])
    one = np.array([d for r in ok for d in r.frame_dz_um])
    n = max(np.mean([r.n_kept for r in ok]), 1) if ok else 1
    figs = (f"{np.sqrt(np.mean(dz**2)):9.2f} {np.sqrt(np.mean(one**2) / n):9.2f} "
            f"{np.median(sig):9.1f} {np.median(sig_cov):9.1f} {np.max(np.abs(dz / sig)):6.1f} "
            f"{int(np.sum(np.abs(dz) > 5 * sig)):4d}"
            if ok else f"{'-':>9} {'-':>9} {'-':>9} {'-':>9} {'-':>6} {0:4d}")
    v = ", ".join(f"{k} {c}" for k, c in sorted(verdicts.items()))
    return f"{label:<28} {kept:>3}/{total:<3} {figs} {ms:6.0f}  {v}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--configs", type=int, default=6)
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--column-step", type=int, default=None,
                    help="the detector's column step (default: DetectorSettings')")
    args = ap.parse_args(argv)
    for seed in range(args.seeds):
        t0 = time.perf_counter()
        rows = run(args.scale, args.configs, args.frames, seed, args.column_step)
        step = args.column_step or W.DetectorSettings().column_step
        print(f"seed {seed}: {args.configs} configurations x {args.frames} frames, scale "
              f"{args.scale:g}, column step {step}")
        print(f"{'case':<28} {'kept':>7} {'rms dz um':>9} {'rms1/vn':>9} {'sigma um':>9} "
              f"{'cov sig':>9} {'max|z|':>6} {'bad':>4} {'ms/fr':>6}  verdicts")
        for label, res in rows:
            print(line(label, res))
        print(f"({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
