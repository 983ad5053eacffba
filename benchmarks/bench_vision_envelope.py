"""Vision at the edges of its envelope: per tilt / distance / border case, the corner route
the detector takes, its pose error against the truth (depth, lateral) and its own sigma,
next to plain OpenCV on the same frames (``CORNER_REFINE_SUBPIX``; ``CORNER_REFINE_APRILTAG``
with the -0.5 px convention shift; the same with vision's measured bias correction).

Frames come from the independent renderer (synthetic_images/board_render.py: its own lens
inversion and exact edge coverage, Gaussian PSF 1 px, shot + read noise, 8 bit), 50 mm
DICT_4X4_50 markers, the paper's 5120 x 5120 camera, one marker per frame.

    python benchmarks/bench_vision_envelope.py               # 4 frames per case
    python benchmarks/bench_vision_envelope.py --quick       # 2 frames per case
    python benchmarks/bench_vision_envelope.py --apriltag-bias   # fit APRILTAG's bias

Columns: ``route`` (edge / apriltag-fallback / dropped, counts over the frames),
``dz``/``dxy`` RMS over the frames of the depth and lateral error (um), ``sz`` mean own
depth sigma (um), ``z rms`` the RMS of error / own sigma over the six pose components and
the frames (about 1 when the sigma is honest), ``worst`` the largest |error| / own sigma
(an ``ok`` pose should stay within 3), then the OpenCV baselines' RMS depth error.
The last lines give the depth RMS over the ordinary views (300-600 mm, <= 50 deg).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib.utils import se3  # noqa: E402
from synthetic_images.board_render import (  # noqa: E402
    BoardRenderSettings,
    marker_corners_true,
    marker_view_pose,
    render_marker_frame,
)
from vision.camera import paper_camera  # noqa: E402
from vision.detect import MarkerDetector, apriltag_corrected  # noqa: E402
from vision.markers import MarkerDef, MarkerSet  # noqa: E402
from vision.pose import solve_square  # noqa: E402

CAM = paper_camera()
MK = MarkerSet("aruco", "DICT_4X4_50", (MarkerDef("marker-1", 1, 50.0),))

# name, view deg, distance mm, u, v, tilt axis deg, roll deg (or a border gap: see _cases)
TILTS = [(0, 300), (30, 400), (50, 400), (50, 600), (0, 600), (50, 716), (62, 716),
         (64, 716), (66, 716), (68, 720), (70, 720)]
BORDERS = [(24, 0, 400), (12, 0, 400), (12, 40, 700), (6, 0, 700), (3, 0, 400)]


def _border_pose(gap_px, view, dist):
    u = 600.0
    for _ in range(5):
        T = marker_view_pose(CAM, view, dist, u, 2560, 0.0, 0.0)
        u += gap_px - marker_corners_true(CAM, T, 50.0)[:, 0].min()
    return T


def _cases():
    """(label, ordinary?, [poses]) -- two image positions and tilt axes per tilt case (one
    with acute image corners), the border cases at the left image border."""
    out = []
    for view, dist in TILTS:
        poses = [marker_view_pose(CAM, view, dist, 1300, 3900, 45.0, 0.0),
                 marker_view_pose(CAM, view, dist, 3400, 2300, 10.0, 20.0)]
        out.append((f"{dist:4d} mm {view:2d} deg", dist <= 600 and view <= 50, poses))
    for gap, view, dist in BORDERS:
        out.append((f"border {gap:2d} px {dist} mm {view} deg", False,
                    [_border_pose(gap, view, dist)] * 2))
    return out


def _errors(corners_ideal, cov, T):
    sq = solve_square(CAM, corners_ideal, 50.0, cov)
    d = np.concatenate([sq.T_c_m[:3, 3] - T[:3, 3], se3.log_so3(sq.T_c_m[:3, :3] @ T[:3, :3].T)])
    return d, sq.best.std


def _ideal(px):
    return CAM.undistort_pixels(px)


def run(n_frames: int) -> None:
    det = MarkerDetector(CAM, MK)
    st = BoardRenderSettings()
    rng = np.random.default_rng(0)
    print(f"{'case':28s} {'route':22s} {'dz um':>8s} {'dxy um':>7s} {'sz um':>7s} {'z rms':>6s}"
          f" {'worst':>6s}"
          f" | {'SUBPIX dz':>9s} {'APRIL dz':>8s} {'APRIL+corr dz':>13s}")
    ordinary = {"edge": [], "subpix": [], "april": [], "april_corr": []}
    for label, is_ordinary, poses in _cases():
        routes, dz, dxy, sz, zs = {}, [], [], [], []
        base = {"subpix": [], "april": [], "april_corr": []}
        for f in range(n_frames):
            T = poses[f % len(poses)]
            img, _ = render_marker_frame(CAM, "DICT_4X4_50", 1, 50.0, T, rng, st, 1.0,
                                         supersampling=1)
            fd = det.detect(img)
            ob = fd.observations.get(1)
            route = ob.route if ob is not None else ("dropped" if 1 in fd.failed else "unseen")
            routes[route] = routes.get(route, 0) + 1
            if ob is not None:
                d, std = _errors(ob.corners_ideal, ob.cov_ideal, T)
                dz.append(d[2])
                dxy.append(np.hypot(d[0], d[1]))
                sz.append(std[2])
                zs.append(d / std)
                if is_ordinary and ob.route == "edge":
                    ordinary["edge"].append(d[2])
            gt = marker_corners_true(CAM, T, 50.0)
            for key, method in (("subpix", "subpix"), ("april", "apriltag")):
                try:
                    px = det._opencv_refine(img, gt, 1, method)
                except ValueError:
                    continue
                if key == "april":
                    z = _errors(_ideal(px - 0.5), None, T)[0][2]
                    zc = _errors(_ideal(apriltag_corrected(px)), None, T)[0][2]
                    base["april_corr"].append(zc)
                    if is_ordinary:
                        ordinary["april_corr"].append(zc)
                else:
                    z = _errors(_ideal(px), None, T)[0][2]
                base[key].append(z)
                if is_ordinary:
                    ordinary[key].append(z)

        def rms_um(v):
            return f"{np.sqrt(np.mean(np.square(v))) * 1e3:.1f}" if len(v) else "-"

        rt = ",".join(f"{k}x{v}" for k, v in routes.items())
        print(f"{label:28s} {rt:22s} {rms_um(dz):>8s} {rms_um(dxy):>7s} "
              f"{(np.mean(sz) * 1e3 if sz else np.nan):7.1f} "
              f"{(np.sqrt(np.mean(np.square(zs))) if zs else np.nan):6.2f} "
              f"{(np.max(np.abs(zs)) if zs else np.nan):6.2f} | "
              f"{rms_um(base['subpix']):>9s} {rms_um(base['april']):>8s} "
              f"{rms_um(base['april_corr']):>13s}", flush=True)
    print("ordinary views (300-600 mm, <= 50 deg), depth RMS um: "
          + ", ".join(f"{k} {np.sqrt(np.mean(np.square(v))) * 1e3:.2f}"
                      for k, v in ordinary.items() if v))


def apriltag_bias(n_per_view: int) -> None:
    """Fit ``APRILTAG_OFFSET_PX`` and ``APRILTAG_OUTWARD_PX`` (vision/detect.py): corners
    minus 0.5 px minus the truth = offset + outward * (unit vector from the centre)."""
    det = MarkerDetector(CAM, MK)
    rng = np.random.default_rng(1)
    rows, rhs = [], []
    for view, dist, axis in ((0, 400, 0), (30, 400, 20), (50, 600, 45), (63, 716, 45),
                             (63, 716, 0), (68, 716, 20), (40, 300, 10)):
        T = marker_view_pose(CAM, view, dist, 2900, 2100, axis, 15.0)
        gt = marker_corners_true(CAM, T, 50.0)
        u = (gt - gt.mean(axis=0)) / np.linalg.norm(gt - gt.mean(axis=0), axis=1)[:, None]
        for _ in range(n_per_view):
            img, _ = render_marker_frame(CAM, "DICT_4X4_50", 1, 50.0, T, rng,
                                         BoardRenderSettings(), rng.uniform(0.6, 1.5),
                                         supersampling=1)
            e = det._opencv_refine(img, gt, 1, "apriltag") - 0.5 - gt
            for k in range(4):
                rows += [[1.0, 0.0, u[k, 0]], [0.0, 1.0, u[k, 1]]]
                rhs += [e[k, 0], e[k, 1]]
    A, b = np.array(rows), np.array(rhs)
    x, *_ = np.linalg.lstsq(A, b, rcond=None)
    print(f"APRILTAG after -0.5 px: offset ({x[0]:+.3f}, {x[1]:+.3f}) px, outward {x[2]:+.3f} px;"
          f" RMS before {np.sqrt(np.mean(b ** 2)):.3f} px, after {np.sqrt(np.mean((b - A @ x) ** 2)):.3f}"
          f" px ({len(b) // 8} frames)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="2 frames per case")
    ap.add_argument("--frames", type=int, default=4, help="frames per case (default 4)")
    ap.add_argument("--apriltag-bias", action="store_true", help="fit APRILTAG's bias only")
    args = ap.parse_args()
    if args.apriltag_bias:
        apriltag_bias(2 if args.quick else 3)
    else:
        run(2 if args.quick else args.frames)


if __name__ == "__main__":
    main()
