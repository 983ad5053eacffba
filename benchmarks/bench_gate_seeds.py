"""Gate robustness over noise realisations: every tilt-scan view of tests/test_vision_envelope.py
rendered with 8 further seeds; prints the route per frame and the largest |pose error / own sigma|.
Run: PYTHONPATH=. python benchmarks/bench_gate_seeds.py"""
import sys, numpy as np
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[1] / "tests"))
import test_vision_envelope as t
from vision.detect import MarkerDetector
for case in t.TILT_SCAN:
    view, dist, u, v, axis, roll = case
    T = t.marker_view_pose(t.CAM, view, dist, u, v, axis, roll)
    det = MarkerDetector(t.CAM, t._markers())
    zs, routes = [], []
    for seed in range(8):
        fd = det.detect(t._render(T, 1000 + seed))
        ob = fd.observations.get(1)
        if ob is None: routes.append("none"); continue
        routes.append(ob.route[:4])
        d, std = t._sigma_error(ob, T)
        zs.append(np.abs(d / std).max())
    print(view, dist, routes, np.round(zs, 1))
