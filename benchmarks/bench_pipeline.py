"""End-to-end wall time and peak memory of the demo scenario, split by stage, next to the
time to merely read the same PNGs (the I/O floor), measured in one run.

    python benchmarks/bench_pipeline.py --frames 5                 # 60 configs x 3 payloads
    python benchmarks/bench_pipeline.py --frames 50 --loads 0      # the paper's 60 x 50 pictures

Prints the rendering time (``elastocal synth``'s work, not part of a real user's run), the
PNG read floor with the same number of worker processes, and every stage of
``elastocal run`` with its wall time, plus the peak resident memory of the parent and of
the worker processes. Needs about 11 MB of disk per frame.
"""

from __future__ import annotations

import argparse
import resource
import shutil
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _read(path: str) -> int:
    import cv2

    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    return int(img.shape[0])


def read_floor(images: Path, workers: int) -> tuple[float, int]:
    files = sorted(str(p) for p in images.rglob("*.png"))
    t0 = time.perf_counter()
    with ProcessPoolExecutor(workers) as ex:
        list(ex.map(_read, files, chunksize=4))
    return time.perf_counter() - t0, len(files)


def _maxrss_mb(who) -> float:
    return resource.getrusage(who).ru_maxrss / 1024.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--configs", type=int, default=60)
    ap.add_argument("--loads", default="0,0.5,1")
    ap.add_argument("--validation", type=int, default=100)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--keep", type=Path, default=None, help="keep the dataset and run here")
    ap.add_argument("--no-lab", action="store_true")
    args = ap.parse_args()

    from pipeline import RunOptions, run_pipeline
    from pipeline.scenario import Scenario, write_scenario

    loads = tuple(float(x) for x in args.loads.split(","))
    root = args.keep or Path(tempfile.mkdtemp(prefix="bench-pipeline-"))
    ds, out = root / "dataset", root / "run"
    sc = Scenario(configs=args.configs, validation=args.validation, loads_kg=loads,
                  frames=args.frames, scale=args.scale, workers=args.workers)
    print(f"scenario: {args.configs} configurations x {len(loads)} payloads x {args.frames} "
          f"frames, scale {args.scale}, {args.workers} workers; folder {root}")
    t0 = time.perf_counter()
    summary = write_scenario(ds, sc, force=True, progress=False)
    t_render = time.perf_counter() - t0
    print(f"render: {t_render:.1f} s for {summary.n_images} frames "
          f"({summary.bytes_written / 1e9:.2f} GB, {t_render / summary.n_images * 1e3:.0f} ms/frame)")
    t_floor, n_png = read_floor(ds / "images", args.workers)
    print(f"PNG read floor: {t_floor:.1f} s for {n_png} frames ({n_png / t_floor:.2f} frames/s)")
    t0 = time.perf_counter()
    res = run_pipeline(ds, out, RunOptions(quiet=True, workers=args.workers, lab=not args.no_lab))
    t_run = time.perf_counter() - t0
    print(f"\n{'stage':<10s} {'wall (s)':>9s}  summary")
    for r in res.stages:
        print(f"{r.name:<10s} {r.elapsed_s:9.1f}  {r.summary.get('headline', '')}")
    vis = next(r for r in res.stages if r.name == "vision")
    print(f"\nelastocal run: {t_run:.1f} s wall; vision {n_png / vis.elapsed_s:.2f} frames/s = "
          f"{(n_png / vis.elapsed_s) / (n_png / t_floor):.2f} x the PNG read rate")
    print(f"render + run: {t_render + t_run:.1f} s = {(t_render + t_run) / 60:.1f} min")
    print(f"peak memory: parent {_maxrss_mb(resource.RUSAGE_SELF):.0f} MB, largest worker "
          f"{_maxrss_mb(resource.RUSAGE_CHILDREN):.0f} MB")
    if args.keep is None:
        shutil.rmtree(root, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
