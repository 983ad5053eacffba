"""The lab's choice on a small real set: stable across folds, never worse than its start.

    python benchmarks/bench_lab_stability.py [--outer-repeats R] [--inner-repeats R]

Data: the TIAGo's training session (tests/data/tiago, 2021-11-30: 37 postures, four points of
a marker body). Nested cross-validation: the postures are dealt to 5 outer folds (``R``
times, seeded); on each outer training part the lab's selection (calib/lab/cv.py: repeated
grouped CV with the one-standard-error rule over the geometry levels and the effects) runs
as ``elastocal lab`` does, and the chosen model and the lab's old starting model (full
geometry, plain least squares) are scored on the outer fold it never saw (position RMS of
all four points, mm) and on the other session, 2021-11-26 (point BL's norm RMSE, mm, as
FIGAROH reports it). Printed: the model chosen on every outer fold, how often each change
was chosen, the held-out means of the chosen and the starting model, and on how many folds
the chosen one is worse. For time the candidates are four of the TIAGo's physical
effects that the full list ranks first (``CANDIDATES``; ``elastocal lab`` tries them all),
at most 3 added, and the inner CV has 1 repeat by default.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib.lab.cv import _fit_full, config_folds, keep_session_order, select_by_cv  # noqa: E402
from elastocal.worlds.tiago import load, score  # noqa: E402

CANDIDATES = ["load-friction:joints=7", "gravity:joints=7", "load-friction:joints=6", "gravity"]


def rms_mm(cal, table) -> float:
    return float(np.sqrt(np.mean(np.sum(cal.residuals(table)[:, :3] ** 2, axis=1))))


def run(outer_repeats: int, inner_repeats: int, seed: int = 100, progress: bool = True) -> list[dict]:
    """One record per outer fold: chosen label and changes, held-out and 11-26 errors."""
    robot, train, validation = load()
    train = keep_session_order(train)
    out = []
    for r, split in enumerate(config_folds(train, 5, outer_repeats, seed)):
        for f, test in enumerate(split):
            fit_rows = train.subset(np.setdiff1d(np.arange(train.n), test))
            held = train.subset(test)
            t0 = time.perf_counter()
            sel = select_by_cv(robot, fit_rows, candidates=CANDIDATES, repeats=inner_repeats, max_steps=3,
                               screen=3)
            start = _fit_full(robot, fit_rows, "full", (), {"chebyshev": False, "order": 2},
                              {"loss": "linear"})
            changes = [c.key(c.chosen) for c in sel.choices if c.kind == "effect" and c.chosen]
            out.append({"fold": f"{r}.{f}", "chosen": sel.chosen.label, "changes": changes,
                        "geometry": sel.chosen.geometry, "effects": sel.chosen.effects,
                        "held_chosen": rms_mm(sel.final, held), "held_start": rms_mm(start, held),
                        "val_chosen": score(sel.final, fit_rows, validation)[1],
                        "val_start": score(start, fit_rows, validation)[1],
                        "seconds": time.perf_counter() - t0})
            if progress:
                x = out[-1]
                print(f"  fold {x['fold']}: {x['chosen'][:70]}, held-out {x['held_chosen']:.3f} mm "
                      f"(start {x['held_start']:.3f})", flush=True)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--outer-repeats", type=int, default=1)
    ap.add_argument("--inner-repeats", type=int, default=1)
    a = ap.parse_args()
    recs = run(a.outer_repeats, a.inner_repeats)
    n = len(recs)
    print(f"TIAGo 2021-11-30 (37 postures): {n} outer folds (5 x {a.outer_repeats}), inner CV "
          f"{a.inner_repeats} x 5 folds, one-standard-error rule")
    print(f"{'fold':<5s} {'chosen model':<62s} {'held-out':>9s} {'start':>7s} {'11-26':>7s} "
          f"{'start':>7s} {'time':>6s}")
    for x in recs:
        print(f"{x['fold']:<5s} {x['chosen'][:62]:<62s} {x['held_chosen']:9.3f} {x['held_start']:7.3f} "
              f"{x['val_chosen']:7.3f} {x['val_start']:7.3f} {x['seconds']:5.0f}s")
    geo = Counter(x["geometry"] for x in recs)
    eff = Counter(e for x in recs for e in x["effects"])
    print("geometry chosen: " + ", ".join(f"{k} {v}/{n}" for k, v in geo.most_common()))
    print("effects chosen: " + ", ".join(f"{k} {v}/{n}" for k, v in eff.most_common()))
    hc, hs = (np.array([x[k] for x in recs]) for k in ("held_chosen", "held_start"))
    vc, vs = (np.array([x[k] for x in recs]) for k in ("val_chosen", "val_start"))
    print(f"outer held-out RMS (mm): chosen {hc.mean():.3f} (pooled {np.sqrt(np.mean(hc ** 2)):.3f}), "
          f"start (full geometry) {hs.mean():.3f} (pooled {np.sqrt(np.mean(hs ** 2)):.3f}); "
          f"chosen worse on {int(np.sum(hc > hs))}/{n} folds")
    print(f"2021-11-26, point BL (mm): chosen {vc.mean():.3f}, start {vs.mean():.3f}; chosen worse on "
          f"{int(np.sum(vc > vs))}/{n} folds")
    return 0


if __name__ == "__main__":
    sys.exit(main())
