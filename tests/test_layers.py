"""Layers point down, and no package has import cycles.

Three views of the same rule (README, "Layout and design decisions"):

- a fresh interpreter imports every module of a package and lists the top-level packages
  that got loaded (module-level imports, as Python really runs them);
- an AST walk over every file of a package finds every absolute and relative import,
  including function-local ones and ``importlib.import_module("...")`` with a constant
  name, so an upward import hidden inside a function fails too;
- a graph of the imports between the modules of one package (the same AST walk) must have
  no cycle.

Plus: the core install (no extras) must be enough to import the whole model lab and to
build the ``elastocal`` parser, so those must not load OpenCV, pycolmap, trimesh or Dask.
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("calib", "vision", "handeye", "synthetic_images", "pipeline", "elastocal")

#: what each package may import from the others (a package, or one of its modules)
MAY_IMPORT = {
    "calib": (),
    "vision": ("calib",),
    "handeye": ("calib",),
    # formats only: the camera, marker and calibration-board files, and the poses_cam.csv
    # writer (vision/board.py is board.json's dataclass; it imports only calib)
    "synthetic_images": ("calib", "vision.camera", "vision.markers", "vision.board",
                         "handeye.poses_cam"),
    "pipeline": ("calib", "vision", "handeye", "synthetic_images"),
    "elastocal": ("calib", "vision", "handeye", "synthetic_images", "pipeline"),
}

#: the top-level packages each library may load when all of its modules are imported
MAY_LOAD = {"calib": set(), "vision": {"calib"}, "handeye": {"calib"}}

#: modules of the optional extras (calib.utils.extras.EXTRA_OF_MODULE)
OPTIONAL = ("cv2", "pycolmap", "trimesh", "rtree", "dask", "distributed")

#: packages that still have import cycles on this branch (being removed in parallel work)
CYCLES_KNOWN: set[str] = set()


def _files(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, absolute dotted name) of every import in ``path``, wherever it stands.

    ``from a.b import c`` gives ``a.b.c`` (a module or a name in ``a.b``); relative imports
    are resolved against the file's package."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    here = _module_name(path).split(".")
    package = here if path.name == "__init__.py" else here[:-1]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package[:len(package) - (node.level - 1)]
                base = ".".join(up + ([base] if base else []))
            out += [(node.lineno, f"{base}.{a.name}") for a in node.names]
        elif (isinstance(node, ast.Call) and node.args
              and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)
              and ast.unparse(node.func) in ("importlib.import_module", "import_module",
                                             "__import__")):
            out.append((node.lineno, node.args[0].value))
    return out


def _allowed(package: str, name: str) -> bool:
    top = name.split(".")[0]
    if top not in PACKAGES or top == package:
        return True
    return any(name == a or name.startswith(a + ".") for a in MAY_IMPORT[package])


@pytest.mark.parametrize("package", PACKAGES)
def test_no_upward_import_anywhere_in_the_files(package):
    bad = [f"{p.relative_to(ROOT)}:{line} imports {name}"
           for p in _files(package) for line, name in _imports(p) if not _allowed(package, name)]
    assert not bad, f"{package} may import only {MAY_IMPORT[package] or 'nothing above it'}:\n" \
        + "\n".join(bad)


def test_the_import_walk_sees_hidden_imports(tmp_path, monkeypatch):
    # the walk must find function-local, relative and importlib imports (else the test
    # above could pass on a package that imports upwards)
    src = tmp_path / "calib" / "sub" / "mod.py"
    src.parent.mkdir(parents=True)
    src.write_text("def f():\n    from vision.folder import process_dataset\n"
                   "    from ..lab import run_lab\n"
                   "    importlib.import_module('pipeline.run')\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    names = [n for _, n in _imports(src)]
    assert names == ["vision.folder.process_dataset", "calib.lab.loop.run_lab", "pipeline.run"]
    assert not _allowed("calib", names[0]) and _allowed("calib", names[1])
    assert not _allowed("calib", names[2])


def _loaded(imports: list[str], block: tuple[str, ...] = ()) -> set[str]:
    """Top-level modules loaded by a fresh interpreter that imports ``imports``."""
    code = ("import importlib, json, sys\n"
            f"for m in {imports!r}:\n    importlib.import_module(m)\n"
            "print(json.dumps(sorted({k.split('.')[0] for k in sys.modules})))\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                       env=env, timeout=300)
    assert p.returncode == 0, p.stderr
    return set(json.loads(p.stdout.strip().splitlines()[-1]))


def _all_modules(package: str) -> list[str]:
    return [_module_name(p) for p in _files(package)]


@pytest.mark.parametrize("package", sorted(MAY_LOAD))
def test_a_fresh_interpreter_loads_only_lower_packages(package):
    loaded = _loaded(_all_modules(package))
    others = loaded & set(PACKAGES) - {package}
    assert others <= MAY_LOAD[package], f"{package} loaded {sorted(others - MAY_LOAD[package])}"


def test_the_model_lab_needs_no_extra():
    # `import calib`, the model-lab path and then every calib module: none of the extras
    first = _loaded(["calib", "calib.identify", "calib.lab.diagnose", "calib.lab.loop"])
    assert not first & set(OPTIONAL), sorted(first & set(OPTIONAL))
    every = _loaded(_all_modules("calib"))
    assert not every & set(OPTIONAL), sorted(every & set(OPTIONAL))


def test_the_command_parser_needs_no_extra_and_no_scipy():
    # `elastocal --help` works in a core install and starts without SciPy (lazy imports)
    code = ("import json, sys\nfrom elastocal.cli import build_parser\nbuild_parser()\n"
            "print(json.dumps(sorted({k.split('.')[0] for k in sys.modules})))\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                       env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=300)
    assert p.returncode == 0, p.stderr
    loaded = set(json.loads(p.stdout))
    assert not loaded & {*OPTIONAL, "scipy", "matplotlib"}, sorted(loaded & {*OPTIONAL, "scipy"})


# ------------------------------------------------------------------------------ cycles
def _cycles(package: str) -> list[list[str]]:
    """Strongly connected groups (more than one module) of the package's import graph."""
    mods = {_module_name(p): p for p in _files(package)}
    graph = {}
    for m, p in mods.items():
        targets = set()
        for _, name in _imports(p):
            while name and name not in mods:  # a name inside a module -> that module
                name = name.rpartition(".")[0]
            if name and name != m:
                targets.add(name)
        graph[m] = sorted(targets)
    index, low, stack, on_stack, groups = {}, {}, [], set(), []

    def visit(v):  # Tarjan's algorithm
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                groups.append(sorted(group))

    for v in graph:
        if v not in index:
            visit(v)
    return sorted(groups)


def test_the_cycle_finder_finds_a_hidden_cycle(tmp_path, monkeypatch):
    pkg = tmp_path / "calib"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from .b import g\n")
    (pkg / "b.py").write_text("def g():\n    from calib.a import f\n")
    (pkg / "c.py").write_text("from . import a\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    assert _cycles("calib") == [["calib.a", "calib.b"]]


@pytest.mark.parametrize("package", [
    pytest.param(p, marks=pytest.mark.xfail(strict=False, reason="cycles being removed"))
    if p in CYCLES_KNOWN else p for p in PACKAGES])
def test_no_import_cycle_inside_a_package(package):
    found = _cycles(package)
    assert not found, f"import cycles in {package}:\n" + "\n".join(" <-> ".join(g) for g in found)
