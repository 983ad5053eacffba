"""Vision's gate over noise realisations: every view of tests/vision/test_vision_envelope.py's
tilt scan (0-70 deg, 300-720 mm, its independent planar-texture renderer) rendered with 8
further noise seeds. Prints per view the route of each frame (edge / apri = AprilTag
fallback / none) and the largest |pose error / own 1-sigma| over the 6 pose components.

    python benchmarks/bench_gate_seeds.py [--seeds 8]

Measured 2026-12-15 (after the gate's noise model became signal-dependent): 64 of 64
frames take the edge route; the largest |error/sigma| per frame is 0.5-3.7 (one frame of
64 beyond 3, about what six Gaussian components per frame give).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import test_vision_envelope as scan  # noqa: E402

from vision.detect import MarkerDetector  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=8)
    args = ap.parse_args()
    n_edge = n_all = 0
    for view, dist, u, v, axis, roll in scan.TILT_SCAN:
        T = scan.marker_view_pose(scan.CAM, view, dist, u, v, axis, roll)
        det = MarkerDetector(scan.CAM, scan._markers())
        routes, worst = [], []
        for seed in range(args.seeds):
            ob = det.detect(scan._render(T, 1000 + seed)).observations.get(1)
            n_all += 1
            if ob is None:
                routes.append("none")
                continue
            routes.append(ob.route[:4])
            n_edge += ob.route == "edge"
            d, std = scan._sigma_error(ob, T)
            worst.append(float(np.abs(d / std).max()))
        print(f"{view:4.0f} deg {dist:5.0f} mm  routes {' '.join(routes)}  "
              f"max |err/sigma| {' '.join(f'{w:.1f}' for w in worst)}")
    print(f"{n_edge} of {n_all} frames on the edge route")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
