"""Render time per 5120 x 5120 frame, split by stage, next to reading the same PNG back.

    python benchmarks/bench_render.py [--frames 10] [--scale 1.0] [--dataset]

Stages (one core, OpenCV limited to one thread, as a dataset worker runs):
  scene   : area-sampled marker regions (marker-1 at ~450 mm, marker-2 at ~610 mm), blur
  noise   : one unit-Gaussian field for the full frame (cv2.randn)
  compose : exposure of the marker patches and the background, quantisation to 8 bits
  png     : cv2.imwrite with the dataset's settings (level 1, SUB filter, Huffman only)
and, in the same run, the floors: cv2.imread of the written PNG, writing a noise-free
frame (compresses to almost nothing), and a plain copy of the frame (memory bandwidth).
Ratios to the PNG read time are printed so that load from other processes cancels out,
and the CPU time of the work itself (time.process_time) next to the wall time.
``--dataset`` also times ``write_dataset`` end to end (4 configurations x frames) with
1 and 2 workers.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from synthetic_images import render as R
from synthetic_images.world import default_world

CPU: dict[str, float] = {}


def _median_time(fn, n):
    """Median wall time (s) of ``fn`` and its result; the median CPU time of this process
    goes to CPU[fn name] (on a shared machine CPU time is what the work itself costs)."""
    ts, cs = [], []
    out = None
    for _ in range(n):
        c0, t0 = time.process_time(), time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
        cs.append(time.process_time() - c0)
    _median_time.last_cpu = statistics.median(cs)
    return statistics.median(ts), out


def time_stages(cam, markers, poses, s, n: int, tmp: Path) -> dict:
    """Median wall times (s) of the render stages and of the floors, the PNG sizes, and the
    scene (CPU times go to CPU)."""
    rng = np.random.default_rng(0)
    R.render_frame(cam, markers, poses, rng, s)  # warm caches (background)
    t = {}
    t["scene"], scene = _median_time(lambda: R.render_scene(cam, markers, poses, s), n)
    CPU["scene"] = _median_time.last_cpu
    z = np.empty((cam.height, cam.width), np.float32)
    t["noise"], _ = _median_time(lambda: cv2.randn(z, 0.0, 1.0), n)
    CPU["noise"] = _median_time.last_cpu
    t["expose"], img = _median_time(lambda: R.expose(cam, scene, rng, s), n)
    CPU["compose"] = max(_median_time.last_cpu - CPU["noise"], 0.0)
    t["compose"] = max(t["expose"] - t["noise"], 0.0)
    path = tmp / "frame.png"
    t["png"], _ = _median_time(lambda: R.write_png(path, img, s), n)
    CPU["png"] = _median_time.last_cpu
    t["size"] = path.stat().st_size
    t["read"], back = _median_time(lambda: cv2.imread(str(path), cv2.IMREAD_UNCHANGED), n)
    CPU["read"] = _median_time.last_cpu
    assert np.array_equal(back, img)
    clean = R.expose(cam, scene, None, s)
    t["clean"], _ = _median_time(lambda: R.write_png(tmp / "clean.png", clean, s), n)
    t["copy"], _ = _median_time(lambda: img.copy(), n)
    s0 = R.RenderSettings(png_compression=0)
    t["png0"], _ = _median_time(lambda: R.write_png(tmp / "stored.png", img, s0), n)
    t["read0"], _ = _median_time(lambda: cv2.imread(str(tmp / "stored.png"),
                                                    cv2.IMREAD_UNCHANGED), n)
    t["size0"] = (tmp / "stored.png").stat().st_size
    return t, scene


def print_stages(cam, n: int, t: dict, scene) -> None:
    """The table of stage times, ratios to the PNG read time and CPU times."""
    total = t["scene"] + t["expose"] + t["png"]
    print(f"frame {cam.width} x {cam.height}, {n} repetitions, medians, one core "
          f"(load average {os.getloadavg()[0]:.2f})")
    rows = [
        ("scene (marker regions, area sampling + blur)", t["scene"]),
        ("noise (unit Gaussian, full frame)", t["noise"]),
        ("compose (exposure + quantisation)", t["compose"]),
        ("PNG encode + write (level 1, Huffman)", t["png"]),
        ("= render + write per frame", total),
        ("render without writing", t["scene"] + t["expose"]),
        ("-- floors --", None),
        ("PNG read (cv2.imread)", t["read"]),
        ("noise-free frame PNG write", t["clean"]),
        ("frame copy (memory)", t["copy"]),
        ("PNG stored (level 0) write", t["png0"]),
        ("PNG stored (level 0) read", t["read0"]),
    ]
    cpu_total = CPU["scene"] + CPU["noise"] + CPU["compose"] + CPU["png"]
    cpu_of = {rows[0][0]: CPU["scene"], rows[1][0]: CPU["noise"], rows[2][0]: CPU["compose"],
              rows[3][0]: CPU["png"], rows[4][0]: cpu_total, rows[7][0]: CPU["read"]}
    t_read = t["read"]
    print(f"  {'':<48s} {'wall':>8s}      {'ratio':>5s}             {'CPU':>7s}")
    for name, tt in rows:
        if tt is None:
            print(f"  {name}")
        else:
            c = f"{cpu_of[name] * 1000:7.1f} ms" if name in cpu_of else ""
            print(f"  {name:<48s} {tt * 1000:8.1f} ms   {tt / t_read:5.2f} x PNG read   {c}")
    print(f"  PNG size {t['size'] / 1e6:.1f} MB (stored: {t['size0'] / 1e6:.1f} MB)")
    print(f"  regions rendered: {[p[2].shape for p in scene.patches]}")
    per_frame_ds = t["expose"] + t["png"] + t["scene"] / 50  # a still arm: one scene per configuration
    cpu_ds = cpu_total - CPU["scene"] * (1 - 1 / 50)
    print(f"  in a dataset (scene once per configuration of 50 frames): {per_frame_ds * 1000:.0f} ms "
          f"wall, {cpu_ds * 1000:.0f} ms CPU per frame = {per_frame_ds / t_read:.2f} x PNG read; "
          f"3000 frames (60 x 50) on 2 free cores ~ {3000 * cpu_ds / 2 / 60:.1f} min")


def time_dataset(world, cam, n: int, tmp: Path) -> None:
    """write_dataset end to end, 4 configurations x n frames, with 1 and 2 workers."""
    from calib.tables.posetable import PoseTable
    from synthetic_images.dataset import write_dataset
    from synthetic_images.visibility import visible_pool

    q4 = visible_pool(world, 4, rng=5)
    t4 = PoseTable(tuple(f"c{i}" for i in range(4)), np.arange(1, 5), q4)
    for w in (1, 2):
        out = tmp / f"ds{w}"
        t0 = time.perf_counter()
        summ = write_dataset(world, t4, out, frames=n, camera=cam, workers=w,
                             progress=False, tracker=False)
        el = time.perf_counter() - t0
        print(f"  write_dataset 4 configs x {n} frames, {w} worker(s): {el:.1f} s, "
              f"{summ.n_images / el:.2f} frames/s, {el / summ.n_images * w:.3f} core-s/frame")
        shutil.rmtree(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--dataset", action="store_true", help="also time write_dataset")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    world = default_world(0)
    cam = world.camera if args.scale == 1 else R.scaled_camera(world.camera, args.scale)
    # a visible configuration of the default world
    from calib.tables.posetable import PoseTable
    from synthetic_images.visibility import visible_pool

    q = visible_pool(world, 1, rng=3)
    table = PoseTable(("b",), [1], q)
    poses = {k: v[0] for k, v in world.marker_poses(table).items()}
    tmp = Path(tempfile.mkdtemp(prefix="bench_render."))
    try:
        t, scene = time_stages(cam, world.markers, poses, R.RenderSettings(), args.frames, tmp)
        print_stages(cam, args.frames, t, scene)
        if args.dataset:
            time_dataset(world, cam, args.frames, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
