"""Intrinsics accuracy on independent renders: ours vs OpenCV (CharucoDetector +
calibrateCameraExtended) on the same images.

    python benchmarks/bench_intrinsics.py               # 20 seeds x 20 frames, 5120 x 5120
    python benchmarks/bench_intrinsics.py --seeds 3     # fewer seeds
    python benchmarks/bench_intrinsics.py --scale 0.25  # 1280 x 1280 stand-in (fast)
    python benchmarks/bench_intrinsics.py --scale 0.25 --trefoil 2e-5,4e-5  # a lens beyond the model
    python benchmarks/bench_intrinsics.py --reach-corners --seeds 4 --scale 0.25  # issue 19.5's renders

Per seed: 20 frames of a 14 x 10 ChArUco board (28 mm squares, 20 mm DICT_5X5_100
markers) at 250-600 mm, tilts up to 40 deg, blur sigma 0.6-1.2 px, 8-bit with shot and
read noise, rendered by synthetic_images/board_render.py (its own lens inversion and
geometry) through a true Brown-Conrady camera. Printed: per parameter, error / predicted
sigma (max over seeds, and whether all are within 3 sigma) and the Monte Carlo spread over
seeds / mean predicted sigma (target within 1.5x), with the reported sigmas (the lens's
misfit to the model included when vision/misfit.py finds one) and the noise-only ones; the
maximum over the image of the projection difference to the true camera (target < 0.05 px)
for ours and OpenCV, and ours over the reported projection map; and corner
errors against the renderer's exact corners (ours, our cv2.cornerSubPix stage, OpenCV's
CharucoDetector). Corners of each seed are cached in --cache (frames are not kept).

``--reach-corners``: the pose plan of issue 19.5's independent renders -- 8 corner frames,
each with an inner corner 50-130 px (x scale) from an image corner and the board running
past it (elastocal/worlds/reach_corners_world.py), the others as the default plan.
Printed besides: the distance of the nearest *detected* corner to each image corner, the
projection difference after the best rotation (the rotation of the rays that minimises the
RMS difference over the grid, as mrcal's comparison), and OpenCV's error over our map.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from elastocal.worlds.reach_corners_world import IMAGE_CORNERS, reach_corner_poses  # noqa: E402
from synthetic_images import board_render as br  # noqa: E402
from synthetic_images.lens import LensField, undistort_pixels, with_lens_field  # noqa: E402
from vision.board import Board  # noqa: E402
from vision.bundle import MODELS  # noqa: E402
from vision.camera import Camera  # noqa: E402

BOARD = Board.from_dict({"type": "charuco", "squares_x": 14, "squares_y": 10, "square_mm": 28.0,
                         "marker_mm": 20.0, "dictionary": "DICT_5X5_100"})


def true_camera(scale: float, trefoil=(0.0, 0.0)) -> Camera:
    """The paper's sensor and lens with a realistic decentred Brown-Conrady distortion, and
    optionally the lab world's beyond-model trefoil (synthetic_images/lens.py)."""
    cam = Camera(5120, 5120, 6384.0, 6386.0, 2562.7, 2554.9,
                 (-0.075, 0.045, 0.0002, -0.00015, 0.0), 2.5, 15.96)
    cam = cam if scale == 1.0 else cam.scaled(scale)
    return with_lens_field(cam, LensField(tuple(trefoil))) if any(trefoil) else cam


def seed_corners(args) -> dict:
    """Render one seed's frames and detect/refine their corners (ours and OpenCV's)."""
    import cv2

    from vision.intrinsics import frame_corners

    seed, scale, n_frames, cache, trefoil, reach = args
    tag = ("" if not any(trefoil) else f"_t{trefoil[0]:g},{trefoil[1]:g}") + ("_reach" if reach else "")
    path = Path(cache) / f"seed{seed:03d}_s{scale:g}_n{n_frames}{tag}.npz"
    if path.is_file():
        return dict(np.load(path, allow_pickle=True))["d"].item()
    cam = true_camera(scale, trefoil)
    rng = np.random.default_rng(seed)
    det = cv2.aruco.CharucoDetector(BOARD.cv_board())
    frames = []
    t_render = t_ours = t_cv = 0.0
    poses = (reach_corner_poses(cam, BOARD, n_frames, rng) if reach
             else br.board_poses(cam, BOARD, n_frames, (250.0, 600.0), rng))
    for i, T in enumerate(poses):
        t = time.perf_counter()
        img = br.render_board_image(cam, BOARD, T, rng)
        t_render += time.perf_counter() - t
        t = time.perf_counter()
        fc = frame_corners(f"{i:03d}", img.astype(np.float32), BOARD)
        t_ours += time.perf_counter() - t
        t = time.perf_counter()
        cc, ci, _, _ = det.detectBoard(img)
        t_cv += time.perf_counter() - t
        ids, uv = br.true_corners(cam, BOARD, T)
        frames.append({"true_ids": ids, "true_uv": uv,
                       "ids": None if fc is None else fc.ids, "uv": None if fc is None else fc.uv,
                       "uv_subpix": None if fc is None else fc.uv_subpix,
                       "cv_ids": None if ci is None else ci.ravel(),
                       "cv_uv": None if cc is None else cc.reshape(-1, 2).astype(float)})
    d = {"frames": frames, "times": (t_render, t_ours, t_cv)}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
    np.savez(tmp, d=np.array(d, dtype=object))
    os.replace(tmp, path)
    return d


