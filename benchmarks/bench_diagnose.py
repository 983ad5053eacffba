"""Speed of `diagnose`: 200 configurations, the full library, 8 and 12 joints.

Goal (issue 6): under 30 s here. Prints the wall time per stage, the number of candidates
and probes scored, and -- so that load from other jobs on the machine cancels out -- the
ratio to a baseline measured in the same run (one default calibration of the same data).
Also shows what the BLAS thread limit does (``threads=1``, the default, against the
library's own setting) and the time of the report folder (PNG views).

    python benchmarks/bench_diagnose.py
    python benchmarks/bench_diagnose.py --repeats 3 --no-threads-comparison
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from calib import calibrate  # noqa: E402
from calib.lab.diagnose import diagnose  # noqa: E402
from calib.lab.diagnose.views import write_report  # noqa: E402
from synthetic_images.planted import planted_dataset  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--no-threads-comparison", action="store_true")
    args = ap.parse_args(argv)
    print(f"diagnose, {args.n} configurations, full library, planted backlash (best of {args.repeats})")
    print(f"{'joints':>6} {'params':>6} {'cands':>6} {'probes':>6} {'calibrate s':>11} {'diagnose s':>10} "
          f"{'ratio':>6} {'report s':>8}  stages (s)")
    for k in (8, 12):
        ds = planted_dataset("backlash", k=k, n=args.n, seed=1, signature_mm=0.12)
        t_cal, t_diag, d = [], [], None
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            cal = calibrate(ds.robot, ds.poses)
            t_cal.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            d = diagnose(cal, ds.poses)
            t_diag.append(time.perf_counter() - t0)
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            write_report(d, Path(tmp) / "report")
            t_rep = time.perf_counter() - t0
        stages = ", ".join(f"{key[:-2]} {v:.2f}" for key, v in d.timings.items() if key != "total_s")
        print(f"{k:>6} {d.model.n_params:>6} {d.n_candidates:>6} {len(d.probes):>6} {min(t_cal):>11.2f} "
              f"{min(t_diag):>10.2f} {min(t_diag) / min(t_cal):>6.1f} {t_rep:>8.2f}  {stages}")
        if not args.no_threads_comparison:
            t0 = time.perf_counter()
            diagnose(cal, ds.poses, threads=None)
            t_free = time.perf_counter() - t0
            print(f"{'':>6} BLAS threads left to the library: {t_free:.2f} s "
                  f"({t_free / min(t_diag):.1f}x the one-thread time)")
        top = d.suggestions[0].spec if d.suggestions else "-"
        print(f"{'':>6} top suggestion: {top}; held-out {d.heldout_rms_mm:.4f} mm, "
              f"floor {d.noise_floor_mm:.4f} mm")
    print(f"load-independent figure: diagnose / calibrate ratio (above); numpy {np.__version__}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
