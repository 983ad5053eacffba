"""Vision benchmark: throughput against the PNG read floor, and pose accuracy against
rendered ground truth (ours vs plain cv2.aruco SUBPIX vs the corner-noise prediction).

    python benchmarks/bench_vision.py            # full run (a few minutes on 2 cores)
    python benchmarks/bench_vision.py --quick    # fewer frames and poses

Throughput: full 5120 x 5120 8-bit PNG frames with both markers are written to a temporary
folder (several configurations); the read floor (``cv2.imread`` of every frame, the same
worker count, a process pool started the same way, one configuration per task) and
``vision.folder.process_images`` run in the same session, so load from other processes
cancels in the ratio (mostly: on a busy machine repeat the run).

Accuracy: ROI renders at full resolution (noise, 8 bit, blur 1 px, vignetting 0.3), per pose
N frames, corners with the settings ``elastocal vision`` uses by default; for each method
the bias of the N-frame pose (mean corners, solved once) and the single-frame spread, in
the camera frame (X, Y lateral, Z depth; rotation as the RMS of the three rotation-vector
components), and the single-frame spread predicted from the corner covariance through the
PnP Jacobian ("pred/actual": RMS over the six components of predicted / measured sigma).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib.utils import se3  # noqa: E402
from synthetic_images.render import RenderSettings, marker_corners_px, render_frame, render_roi  # noqa: E402
from vision.average import FrameCorners, average_marker  # noqa: E402
from vision.camera import paper_camera  # noqa: E402
from vision.corners import refine_corners  # noqa: E402
from vision.detect import DetectorSettings, MarkerDetector  # noqa: E402
from vision.folder import process_images  # noqa: E402
from vision.markers import default_markers  # noqa: E402
from vision.pose import solve_square  # noqa: E402

CAM = paper_camera()
MK = default_markers()


def _pose(tilt_deg, dist, x=25.0, y=-20.0, spin=0.35):
    return se3.make_T(se3.rot_z(spin) @ se3.rot_x(np.pi + np.radians(tilt_deg)), [x, y, dist])


def _read_folder(folder: str) -> int:
    import cv2

    n = 0
    for p in sorted(Path(folder).glob("*.png")):
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        n += img is not None
    return n


def _render_config(args) -> None:
    from synthetic_images.render import write_png

    root, c, n_frames = args
    rng = np.random.default_rng(c)
    d = Path(root) / f"c{c:03d}"
    d.mkdir()
    T1 = _pose(rng.uniform(0, 50), rng.uniform(300, 600), rng.uniform(-80, 80),
               rng.uniform(-80, 80), rng.uniform(-np.pi, np.pi))
    T2 = _pose(15.0, 600.0, -180.0, 150.0, 0.1)
    for f in range(n_frames):
        write_png(d / f"{f:03d}.png", render_frame(CAM, MK, {1: T1, 2: T2}, rng))


def throughput(n_configs: int, n_frames: int, workers: int, repeats: int = 3) -> None:
    with tempfile.TemporaryDirectory(prefix="bench_vision_") as tmp:
        root = Path(tmp)
        t0 = time.perf_counter()
        # rendered in worker processes: this process stays small, so the timed pools fork
        # from a lean parent (a big parent heap costs copy-on-write faults in the children)
        with ProcessPoolExecutor(workers) as ex:
            list(ex.map(_render_config, [(root, c, n_frames) for c in range(n_configs)]))
        print(f"wrote {n_configs * n_frames} frames in {time.perf_counter() - t0:.1f} s")
        folders = sorted(str(p) for p in root.iterdir())
        frames = n_configs * n_frames
        # the floor is timed like process_images: pool start-up included, one folder a task;
        # the two alternate `repeats` times and the best of each counts (load from other
        # processes only ever slows a run down)
        t_read, t_vis = [], []
        for _ in range(repeats):
            t = time.perf_counter()
            with ProcessPoolExecutor(workers) as ex:
                assert sum(ex.map(_read_folder, folders)) == frames
            t_read.append(time.perf_counter() - t)
            t = time.perf_counter()
            res = process_images(root, CAM, MK, None, DetectorSettings(), workers, progress=False)
            t_vis.append(time.perf_counter() - t)
            assert all(c.usable for c in res.configs)
        print("  runs (s): read " + ", ".join(f"{x:.2f}" for x in t_read)
              + "; vision " + ", ".join(f"{x:.2f}" for x in t_vis))
        t_read, t_vis = min(t_read), min(t_vis)
        # single-process split of the per-frame cost
        import cv2

        p = sorted(Path(folders[0]).glob("*.png"))[0]
        t = time.perf_counter()
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        t_one_read = time.perf_counter() - t
        det = MarkerDetector(CAM, MK)
        det.detect(img)
        t = time.perf_counter()
        for _ in range(5):
            det.coarse(img)
        t_coarse = (time.perf_counter() - t) / 5
        t = time.perf_counter()
        for _ in range(5):
            det.detect(img)
        t_det = (time.perf_counter() - t) / 5
    r_read, r_vis = frames / t_read, frames / t_vis
    print(f"\nthroughput, {frames} frames 5120x5120 8-bit PNG, {workers} workers:")
    print(f"  PNG read only (I/O floor): {r_read:6.2f} frames/s")
    print(f"  elastocal vision:          {r_vis:6.2f} frames/s   ratio {r_vis / r_read:.2f} "
          "(goal >= 0.8)")
    print(f"  one frame, one process: read {t_one_read * 1e3:.0f} ms, coarse detection "
          f"{t_coarse * 1e3:.1f} ms, detection + refinement of 2 markers {t_det * 1e3:.1f} ms")


def _frames(T, n, rng, st):
    for _ in range(n):
        roi, (u0, v0) = render_roi(CAM, MK, {1: T}, rng, st)
        img = np.zeros((CAM.height, CAM.width), roi.dtype)
        img[v0:v0 + roi.shape[0], u0:u0 + roi.shape[1]] = roi
        yield img


def _dev(T, T_ref):
    return np.concatenate([T[:3, 3] - T_ref[:3, 3], se3.log_so3(T[:3, :3] @ T_ref[:3, :3].T)])


def accuracy(poses, n_frames: int, subpix_frames: int) -> None:
    st = RenderSettings()
    rng = np.random.default_rng(1)
    det = MarkerDetector(CAM, MK, DetectorSettings(refine="subpix"))
    hdr = (f"{'pose':>18} {'method':>8} | {'N-frame bias (um)':^26} | "
           f"{'1-frame sigma (um, urad)':^32} | pred/actual")
    print(f"\naccuracy, 50 mm ArUco, blur 1 px, 8-bit noise, N = {n_frames} frames "
          f"(SUBPIX: {subpix_frames}); X, Y lateral, Z depth, R rotation (RMS of 3 axes)")
    print(hdr)
    print("-" * len(hdr))
    for dist, tilt in poses:
        T = _pose(tilt, dist)
        gt = marker_corners_px(CAM, T, 50.0)
        ours, sub, pred = [], [], []
        for i, img in enumerate(_frames(T, n_frames, rng, st)):
            coarse = gt + rng.normal(scale=2.0, size=gt.shape)
            r = refine_corners(img, CAM, coarse, column_step=DetectorSettings().column_step)
            ours.append(FrameCorners(f"{i}", r.corners_ideal, r.cov_ideal))
            pred.append(solve_square(CAM, r.corners_ideal, 50.0, r.cov_ideal).best.std)
            if i < subpix_frames:
                sub.append(CAM.undistort_pixels(det._opencv_refine(img, coarse, 1, "subpix")))
        av = average_marker(CAM, 50.0, ours)
        single = np.array([_dev(P, T) for P in av.frame_poses])
        pr = np.mean(pred, axis=0)
        rows = [("ours", _dev(av.T_c_m, T), single.std(axis=0, ddof=1), pr)]
        if sub:
            sq = solve_square(CAM, np.mean(sub, axis=0), 50.0)
            ss = np.array([_dev(solve_square(CAM, s, 50.0).T_c_m, T) for s in sub])
            rows.append(("subpix", _dev(sq.T_c_m, T), ss.std(axis=0, ddof=1), None))
        for name, b, s, p in rows:
            rot_b = np.sqrt(np.mean(b[3:] ** 2)) * 1e6
            rot_s = np.sqrt(np.mean(s[3:] ** 2)) * 1e6
            txt = (f"{dist:5.0f} mm {tilt:4.0f} deg {name:>8} | "
                   f"{b[0] * 1e3:+6.2f} {b[1] * 1e3:+6.2f} {b[2] * 1e3:+7.2f} R{rot_b:5.1f} | "
                   f"{s[0] * 1e3:6.2f} {s[1] * 1e3:6.2f} {s[2] * 1e3:7.2f} R{rot_s:6.1f} |")
            if p is not None:
                ratio = np.sqrt(np.mean((p / s) ** 2))
                txt += f" {ratio:5.2f} (pred Z {p[2] * 1e3:.2f} um)"
            print(txt)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--skip-throughput", action="store_true")
    ap.add_argument("--skip-accuracy", action="store_true")
    a = ap.parse_args()
    if not a.skip_throughput:
        throughput(4 if a.quick else 8, 5 if a.quick else 10, a.workers)
    if not a.skip_accuracy:
        poses = [(400.0, 30.0)] if a.quick else [(400.0, 0.0), (400.0, 30.0), (400.0, 50.0),
                                                  (300.0, 50.0), (600.0, 50.0), (600.0, 0.0)]
        accuracy(poses, 20 if a.quick else 50, 10 if a.quick else 20)


if __name__ == "__main__":
    main()
