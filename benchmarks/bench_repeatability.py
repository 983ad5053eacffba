"""Repeatability of marker-1's pose as vision measures it, on the lab world's pictures.

    python benchmarks/bench_repeatability.py [--configs 8] [--frames 10] [--scale 1.0]
                                             [--world lab|clean] [--lens] [--timing]

For ``--configs`` visible configurations of ``default_world(0)`` (the lab world's true
camera: Brown-Conrady + the beyond-model trefoil, synthetic_images/lens.py), ``--frames``
pictures each are rendered with the world's optics (dataset.world_render_defaults: lab =
defocus by depth) and the paper-sized vibration (imperfections.PAPER_VIBRATION: between
frames and during the exposure; ``--still`` without) exactly as the dataset writer does
(marker-1 jittered, marker-2 still), and vision (MarkerDetector with the true
camera's Brown-Conrady part, then solve_square) measures every frame. Printed per
configuration and as the median over configurations: the 1-sigma spread over the frames of
marker-1's measured position (camera x, y, depth; the paper's camera: 0.06 / 0.06 /
0.13 mm), the spread of vision's error against each frame's true pose (what vision adds to
the vibration), the depth and tilt, the fitted edge blur, and the corner routes (edge /
fallback) of both markers.

``--lens``: what the best fit of vision's models leaves of the true lens (px).
``--timing``: render time per frame of the lab optics with the vibration against the clean
world's (alternated, same poses, the scene rendered every frame in both; ratio), at
``--scale``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib.tables.posetable import PoseTable  # noqa: E402
from synthetic_images import render as R  # noqa: E402
from synthetic_images.dataset import world_render_defaults  # noqa: E402
from synthetic_images.imperfections import PAPER_VIBRATION  # noqa: E402
from synthetic_images.lens import model_fit_residual_px  # noqa: E402
from synthetic_images.visibility import visible_pool  # noqa: E402
from synthetic_images.world import default_world  # noqa: E402
from vision.camera import Camera  # noqa: E402
from vision.detect import DetectorSettings, MarkerDetector  # noqa: E402
from vision.pose import solve_square  # noqa: E402


def frame(cam, markers, poses, m1, rng, settings):
    """One picture as dataset.py renders it (marker-1 vibrates) and marker-1's true pose."""
    T = dict(poses)
    T[m1] = R.jitter_pose(poses[m1], rng, settings)
    d = R.exposure_motion(rng, settings)
    scene = R.render_scene(cam, markers, T, settings, {} if d is None else {m1: d})
    return R.expose(cam, scene, rng, settings), T[m1]


def measure(cam, world, settings, n_configs: int, n_frames: int, seed: int = 7):
    """Per configuration: (depth, tilt, spread (3,), vision error spread (3,), blur, routes)."""
    plain = Camera.from_dict(cam.to_dict())  # vision gets the lens's Brown-Conrady part
    det = MarkerDetector(plain, world.markers, DetectorSettings())
    m1 = world.markers.by_role("marker-1")
    q = visible_pool(world, n_configs, rng=seed)
    table = PoseTable(tuple(f"c{i}" for i in range(len(q))), np.arange(1, len(q) + 1), q)
    all_poses = world.marker_poses(table)
    geo = world.view_geometry(all_poses[m1.id], m1.size_mm)
    rng = np.random.default_rng(seed)
    rows = []
    for c in range(len(q)):
        poses = {k: v[c] for k, v in all_poses.items()}
        meas, err, blur, routes = [], [], [], Counter()
        for _ in range(n_frames):
            img, T_true = frame(cam, world.markers, poses, m1.id, rng, settings)
            obs = det.detect(img).observations
            routes.update(o.route for o in obs.values())
            o = obs.get(m1.id)
            if o is None:
                routes["marker-1 lost"] += 1
                continue
            T = solve_square(plain, o.corners_ideal, m1.size_mm, o.cov_ideal).T_c_m
            meas.append(T[:3, 3])
            err.append(T[:3, 3] - T_true[:3, 3])
            blur.append(o.blur_px)
        if len(meas) < 3:
            rows.append(None)
            continue
        rows.append((geo["depth_mm"][c], geo["tilt_deg"][c], np.std(meas, axis=0, ddof=1),
                     np.std(err, axis=0, ddof=1), float(np.nanmean(blur)), routes))
    return rows


