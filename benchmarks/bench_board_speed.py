"""Cost of a lab-world dataset's camera calibration: the board pictures and the
``intrinsics`` stage, this tree against a baseline revision, alternated in one run.

    python benchmarks/bench_board_speed.py                    # vs main, 20 frames, 5120 px
    python benchmarks/bench_board_speed.py --baseline f1a0834 --rounds 2
    python benchmarks/bench_board_speed.py --scale 0.25       # quick look
    python benchmarks/bench_board_speed.py --baseline none    # this tree only

Each measurement runs in a fresh process (PYTHONPATH = the tree) with an empty temporary
folder (TMPDIR), so the renderer's on-disk ray-map cache is cold as on a CI machine or a
first demo, and does what the demo does: ``write_calibration_set`` of the lab world's true
camera (20 frames, ``--workers`` processes), then the stage's steps (the corner task per
frame on a ``calib.utils.workers.WorkerPool`` as ``elastocal run``'s local executor, then
``calibrate_from_corners``). Printed per tree: wall time and CPU seconds (this process's
children: the measurement process and its workers) of both parts, CPU-s per picture, and
the calibrated camera's maximum projection difference to the true camera over the image
(so a speed-up that costs accuracy shows), its fx error, the worst parameter error over its
sigma and the reprojection RMS. The baseline is ``git archive``d to a temporary
folder. Ratios are of the medians over ``--rounds``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]


def _child_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def child(scale: float, frames: int, workers: int, seed: int) -> dict:
    """One measurement in this process (run with PYTHONPATH = the tree under test)."""
    from calib.utils.workers import WorkerPool
    from pipeline.chain_truth import projection_difference_px
    from pipeline.stages.intrinsics import MODEL, corner_task
    from synthetic_images.calibration_set import write_calibration_set
    from synthetic_images.world import default_world
    from vision.board import Board
    from vision.intrinsics import calibrate_from_corners, list_images

    world = default_world(seed=seed, kind="lab")
    cam = world.camera if scale == 1.0 else world.camera.scaled(scale)
    out = Path(tempfile.mkdtemp(prefix="board-speed-"))
    c0, t0 = _child_cpu_s() + time.process_time(), time.perf_counter()
    cs = write_calibration_set(out, cam, frames, seed, workers, progress=False)
    c1, t1 = _child_cpu_s() + time.process_time(), time.perf_counter()
    board = Board.load(cs.board)
    tasks = [(p.name, str(p), board.to_dict()) for p in list_images(cs.images)]
    with WorkerPool(workers) as pool:
        found = pool.map(corner_task, tasks)
    res = calibrate_from_corners([fc for _, fc, _ in found if fc is not None], board,
                                 (cam.width, cam.height), MODEL)
    c2, t2 = _child_cpu_s() + time.process_time(), time.perf_counter()
    truth = dict(zip(res.bundle.names, [cam.fx, cam.fy, cam.cx, cam.cy, *cam.dist]))
    z = [abs(float(p) - truth[k]) / res.std[k] for k, p in zip(res.bundle.names, res.bundle.params)]
    return {"render_wall_s": t1 - t0, "render_cpu_s": c1 - c0, "stage_wall_s": t2 - t1,
            "stage_cpu_s": c2 - c1, "frames_used": sum(f.status == "used" for f in res.frames),
            # against the whole true lens (its beyond-model field included where the tree
            # under test has one): the validate stage's own measure
            "projection_diff_px": projection_difference_px(res.camera, cam),
            "fx_error_px": abs(res.camera.fx - cam.fx), "worst_error_sigma": max(z),
            "reprojection_rms_px": res.reprojection_rms_px}


def _measure(tree: Path, a) -> dict:
    with tempfile.TemporaryDirectory(prefix="board-speed-tmp-") as tmp:
        env = dict(os.environ, PYTHONPATH=str(tree), TMPDIR=tmp)
        cmd = [sys.executable, str(Path(__file__).resolve()), "--child", "--scale", str(a.scale),
               "--frames", str(a.frames), "--workers", str(a.workers), "--seed", str(a.seed)]
        out = subprocess.run(cmd, env=env, cwd=tree, check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _baseline_tree(rev: str, dest: Path) -> Path:
    archive = subprocess.run(["git", "-C", str(HERE), "archive", rev], check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return dest


def _row(label: str, runs: list) -> dict:
    med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    n = med["frames_used"]
    print(f"  {label:9s} pictures {med['render_wall_s']:6.1f} s wall {med['render_cpu_s']:7.1f} CPU-s"
          f" | stage {med['stage_wall_s']:6.1f} s wall {med['stage_cpu_s']:6.1f} CPU-s"
          f" | {(med['render_cpu_s'] + med['stage_cpu_s']) / max(n, 1):5.2f} CPU-s per picture"
          f" | frames used {n:.0f}, projection diff {med['projection_diff_px']:.4f} px, fx off "
          f"{med['fx_error_px']:.3f} px, worst parameter {med['worst_error_sigma']:.2f} sigma, "
          f"reprojection RMS {med['reprojection_rms_px']:.4f} px")
    return med


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", default="main", help="git revision, or 'none'")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        print(json.dumps(child(a.scale, a.frames, a.workers, a.seed)))
        return 0
    trees = {"this tree": HERE}
    with tempfile.TemporaryDirectory(prefix="board-speed-base-") as base:
        if a.baseline != "none":
            trees = {"baseline": _baseline_tree(a.baseline, Path(base)), **trees}
        runs = {k: [] for k in trees}
        for _ in range(a.rounds):
            for label, tree in trees.items():  # alternated: load drifts hit both alike
                runs[label].append(_measure(tree, a))
    print(f"{a.frames} board pictures at scale {a.scale} with {a.workers} workers, cold ray-map "
          f"cache, medians of {a.rounds} round(s):")
    med = {label: _row(label, r) for label, r in runs.items()}
    if "baseline" in med:
        b, t = med["baseline"], med["this tree"]
        tot = lambda m: m["render_cpu_s"] + m["stage_cpu_s"]
        wall = lambda m: m["render_wall_s"] + m["stage_wall_s"]
        print(f"  ratio this/baseline: pictures CPU {t['render_cpu_s'] / b['render_cpu_s']:.2f}, "
              f"stage CPU {t['stage_cpu_s'] / b['stage_cpu_s']:.2f}, total CPU "
              f"{tot(t) / tot(b):.2f}, total wall {wall(t) / wall(b):.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
