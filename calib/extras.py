"""Optional dependencies and the ``pip`` extra that brings each one.

``pip install elastocal`` brings what the model, identification, diagnosis and the lab
need (NumPy, SciPy, Matplotlib, tqdm, threadpoolctl). Images need the ``vision`` extra
(OpenCV, pycolmap), the synthetic world the ``synth`` extra (trimesh, rtree, OpenCV) and a
Dask scheduler the ``dask`` extra. A command that needs a missing one stops with one line
(:class:`MissingExtraError`, exit status 2) instead of a traceback:

    >>> require("cv2")                                   # doctest: +SKIP
    MissingExtraError: this command needs the vision extra (cv2 is not installed): pip
    install 'elastocal[vision]'
"""

from __future__ import annotations

import importlib.util

from calib.utils.errors import ElastocalError

#: top-level module -> the extra of pyproject.toml that installs it
EXTRA_OF_MODULE = {
    "cv2": "vision",
    "pycolmap": "vision",
    "trimesh": "synth",
    "rtree": "synth",
    "dask": "dask",
    "distributed": "dask",
}


class MissingExtraError(ElastocalError):
    """An optional dependency is not installed (exit status 2).

    module : the missing top-level module; extra : the extra that brings it (default: its
    entry in :data:`EXTRA_OF_MODULE`); what : who needs it, for the message."""

    def __init__(self, module: str, what: str = "this command", extra: str | None = None):
        self.module, self.extra = module, extra or EXTRA_OF_MODULE.get(module)
        if self.extra is None:
            super().__init__(f"{what} needs {module}, which is not installed: pip install {module}")
        else:
            super().__init__(f"{what} needs the {self.extra} extra ({module} is not installed): "
                             f"pip install 'elastocal[{self.extra}]'")


def is_installed(module: str) -> bool:
    """Whether the top-level ``module`` can be imported (without importing it)."""
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def require(*modules: str, what: str = "this command", extra: str | None = None) -> None:
    """Raise :class:`MissingExtraError` for the first of ``modules`` that is not installed
    (``extra``: the extra to name instead of each module's own, e.g. ``"synth"`` for the
    OpenCV that the renderer uses)."""
    for m in modules:
        if not is_installed(m):
            raise MissingExtraError(m, what, extra)


def as_missing_extra(error: BaseException) -> MissingExtraError | None:
    """The :class:`MissingExtraError` for a ``ModuleNotFoundError`` of an optional
    dependency (None for any other error)."""
    name = getattr(error, "name", None)
    if not isinstance(error, ModuleNotFoundError) or not name:
        return None
    top = name.split(".")[0]
    return MissingExtraError(top) if top in EXTRA_OF_MODULE else None