def projection_difference_map(est: Camera, true: Camera, n: int = 41) -> np.ndarray:
    """|estimated projection of the true ray - pixel| (n, n) px over an n x n pixel grid
    (the true lens's own inversion, its beyond-model field included)."""
    u, v = np.meshgrid(np.linspace(0, true.width - 1, n), np.linspace(0, true.height - 1, n))
    x, y = undistort_pixels(true, u, v)
    uv = est.project(np.stack([x, y, np.ones_like(x)], -1))
    return np.linalg.norm(uv - np.stack([u, v], -1), axis=-1)


def rotated_difference_map(est: Camera, true: Camera, n: int = 41) -> np.ndarray:
    """As :func:`projection_difference_map` after the rotation of the true rays that
    minimises the RMS difference over the grid (a small camera rotation absorbs that part
    of an intrinsics error, as in mrcal's comparison of two models)."""
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    u, v = np.meshgrid(np.linspace(0, true.width - 1, n), np.linspace(0, true.height - 1, n))
    x, y = undistort_pixels(true, u, v)
    P = np.stack([x, y, np.ones_like(x)], -1).reshape(-1, 3)
    uv0 = np.stack([u, v], -1).reshape(-1, 2)

    def diff(r):
        return (est.project(P @ Rotation.from_rotvec(r).as_matrix().T) - uv0).ravel()

    r = least_squares(diff, np.zeros(3), x_scale=1e-5).x
    return np.linalg.norm(diff(r).reshape(-1, 2), axis=1).reshape(u.shape)


def nearest_to_image_corners(frames, cam: Camera, key_ids="ids") -> np.ndarray:
    """Per image corner (4,) px: the distance of the nearest corner that the detector kept
    (the renderer's exact position of that corner), over all frames."""
    q = np.array(IMAGE_CORNERS, float) * [cam.width - 1, cam.height - 1]
    best = np.full(4, np.inf)
    for f in frames:
        if f[key_ids] is None:
            continue
        t = dict(zip(f["true_ids"], f["true_uv"]))
        uv = np.array([t[i] for i in f[key_ids] if i in t]).reshape(-1, 2)
        if len(uv):
            best = np.minimum(best, np.linalg.norm(uv[None] - q[:, None], axis=2).min(axis=1))
    return best


def projection_difference_px(est: Camera, true: Camera, n: int = 41) -> float:
    """Max over an n x n pixel grid of |estimated projection of the true ray - pixel|."""
    return float(projection_difference_map(est, true, n).max())


def calibrate_seed(d: dict, cam: Camera, model: str):
    import cv2

    from vision.intrinsics import FrameCorners, calibrate_from_corners

    fcs = [FrameCorners(f"{i:03d}", f["ids"], f["uv_subpix"], f["uv"], len(f["ids"]))
           for i, f in enumerate(d["frames"]) if f["ids"] is not None]
    ours = calibrate_from_corners(fcs, BOARD, (cam.width, cam.height), model)
    P = BOARD.corners_mm()
    obj = [P[f["cv_ids"]].astype(np.float32) for f in d["frames"] if f["cv_ids"] is not None
           and len(f["cv_ids"]) >= 8]
    img = [f["cv_uv"].astype(np.float32).reshape(-1, 1, 2) for f in d["frames"]
           if f["cv_ids"] is not None and len(f["cv_ids"]) >= 8]
    rms, K, dist, *_ = cv2.calibrateCameraExtended(obj, img, (cam.width, cam.height), None, None)
    cv_cam = Camera(cam.width, cam.height, K[0, 0], K[1, 1], K[0, 2], K[1, 2],
                    tuple(dist.ravel()[:5]))
    return ours, cv_cam


