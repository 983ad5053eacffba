"""End-to-end wall time and peak memory of the demo scenario, split by stage, and the
vision stage next to the PNG read floor measured in the same run, alternated.

    python benchmarks/bench_pipeline.py --frames 5                 # 60 configs x 3 payloads
    python benchmarks/bench_pipeline.py --frames 50 --loads 0      # the paper's 60 x 50 pictures
    python benchmarks/bench_pipeline.py --scale 0.25 --frames 2    # a quick look

Prints the rendering time (``elastocal synth``'s work, not part of a real user's run), every
stage of ``elastocal run`` with its wall time, and the peak resident memory of the parent
and of the worker processes. Needs about 11 MB of disk per full-size frame.

The floor reads the same PNGs (every image folder of the dataset) with the decoder vision
uses (``cv2.imread``, ``IMREAD_UNCHANGED``), the same number of workers and the same kind
of pool (:func:`pipeline.parallel.make_executor`, pool start-up included, one folder a
task). Floor and vision alternate ``--repeats`` times -- the vision stage re-run with
``--from vision``, timed by its own stage record -- and the best of each counts (load from
other processes only ever slows a run down), as in ``bench_vision.py``.
"""

from __future__ import annotations

import argparse
import resource
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _read_folder(folder: str) -> int:
    """Decode every PNG of one configuration folder, as vision reads them."""
    import cv2

    n = 0
    for p in sorted(Path(folder).glob("*.png")):
        n += cv2.imread(str(p), cv2.IMREAD_UNCHANGED) is not None
    return n


def read_floor(images: Path, workers: int) -> tuple[float, int]:
    """Seconds to decode every PNG under ``images`` (one folder a task) and the count."""
    from pipeline.parallel import make_executor

    folders = sorted(str(p) for p in images.iterdir() if p.is_dir())
    t0 = time.perf_counter()
    with make_executor("local", workers, quiet=True) as ex:
        n = sum(ex.map(_read_folder, folders))
    return time.perf_counter() - t0, n


def _maxrss_mb(who) -> float:
    return resource.getrusage(who).ru_maxrss / 1024.0


def _alternate(ds: Path, out: Path, options, workers: int, repeats: int):
    """Floor and vision alternating ``repeats`` times: the first run is the whole pipeline,
    later ones re-run from vision without the lab. Returns (first RunResult, its wall
    time, floor times, vision stage times, PNG count)."""
    from pipeline import run_pipeline

    t_floor, t_vision, first, t_run, n_png = [], [], None, 0.0, 0
    for i in range(repeats):
        t, n_png = read_floor(ds / "images", workers)
        t_floor.append(t)
        opts = options if i == 0 else replace(options, from_stage="vision", lab=False)
        t0 = time.perf_counter()
        res = run_pipeline(ds, out, opts)
        if i == 0:
            first, t_run = res, time.perf_counter() - t0
        t_vision.append(next(r for r in res.stages if r.name == "vision").elapsed_s)
    return first, t_run, t_floor, t_vision, n_png


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--configs", type=int, default=60)
    ap.add_argument("--loads", default="0,0.5,1")
    ap.add_argument("--validation", type=int, default=100)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=3, help="alternated floor/vision runs")
    ap.add_argument("--keep", type=Path, default=None, help="keep the dataset and run here")
    ap.add_argument("--no-lab", action="store_true")
    args = ap.parse_args()

    from pipeline import RunOptions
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
    options = RunOptions(quiet=True, workers=args.workers, lab=not args.no_lab)
    res, t_run, t_floor, t_vision, n_png = _alternate(ds, out, options, args.workers,
                                                     max(1, args.repeats))
    print(f"\n{'stage':<10s} {'wall (s)':>9s}  summary")
    for r in res.stages:
        print(f"{r.name:<10s} {r.elapsed_s:9.1f}  {r.summary.get('headline', '')}")
    print(f"\nelastocal run: {t_run:.1f} s wall")
    print("alternated runs (s): PNG read floor " + ", ".join(f"{x:.2f}" for x in t_floor)
          + "; vision stage " + ", ".join(f"{x:.2f}" for x in t_vision))
    r_floor, r_vision = n_png / min(t_floor), n_png / min(t_vision)
    print(f"{n_png} PNG frames, best of {len(t_floor)}: read floor {r_floor:.2f} frames/s, "
          f"vision {r_vision:.2f} frames/s = {r_vision / r_floor:.2f} x the read rate")
    print(f"render + run: {t_render + t_run:.1f} s = {(t_render + t_run) / 60:.1f} min")
    print(f"peak memory: parent {_maxrss_mb(resource.RUSAGE_SELF):.0f} MB, largest worker "
          f"{_maxrss_mb(resource.RUSAGE_CHILDREN):.0f} MB")
    if args.keep is None:
        shutil.rmtree(root, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
