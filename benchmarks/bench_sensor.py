"""Vision's edge corners against the world's sensor (synthetic_images/sensor.py).

The partial-area edge position (vision/corners.py) is exact only for a linear response:
a response that bends between the black and the white print moves every edge point by
about ``sum over the transition of (response - chord) / contrast``. This measures, per
sensor variant, the bias of the refined corners (radial, + outward, px) and of the
marker's depth from one square pose (um, + = farther), and the gate's verdict
(vision/gate.py), on full-resolution ROI renders (synthetic_images/render.py, the paper's
5120 x 5120 camera, 50 mm ArUco marker, Gaussian PSF 1 px).

    python benchmarks/bench_sensor.py            # 4 poses x 12 noisy 8-bit frames + noise-free
    python benchmarks/bench_sensor.py --quick    # 2 poses x 4 frames
    python benchmarks/bench_sensor.py --routes 6 --scale 0.5   # lab-world frames: routes
    python benchmarks/bench_sensor.py --exposure  # full-frame exposure cost, linear vs lab

Columns: ``corner`` mean radial corner error (px) and ``depth`` mean depth error (um) over
the noise-free 16-bit renders of the poses (the systematic part alone: the fixed pattern
stays, the temporal noise goes); ``corner8``/``depth8`` the same over the noisy 8-bit
frames (the dataset's images; +- their standard error); ``gate ok`` frames the gate passes
/ frames, the largest gate values seen (edge-point chi2/dof, level-tail chi2/dof, blur
ratio) and the range of the noise index (vision/gate.py: passes at >= 0.5).
Variants marked ``+lin`` are the same images linearised with the sensor's response
(``camera.json`` ``"response"``, docs/vision.md) before the edge fit.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib.utils import se3  # noqa: E402
from synthetic_images.render import RenderSettings, marker_corners_px, render_roi  # noqa: E402
from synthetic_images.sensor import SensorSettings, lab_sensor  # noqa: E402
from vision.camera import paper_camera  # noqa: E402
from vision.corners import refine_corners  # noqa: E402
from vision.gate import edge_gate, reference_blur  # noqa: E402
from vision.markers import default_markers  # noqa: E402
from vision.pose import solve_square  # noqa: E402

CAM = paper_camera()
MK = default_markers()
POSES = [(0.0, 350.0, 0.0), (30.0, 450.0, 0.35), (50.0, 400.0, 0.35), (20.0, 600.0, 0.2)]


def variants() -> list[tuple[str, SensorSettings]]:
    lin = SensorSettings()
    return [
        ("linear", lin),
        ("INL 0.6 % only", SensorSettings(inl_rel=0.006)),
        ("INL 1 % only", SensorSettings(inl_rel=0.01)),
        ("PRNU 0.7 % only", SensorSettings(prnu_rel=0.007)),
        ("knee 0.9 + pedestal", SensorSettings(knee_rel=0.9, dark_offset_rel=0.01)),
        ("lab default", lab_sensor()),
        ("lab, PRNU off", lab_sensor(prnu_rel=0.0, dsnu_e=0.0)),
        ("lab + gamma 2.2", lab_sensor(gamma=2.2)),
        ("linear + gamma 2.2", SensorSettings(gamma=2.2)),
    ]


def _pose(tilt_deg, dist, spin, x=25.0, y=-20.0):
    return se3.make_T(se3.rot_z(spin) @ se3.rot_x(np.pi + np.radians(tilt_deg)), [x, y, dist])


def _radial(err, gt):
    c = gt.mean(axis=0)
    d = (gt - c) / np.linalg.norm(gt - c, axis=1)[:, None]
    return float((err * d).sum(axis=1).mean())


def _frame(T, rng, settings):
    roi, (u0, v0) = render_roi(CAM, MK, {1: T}, rng, settings)
    img = np.zeros((CAM.height, CAM.width), roi.dtype)
    img[v0:v0 + roi.shape[0], u0:u0 + roi.shape[1]] = roi
    return img


def measure(settings: RenderSettings, T, rng, n_frames: int, linearise=None) -> dict:
    """Corner/depth errors and gate values of ``n_frames`` frames of pose ``T`` (rng None:
    one noise-free frame)."""
    gt = marker_corners_px(CAM, T, 50.0)
    out = {"corner": [], "depth": [], "ok": 0, "chi2": 0.0, "level": 0.0, "blur": 0.0, "n": 0,
           "nidx": []}
    for _ in range(max(n_frames, 1)):
        img = _frame(T, rng, settings)
        if linearise is not None:
            img = linearise(img)
        coarse = gt + np.random.default_rng(len(out["corner"])).normal(scale=1.5, size=gt.shape)
        r = refine_corners(img, CAM, coarse)
        g = edge_gate(r, reference_blur([r]))
        pose = solve_square(CAM, r.corners_ideal, 50.0, r.cov_ideal).best
        out["corner"].append(_radial(r.corners_px - gt, gt))
        out["depth"].append((pose.T_c_m[2, 3] - T[2, 3]) * 1e3)
        out["ok"] += int(g.ok)
        out["n"] += 1
        out["chi2"] = max(out["chi2"], g.chi2_dof)
        out["level"] = max(out["level"], g.level_chi2_dof)
        out["blur"] = max(out["blur"], g.blur_ratio)
        out["nidx"].append(g.noise_index)
    return out


def _linearizer(sensor: SensorSettings):
    """The frame mapping of the exact response of ``sensor`` (129-level sweep, no error)."""
    from synthetic_images.sensor import measured_response
    from vision.response import Response

    sweep = measured_response(sensor, np.random.default_rng(0), 129, exposure_error_rel=0.0)
    return Response.from_dict(sweep).linearise


def routes(n_configs: int, scale: float, seed: int = 0) -> None:
    """Default lab-world frames (world, camera, markers of ``default_world(kind="lab")``,
    its render settings ``world_render_defaults("lab")``; ``scale`` of the 5120 px) through
    vision's detector with the true camera: the route and depth error of every marker,
    next to the depth error on the same frame rendered with the linear sensor (same optics
    and noise seed)."""
    import time

    from calib.tables.posetable import PoseTable
    from synthetic_images.dataset import world_render_defaults
    from synthetic_images.render import render_frame, scaled_camera
    from synthetic_images.visibility import visible_pool
    from synthetic_images.world import default_world
    from vision.detect import MarkerDetector

    world = default_world(seed, kind="lab")
    cam = world.camera if scale == 1 else scaled_camera(world.camera, scale)
    q = visible_pool(world, n_configs, np.random.default_rng(seed))
    poses = world.marker_poses(PoseTable([f"c{i}" for i in range(len(q))], np.arange(len(q)), q))
    det = MarkerDetector(cam, world.markers)
    settings = RenderSettings(**world_render_defaults("lab"))
    rng = np.random.default_rng(seed)
    counts: dict = {}
    print(f"lab world seed {seed}, {cam.width} x {cam.height} px, {len(q)} configurations "
          f"(marker-1 and marker-2 per frame)")
    for k in range(len(q)):
        T = {mid: P[k] for mid, P in poses.items()}
        seed_k = int(rng.integers(2**31))
        img = render_frame(cam, world.markers, T, np.random.default_rng(seed_k), settings,
                           jitter=False)
        t0 = time.perf_counter()
        fd = det.detect(img)
        dt = time.perf_counter() - t0
        ref = det.detect(render_frame(cam, world.markers, T, np.random.default_rng(seed_k),
                                      settings.with_sensor(SensorSettings()),
                                      jitter=False)).observations
        parts = []
        for mid, Tm in T.items():
            ob = fd.observations.get(mid)
            route = "missing" if ob is None else ob.route
            counts[route] = counts.get(route, 0) + 1
            if ob is not None:
                size = world.markers.by_id(mid).size_mm
                p = solve_square(cam, ob.corners_ideal, size, ob.cov_ideal).best
                lin = ""
                if mid in ref:
                    p0 = solve_square(cam, ref[mid].corners_ideal, size, ref[mid].cov_ideal).best
                    lin = f", linear {(p0.T_c_m[2, 3] - Tm[2, 3]) * 1e3:+6.1f}"
                parts.append(f"m{mid} {route} dz {(p.T_c_m[2, 3] - Tm[2, 3]) * 1e3:+6.1f}{lin} um "
                             f"(z {Tm[2, 3]:.0f} mm)")
            else:
                parts.append(f"m{mid} missing ({fd.failed.get(mid, 'not found')})")
        print(f"  c{k}: " + "; ".join(parts) + f"  [{dt:.2f} s]")
    print("routes: " + ", ".join(f"{r} {n}" for r, n in sorted(counts.items())))


def exposure_cost(rounds: int = 5) -> None:
    """Wall time of :func:`synthetic_images.render.expose` for a full 5120 x 5120 frame
    (two markers) with the linear and the lab sensor, alternated in one run (one OpenCV
    thread, as a dataset worker), after each one's first frame (background and fixed
    pattern cached)."""
    import statistics
    import time

    import cv2

    from synthetic_images.render import expose, render_scene

    cv2.setNumThreads(1)
    T = {1: _pose(30.0, 450.0, 0.35), 2: _pose(-20.0, 610.0, 0.1, -150.0, 90.0)}
    kinds = {"linear": RenderSettings(), "lab": RenderSettings().with_sensor(lab_sensor())}
    scenes = {k: render_scene(CAM, MK, T, st) for k, st in kinds.items()}
    first, times = {}, {k: [] for k in kinds}
    rng = np.random.default_rng(0)
    for k, st in kinds.items():
        t0 = time.perf_counter()
        expose(CAM, scenes[k], rng, st)
        first[k] = time.perf_counter() - t0
    for _ in range(rounds):
        for k, st in kinds.items():
            t0 = time.perf_counter()
            expose(CAM, scenes[k], rng, st)
            times[k].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in times.items()}
    for k in kinds:
        print(f"expose {k:<7} first frame {first[k]:6.2f} s, then median {med[k]:.3f} s "
              f"({rounds} alternated)")
    print(f"lab / linear: {med['lab'] / med['linear']:.2f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--frames", type=int, default=None)
    ap.add_argument("--no-linearise", action="store_true")
    ap.add_argument("--routes", type=int, default=0, metavar="N",
                    help="only: N default lab-world frames through the detector (routes)")
    ap.add_argument("--scale", type=float, default=0.5, help="of the 5120 px, with --routes")
    ap.add_argument("--exposure", action="store_true",
                    help="only: full-frame exposure time, linear against lab sensor")
    args = ap.parse_args(argv)
    if args.exposure:
        exposure_cost()
        return 0
    if args.routes:
        routes(args.routes, args.scale)
        return 0
    poses = POSES[:2] if args.quick else POSES
    n = args.frames or (4 if args.quick else 12)
    print(f"{len(poses)} poses (tilt deg, distance mm): "
          + ", ".join(f"({p[0]:g}, {p[1]:g})" for p in poses) + f"; {n} noisy frames each")
    print(f"{'sensor':<22} {'corner px':>10} {'depth um':>9} {'corner8 px':>16} "
          f"{'depth8 um':>14} {'gate ok':>8} {'chi2':>5} {'level':>6} {'blur':>5} {'noise index':>12}")
    rows = [(name, s, None) for name, s in variants()]
    if not args.no_linearise:
        try:
            rows += [(name + " +lin", s, _linearizer(s)) for name, s in variants()
                     if not s.linear and (s.inl_rel or s.gamma != 1)]
        except ImportError:
            pass
    for name, sensor, lin in rows:
        st16 = RenderSettings(bit_depth=16, noise=False).with_sensor(
            SensorSettings(**{**sensor.to_dict(), "bit_depth": 16, "noise": False}))
        st8 = RenderSettings().with_sensor(sensor)
        lin16 = None
        if lin is not None:
            lin16 = _linearizer(SensorSettings(**{**sensor.to_dict(), "bit_depth": 16}))
        clean = [measure(st16, _pose(*p), None, 1, lin16) for p in poses]
        rng = np.random.default_rng(11)
        noisy = [measure(st8, _pose(*p), rng, n, lin) for p in poses]
        c16 = np.mean([c for m in clean for c in m["corner"]])
        d16 = np.mean([d for m in clean for d in m["depth"]])
        c8 = np.array([c for m in noisy for c in m["corner"]])
        d8 = np.array([d for m in noisy for d in m["depth"]])
        ok = sum(m["ok"] for m in noisy)
        nidx = [x for m in noisy for x in m["nidx"]]
        tot = sum(m["n"] for m in noisy)
        print(f"{name:<22} {c16:>10.4f} {d16:>9.2f} {c8.mean():>8.4f}+-{c8.std() / np.sqrt(len(c8)):.4f} "
              f"{d8.mean():>7.2f}+-{d8.std() / np.sqrt(len(d8)):>5.2f} {ok:>4}/{tot:<3} "
              f"{max(m['chi2'] for m in noisy):>5.2f} {max(m['level'] for m in noisy):>6.2f} "
              f"{max(m['blur'] for m in noisy):>5.2f} "
              f"{min(nidx):>5.2f}..{max(nidx):<5.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
