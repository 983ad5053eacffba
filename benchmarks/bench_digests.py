"""What fingerprinting a dataset's images by content costs ``elastocal run``.

    python benchmarks/bench_digests.py --dataset elastocal-demo/dataset
    python benchmarks/bench_digests.py --dataset DIR --decode      # and the PNG read floor

Prints, for the image folder of DIR: the SHA-256 of every file read from scratch (an empty
digest store: the first run on a dataset), with the store (nothing changed: the runs after
it, only ``stat`` calls), and after ``touch``-ing every image (one re-read each, and no
stage runs again; the files' times are set back afterwards). With ``--decode`` it also
decodes every PNG as the vision stage does (``cv2.imread``), alternated with the
from-scratch hashing ``--repeats`` times, best of each, so the hashing is seen next to the
work the vision stage does when it runs (:mod:`pipeline.cache`). The page cache is left as
it is: a first read from disk after a reboot is slower than either figure.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _digest_all(images: Path, store: Path | None) -> tuple[float, dict]:
    from pipeline.cache import FileDigests

    d = FileDigests(store)
    t0 = time.perf_counter()
    d.tree(images)
    dt = time.perf_counter() - t0
    d.save()
    return dt, d.stats()


def _decode_all(files: list[Path]) -> float:
    import cv2

    t0 = time.perf_counter()
    for p in files:
        assert cv2.imread(str(p), cv2.IMREAD_UNCHANGED) is not None
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", type=Path, required=True)
    ap.add_argument("--decode", action="store_true", help="also time cv2.imread of every PNG")
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    images = args.dataset / "images"
    files = sorted(p for p in images.rglob("*") if p.is_file())
    gb = sum(p.stat().st_size for p in files) / 1e9
    print(f"{images}: {len(files)} files, {gb:.2f} GB")
    scratch, decode = [], []
    for _ in range(args.repeats):
        scratch.append(_digest_all(images, None)[0])
        if args.decode:
            decode.append(_decode_all([p for p in files if p.suffix == ".png"]))
    best = min(scratch)
    print(f"SHA-256 of every file, from scratch: {best:.1f} s ({gb * 1e3 / best:.0f} MB/s), "
          f"best of {args.repeats}")
    if decode:
        print(f"cv2.imread of every PNG (the vision stage's floor): {min(decode):.1f} s "
              f"({min(decode) / best:.1f}x the hashing)")
    with tempfile.TemporaryDirectory() as tmp:
        store = Path(tmp) / "digests.json"
        _digest_all(images, store)
        time.sleep(2.1)  # past pipeline.cache.RACY_S: what is read next is remembered
        _digest_all(images, store)
        dt, st = _digest_all(images, store)
        print(f"with the digest store, nothing changed: {dt:.2f} s, {st['files_read']} files read")
        times = {p: p.stat() for p in files}
        for p in files:
            os.utime(p)
        try:
            dt, st = _digest_all(images, store)
        finally:  # the files' own times back (their ctime stays new: nobody can set it)
            for p, s in times.items():
                os.utime(p, ns=(s.st_atime_ns, s.st_mtime_ns))
        print(f"after touching every file: {dt:.1f} s, {st['files_read']} files read again")


if __name__ == "__main__":
    main()