def corner_errors(frames, key_ids, key_uv) -> np.ndarray:
    out = []
    for f in frames:
        if f[key_ids] is None:
            continue
        t = dict(zip(f["true_ids"], f["true_uv"]))
        out += [f[key_uv][k] - t[i] for k, i in enumerate(f[key_ids]) if i in t]
    return np.array(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--model", default="brown", choices=list(MODELS))
    ap.add_argument("--cache", default="/tmp/elastocal-bench-intrinsics")
    ap.add_argument("--reach-corners", action="store_true", help="the pose plan of issue 19.5's "
                    "renders: 8 frames with an inner corner 50-130 px (x scale) from an image corner")
    ap.add_argument("--trefoil", default="0,0", help="the true lens's beyond-model trefoil a,b "
                    "(synthetic_images/lens.py; the lab world's is about 1e-5,2e-5)")
    a = ap.parse_args(argv)
    trefoil = tuple(float(v) for v in a.trefoil.split(","))
    cam = true_camera(a.scale, trefoil)
    t0 = time.perf_counter()
    jobs = [(s, a.scale, a.frames, a.cache, trefoil, a.reach_corners) for s in range(a.seeds)]
    with mp.get_context("fork").Pool(a.workers) as pool:
        data = pool.map(seed_corners, jobs, chunksize=1)
    t_corners = time.perf_counter() - t0
    truth = np.array([cam.fx, cam.fy, cam.cx, cam.cy, *cam.dist][:4 + MODELS[a.model]])
    est, sig, sig_noise, n_misfit = [], [], [], 0
    fig = {k: [] for k in ("ours", "ours_rot", "ours_ratio", "cv", "cv_rot", "cv_ratio", "near", "cv_near")}
    for d in data:
        ours, cv_cam = calibrate_seed(d, cam, a.model)
        est.append(ours.bundle.params)
        sig.append([ours.std[k] for k in ours.bundle.names])
        sig_noise.append(np.sqrt(np.diag(ours.bundle.cov)))
        n = len(ours.uncertainty[0])
        for key, c in (("ours", ours.camera), ("cv", cv_cam)):
            dm = projection_difference_map(c, cam, n)
            fig[key].append(float(dm.max()))
            fig[key + "_rot"].append(float(rotated_difference_map(c, cam, n).max()))
            fig[key + "_ratio"].append(float((dm / ours.uncertainty[2]).max()))
        fig["near"].append(nearest_to_image_corners(d["frames"], cam))
        fig["cv_near"].append(nearest_to_image_corners(d["frames"], cam, "cv_ids"))
        n_misfit += bool(ours.misfit is not None and ours.misfit.significant)
    est, sig, sig_noise = np.array(est), np.array(sig), np.array(sig_noise)
    names = ours.bundle.names
    print(f"{a.seeds} seeds x {a.frames} frames, {cam.width} x {cam.height}, model {a.model}; "
          f"rendering + corners {t_corners:.0f} s ({a.workers} workers)")
    times = np.array([d["times"] for d in data]).sum(axis=0) / (a.seeds * a.frames)
    print(f"per frame: render {times[0]:.2f} s, ours (detect + subpix + X-corner) {times[1]:.2f} s, "
          f"OpenCV detectBoard {times[2]:.2f} s")
    print(f"model misfit declared (vision/misfit.py) in {n_misfit} of {a.seeds} seeds; "
          f"trefoil {trefoil}")
    print(f"\n{'param':6s} {'truth':>12s} {'max|err|/sig':>13s} {'within 3 sig':>13s} "
          f"{'MC spread/sig':>14s} {'noise-only: max|err|/sig':>25s}")
    for k, n in enumerate(names):
        z = (est[:, k] - truth[k]) / sig[:, k]
        z0 = (est[:, k] - truth[k]) / sig_noise[:, k]
        spread = est[:, k].std(ddof=1) / sig[:, k].mean() if a.seeds > 2 else float("nan")
        print(f"{n:6s} {truth[k]:12.6g} {np.abs(z).max():13.2f} {str(bool(np.all(np.abs(z) < 3))):>13s} "
              f"{spread:14.2f} {np.abs(z0).max():25.2f}")
    near, cv_near = np.array(fig["near"]) * 5120 / cam.width, np.array(fig["cv_near"]) * 5120 / cam.width
    print(f"\nnearest detected inner corner to the image corners (full-res px, per image corner "
          f"min..max over seeds): ours {near.min(0).round(0)}..{near.max(0).round(0)}, "
          f"OpenCV {cv_near.min(0).round(0)}..{cv_near.max(0).round(0)}")
    print("\nmax projection difference over the image vs the true camera (px); raw, after the best "
          "rotation, and over our reported projection map (max over the grid of |err| / sigma):")
    for label, k in (("ours", "ours"), ("OpenCV", "cv")):
        print(f"  {label:7s} raw median {np.median(fig[k]):.4f} max {np.max(fig[k]):.4f} (target <= 0.05); "
              f"rotated median {np.median(fig[k + '_rot']):.4f} max {np.max(fig[k + '_rot']):.4f}; "
              f"over our map median {np.median(fig[k + '_ratio']):.2f} max {np.max(fig[k + '_ratio']):.2f}"
              + (" (target < 2)" if k == "ours" else ""))
    print("\ncorner error vs the renderer's exact corners (px): mean x, mean y, RMS per axis, n")
    for label, ki, ku in (("ours (X-corner fit)", "ids", "uv"), ("our cv2.cornerSubPix", "ids", "uv_subpix"),
                          ("OpenCV CharucoDetector", "cv_ids", "cv_uv")):
        e = np.vstack([corner_errors(d["frames"], ki, ku) for d in data])
        print(f"  {label:24s} {e[:, 0].mean():+.4f} {e[:, 1].mean():+.4f} "
              f"{np.sqrt((e ** 2).mean()):.4f} {len(e)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
