"""Stages with cached outputs: a stage re-runs only when its inputs or settings changed.

Each stage writes into ``OUT/<name>/`` and records ``OUT/<name>/stage.json`` with the
fingerprint of what it read (file contents or, for image folders, names + sizes + mtimes)
and of its settings. A later run with the same fingerprint reuses the outputs.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

from calib.fileio import atomic_write_json, read_json


def file_digest(path: Path) -> str:
    """SHA-256 of a file's content (small files) -- or '' when it does not exist."""
    path = Path(path)
    if not path.is_file():
        return ""
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def tree_digest(folder: Path, pattern: str = "**/*") -> str:
    """Cheap fingerprint of a folder of many large files: relative names, sizes, mtimes."""
    folder = Path(folder)
    if not folder.is_dir():
        return ""
    h = hashlib.sha256()
    for p in sorted(folder.glob(pattern)):
        if p.is_file():
            st = p.stat()
            h.update(f"{p.relative_to(folder)}|{st.st_size}|{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def code_version() -> str:
    """Version of the installed package (a new version invalidates cached stages)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("elastocal")
    except PackageNotFoundError:
        return "unknown"


def fingerprint(parts: dict) -> str:
    """Digest of a JSON-able dict of input digests and settings."""
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()


@dataclass
class StageRecord:
    """What a stage did: name, whether it ran or was reused, time, summary, outputs."""

    name: str
    ran: bool
    elapsed_s: float
    fingerprint: str
    summary: dict = field(default_factory=dict)
    outputs: dict = field(default_factory=dict)


def cached(out_dir: Path, name: str, fp: str) -> StageRecord | None:
    """The recorded stage if its fingerprint matches and its outputs still exist."""
    meta = Path(out_dir) / name / "stage.json"
    if not meta.is_file():
        return None
    try:
        d = read_json(meta)
    except Exception:
        return None
    if d.get("fingerprint") != fp:
        return None
    outs = d.get("outputs", {})
    if not all((Path(out_dir) / name / rel).exists() for rel in outs.values()):
        return None
    return StageRecord(name, False, 0.0, fp, d.get("summary", {}), outs)


def record(out_dir: Path, name: str, fp: str, t0: float, summary: dict, outputs: dict):
    """Write ``stage.json`` (last, so an interrupted stage never looks complete)."""
    rec = StageRecord(name, True, time.perf_counter() - t0, fp, summary, outputs)
    atomic_write_json(Path(out_dir) / name / "stage.json", {
        "fingerprint": fp, "elapsed_s": rec.elapsed_s, "summary": summary, "outputs": outputs,
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S"),
    })
    return rec
