"""Atomic writers leave files and folders with the user's umask (as ``open``/``mkdir`` do),
not the 0600/0700 of ``tempfile``; the report writer goes through them too."""

from __future__ import annotations

import os
import stat

import pytest

from calib.utils.fileio import atomic_directory, atomic_write_bytes, atomic_write_json, atomic_write_text
from pipeline.html import HtmlReport


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.fixture
def umask():
    """Set the process umask for one test and put the old one back."""
    old = os.umask(0o022)
    yield os.umask
    os.umask(old)


@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_atomic_files_and_folders_follow_the_umask(tmp_path, umask, mask):
    umask(mask)
    written = [
        atomic_write_text(tmp_path / "a.txt", "text"),
        atomic_write_bytes(tmp_path / "sub" / "b.bin", b"\x00\x01"),
        atomic_write_json(tmp_path / "run.json", {"x": 1}),
        HtmlReport("modes").write(tmp_path / "report.html"),
    ]
    with atomic_directory(tmp_path / "folder") as d:
        written.append(atomic_write_text(d / "inside.txt", "x"))
    for p in written:
        p = tmp_path / "folder" / "inside.txt" if p.parent.name.startswith(".folder") else p
        assert _mode(p) == 0o666 & ~mask, p
    assert _mode(tmp_path / "folder") == 0o777 & ~mask
    # the text arrived and no temporary file or folder is left behind
    assert (tmp_path / "a.txt").read_text() == "text"
    assert [p.name for p in tmp_path.rglob(".*")] == []


def test_a_replaced_file_takes_the_current_umask(tmp_path, umask):
    umask(0o077)
    p = atomic_write_text(tmp_path / "x.json", "1")
    assert _mode(p) == 0o600
    umask(0o022)
    atomic_write_text(p, "2")
    assert _mode(p) == 0o644 and p.read_text() == "2"