def report(rows, world_kind: str, scale: float, n_frames: int) -> None:
    print(f"{world_kind} world, scale {scale}, {n_frames} frames per configuration "
          f"(load average {os.getloadavg()[0]:.2f})")
    print(f"{'depth':>6} {'tilt':>5} | {'spread x, y, depth (mm, 1 sigma)':^28} | "
          f"{'vision error spread (um)':^26} | blur px | routes")
    good = [r for r in rows if r is not None]
    for r in good:
        z, t, s, e, b, routes = r
        print(f"{z:6.0f} {t:5.1f} | {s[0]:8.3f} {s[1]:8.3f} {s[2]:8.3f}   | "
              f"{e[0] * 1e3:7.1f} {e[1] * 1e3:7.1f} {e[2] * 1e3:8.1f}  | {b:6.2f}  | "
              + ", ".join(f"{k} {v}" for k, v in sorted(routes.items())))
    S = np.array([r[2] for r in good])
    E = np.array([r[3] for r in good])
    tot = Counter()
    for r in good:
        tot.update(r[5])
    print(f"median over {len(good)} configurations: spread {np.median(S[:, 0]):.3f} / "
          f"{np.median(S[:, 1]):.3f} / {np.median(S[:, 2]):.3f} mm (paper 0.06 / 0.06 / 0.13); "
          f"vision's own {np.median(E[:, 0]) * 1e3:.1f} / {np.median(E[:, 1]) * 1e3:.1f} / "
          f"{np.median(E[:, 2]) * 1e3:.1f} um; routes {dict(tot)}; "
          f"{sum(r is None for r in rows)} configurations without marker-1")


def timing(cam, world, n: int) -> None:
    """Render time per frame (scene + exposure), this world's optics against the clean
    world's, alternated."""
    lab = R.RenderSettings(**{**world_render_defaults("lab"), **PAPER_VIBRATION})
    clean = R.RenderSettings()
    m1 = world.markers.by_role("marker-1").id
    q = visible_pool(world, 1, rng=3)
    poses = {k: v[0] for k, v in world.marker_poses(PoseTable(("b",), [1], q)).items()}
    rng = np.random.default_rng(0)
    t = {"lab": [], "clean": []}
    for s in (lab, clean):
        frame(cam, world.markers, poses, m1, rng, s)  # warm the caches
    for _ in range(n):
        for name, s in (("lab", lab), ("clean", clean)):
            t0 = time.perf_counter()
            frame(cam, world.markers, poses, m1, rng, s)
            t[name].append(time.perf_counter() - t0)
    a, b = statistics.median(t["lab"]), statistics.median(t["clean"])
    print(f"render per frame ({cam.width} px, scene + exposure, jittered every frame in both): "
          f"lab optics {a * 1e3:.0f} ms, clean {b * 1e3:.0f} ms, ratio {a / b:.2f}")


def main(argv=None) -> None:
    import cv2

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--configs", type=int, default=8)
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--world", choices=("lab", "clean"), default="lab")
    ap.add_argument("--lens", action="store_true")
    ap.add_argument("--timing", action="store_true")
    ap.add_argument("--still", action="store_true",
                    help="without imperfections.PAPER_VIBRATION (vision's own spread only)")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    world = default_world(0, kind=args.world)
    cam = world.camera if args.scale == 1 else R.scaled_camera(world.camera, args.scale)
    if args.lens:
        for name, n in (("brown", 5), ("rational", 8), ("rational+thin-prism", 12)):
            r = model_fit_residual_px(cam, n)
            print(f"best fit {name:>20}: residual RMS {r['rms_px']:.4f} px, at the image "
                  f"corners {r['corner_px']:.4f} px, max {r['max_px']:.4f} px")
    if args.timing:
        timing(cam, world, args.frames)
        return
    still = {"jitter_pos_mm": 0.0, "jitter_rot_rad": 0.0, "motion_mm": 0.0}
    settings = R.RenderSettings(**{**world_render_defaults(args.world),
                                   **(still if args.still else PAPER_VIBRATION)})
    report(measure(cam, world, settings, args.configs, args.frames), args.world, args.scale,
           args.frames)


if __name__ == "__main__":
    main()
