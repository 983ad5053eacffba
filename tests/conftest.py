"""Shared fixtures: paths to the independent example data in ../shared/examples."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
_CANDIDATES = [
    Path(os.environ.get("ELASTOCAL_EXAMPLES", "")),
    REPO.parent / "shared" / "examples",
    REPO / "tests" / "data" / "examples",
]


def _examples_dir():
    for c in _CANDIDATES:
        if str(c) and (c / "fk_reference.json").is_file():
            return c
    return None


@pytest.fixture(scope="session")
def examples() -> Path:
    """Folder of the example data written by an independent implementation."""
    d = _examples_dir()
    if d is None:
        pytest.fail("example data not found (tests/data/examples or ../shared/examples)")
    return d
