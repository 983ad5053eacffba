"""Stages with cached outputs: a stage re-runs only when what it read or its settings
changed, and a cached stage is used only if its files are the ones it committed.

A stage's fingerprint digests what it reads: the content of the dataset's files (image
folders included: :class:`FileDigests`), the settings it uses, and the records of the
earlier stages it builds on (their ``stage.json`` digests). Its folder ``OUT/<name>/``
holds its files and ``stage.json``: the fingerprint and its parts ("settings"), the
SHA-256 of every file of the folder, the digests of the earlier stages' records it read
("upstream") and its summary. :func:`cached` accepts the folder only when the fingerprint
matches, every listed file has the hash on record, and every upstream record is the one
this run has -- so a stage that ran again invalidates the stages that read it, and a file
changed or lost behind the run's back makes its stage run again. (How the folder is
written and swapped in: :mod:`pipeline.rundir`.)
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from calib.utils.fileio import atomic_write_bytes, atomic_write_json, to_json

log = logging.getLogger(__name__)

#: the remembered content digests of a run folder (see :class:`FileDigests`)
DIGESTS_NAME = ".elastocal-digests.json"
#: a file changed less than this before it was read is read again next time (see FileDigests)
RACY_S = 2.0
META_NAME = "stage.json"


def file_digest(path: Path) -> str:
    """SHA-256 of a file's content -- or '' when it does not exist."""
    path = Path(path)
    if not path.is_file():
        return ""
    with path.open("rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def _stat_key(st: os.stat_result) -> list[int]:
    return [st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns]


class FileDigests:
    """SHA-256 of file contents, remembered by what the file system says of each file
    (device, inode, size, mtime and ctime in ns) in ``store`` (a JSON file of the run
    folder), so that a later run reads only new or changed files.

    ``touch`` changes mtime and ctime: the file is read once more, its digest is the same
    and no stage runs again. Any write changes ctime, which no program can set back, so an
    edit is never missed -- except one within the same clock tick as the read that
    remembered the digest; as git does for its index, a file changed less than
    :data:`RACY_S` before it was read is not remembered (it is read again next time).
    ``n_read``, ``bytes_read`` and ``read_s`` count what this object read and how long that
    took (:meth:`stats`).
    """

    def __init__(self, store: Path | None = None):
        self.store = None if store is None else Path(store)
        self._known: dict[str, list] = self._load()
        self._seen: dict[str, list] = {}
        self._dirty = False
        self.n_read = 0
        self.bytes_read = 0
        self.read_s = 0.0
        self.n_looked_up = 0

    def _load(self) -> dict[str, list]:
        if self.store is None or not self.store.is_file():
            return {}
        try:
            d = json.loads(self.store.read_text())
            return {k: v for k, v in d["files"].items() if isinstance(v, list) and len(v) == 6}
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            return {}  # a damaged store costs a re-read, nothing else

    def file(self, path: Path) -> str:
        """Content digest of ``path`` ('' when it does not exist)."""
        path = Path(path).absolute()
        try:
            st = path.stat()
        except FileNotFoundError:
            return ""
        key, name = _stat_key(st), str(path)
        self.n_looked_up += 1
        rec = self._seen.get(name) or self._known.get(name)
        if rec is not None and rec[:5] == key:
            digest = rec[5]
        else:
            t0 = time.perf_counter()
            digest = file_digest(path)
            self.read_s += time.perf_counter() - t0
            self.n_read += 1
            self.bytes_read += st.st_size
            if time.time_ns() - max(st.st_mtime_ns, st.st_ctime_ns) < RACY_S * 1e9:
                return digest  # racily clean: not remembered
        entry = key + [digest]
        self._seen[name] = entry
        if self._known.get(name) != entry:
            self._dirty = True
        return digest

    def tree(self, folder: Path, pattern: str = "**/*") -> str:
        """Digest of a folder: the relative names and content digests of its files ('' when
        the folder does not exist)."""
        folder = Path(folder)
        if not folder.is_dir():
            return ""
        h = hashlib.sha256()
        for p in sorted(folder.glob(pattern)):
            if p.is_file():
                h.update(f"{p.relative_to(folder).as_posix()}|{self.file(p)}\n".encode())
        return h.hexdigest()

    def stats(self) -> dict:
        """What was read: files, bytes, seconds; and how many digests were looked up."""
        return {"files_read": self.n_read, "bytes_read": self.bytes_read,
                "read_s": round(self.read_s, 3), "files_looked_up": self.n_looked_up}

    def save(self) -> None:
        """Write the store (when something new was learnt): the files seen by this object
        and the remembered ones that still exist."""
        if self.store is None or not self._dirty:
            return
        keep = {k: v for k, v in self._known.items() if k not in self._seen and os.path.exists(k)}
        atomic_write_json(self.store, {"version": 1, "files": {**keep, **self._seen}}, indent=0)
        self._known = {**keep, **self._seen}
        self._dirty = False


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
    """What a stage did: name, whether it ran or was reused, time, fingerprint, summary,
    outputs (key -> path relative to the stage folder) and ``digest``, the SHA-256 of its
    ``stage.json`` (what later stages record as having read)."""

    name: str
    ran: bool
    elapsed_s: float
    fingerprint: str
    summary: dict = field(default_factory=dict)
    outputs: dict = field(default_factory=dict)
    digest: str = ""


def folder_digests(folder: Path) -> dict[str, str]:
    """Relative path (POSIX) -> SHA-256 of every file under ``folder`` but ``stage.json``."""
    folder = Path(folder)
    return {p.relative_to(folder).as_posix(): file_digest(p)
            for p in sorted(folder.rglob("*"))
            if p.is_file() and p.relative_to(folder).as_posix() != META_NAME}


def record(work: Path, name: str, fp: str, settings: dict, t0: float, summary: dict,
           outputs: dict, upstream: Mapping[str, str]) -> StageRecord:
    """Hash every file a stage wrote into ``work`` and write ``work/stage.json`` (last):
    the record :func:`cached` checks."""
    files = folder_digests(work)
    missing = [rel for rel in outputs.values() if rel not in files]
    if missing:
        raise RuntimeError(f"stage '{name}' names outputs it did not write: {missing}")
    elapsed = time.perf_counter() - t0
    data = (to_json({
        "stage": name, "fingerprint": fp, "settings": settings, "upstream": dict(upstream),
        "files": files, "outputs": outputs, "summary": summary, "elapsed_s": elapsed,
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }) + "\n").encode()
    atomic_write_bytes(Path(work) / META_NAME, data)
    return StageRecord(name, True, elapsed, fp, summary, outputs,
                       hashlib.sha256(data).hexdigest())


def _why_not(folder: Path, d: dict, fp: str, records: Mapping[str, str]) -> str:
    """'' when the recorded stage in ``folder`` is valid for this run, else why not."""
    if d.get("fingerprint") != fp:
        return "inputs or settings changed"
    for up, digest in d.get("upstream", {}).items():
        if records.get(up) != digest:
            return f"stage '{up}' it read is not the one it used"
    files = d.get("files")
    if not isinstance(files, dict) or not set(d.get("outputs", {}).values()) <= set(files):
        return "no file list"
    for rel, digest in files.items():
        if file_digest(folder / rel) != digest:
            return f"{rel} changed or is missing"
    return ""


def cached(folder: Path, name: str, fp: str, records: Mapping[str, str]) -> StageRecord | None:
    """The committed stage in ``folder`` if it is valid for this run (see the module
    docstring), else None. ``records``: stage name -> digest of the records this run has
    so far."""
    meta = Path(folder) / META_NAME
    try:
        data = meta.read_bytes()
        d = json.loads(data)
    except (OSError, ValueError):
        return None
    why = _why_not(Path(folder), d, fp, records) if isinstance(d, dict) else "not a record"
    if why:
        log.debug("stage %s runs again: %s", name, why)
        return None
    return StageRecord(name, False, 0.0, fp, d.get("summary", {}), d.get("outputs", {}),
                       hashlib.sha256(data).hexdigest())
