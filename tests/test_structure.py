"""The layout rules of docs/architecture.md, checked on the code:

- no function of the project is 80 lines or longer (tests and benchmarks aside);
- the library packages (calib, vision, handeye, synthetic_images) never call ``print``;
- argparse is imported only by the app package (``elastocal``);
- every package folder has an ``__init__`` whose docstring is its index, and an index
  that lists its modules ("Modules") names every one of them;
- every command is one module of ``elastocal/commands/`` that registers exactly the
  command :data:`elastocal.cli.COMMANDS` maps to it, and every such module is in the map.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LIBRARIES = ("calib", "vision", "handeye", "synthetic_images")
PACKAGES = LIBRARIES + ("pipeline", "elastocal")
MAX_FUNCTION_LINES = 80


def _files(packages):
    return [p for pkg in packages for p in sorted((ROOT / pkg).rglob("*.py"))]


def _long_functions(paths) -> list[str]:
    """``file:line name n lines`` of every function longer than MAX_FUNCTION_LINES."""
    long = []
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long.append(f"{path.name}:{node.lineno} {node.name} {n} lines")
    return long


def test_no_function_is_80_lines_or_longer():
    assert _long_functions(_files(PACKAGES)) == []


def test_the_rule_sees_a_long_function(tmp_path):
    # the scan above must find a long method inside a class (else it passes on anything)
    body = "\n".join(f"        x{i} = {i}" for i in range(MAX_FUNCTION_LINES))
    f = tmp_path / "mod.py"
    f.write_text(f"class A:\n    def f(self):\n{body}\n\n\ndef g():\n    return 1\n")
    assert _long_functions([f]) == [f"mod.py:2 f {MAX_FUNCTION_LINES + 1} lines"]


def test_libraries_never_print_nor_parse_arguments():
    bad = []
    for path in _files(LIBRARIES):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "print":
                bad.append(f"{path.relative_to(ROOT)}:{node.lineno} print")
            if isinstance(node, ast.Import | ast.ImportFrom):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module]
                if "argparse" in names:
                    bad.append(f"{path.relative_to(ROOT)}:{node.lineno} argparse")
    assert bad == []


def test_every_package_folder_has_an_index():
    missing = []
    for pkg in PACKAGES:
        for folder in [ROOT / pkg, *sorted(p for p in (ROOT / pkg).rglob("*") if p.is_dir())]:
            if folder.name == "__pycache__" or not list(folder.glob("*.py")):
                continue
            init = folder / "__init__.py"
            doc = ast.get_docstring(ast.parse(init.read_text())) if init.exists() else None
            if not doc:
                missing.append(str(folder.relative_to(ROOT)))
    assert missing == []


def _unlisted_modules(folder: Path) -> list[str]:
    """Modules of ``folder`` its index does not name, when the index lists modules."""
    import re

    doc = ast.get_docstring(ast.parse((folder / "__init__.py").read_text())) or ""
    if "Modules" not in doc:
        return []
    words = set(re.findall(r"[A-Za-z_][A-Za-z0-9_]*", doc))
    return [f"{folder.relative_to(ROOT)}/{p.name}" for p in sorted(folder.glob("*.py"))
            if p.stem != "__init__" and p.stem not in words]


def test_a_module_index_names_every_module():
    missing = []
    for pkg in PACKAGES:
        for init in sorted((ROOT / pkg).rglob("__init__.py")):
            missing += _unlisted_modules(init.parent)
    assert missing == []


def test_unlisted_module_is_found(tmp_path, monkeypatch):
    """The check itself: a module the index does not name is reported."""
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "__init__.py").write_text('"""Index.\n\nModules:\n\n- ``alpha``: one.\n"""\n')
    for name in ("alpha", "beta"):
        (tmp_path / "pkg" / f"{name}.py").write_text('"""A module."""\n')
    assert _unlisted_modules(tmp_path / "pkg") == ["pkg/beta.py"]


class _Recorder:
    """A stand-in for argparse's subparsers action: records the commands registered."""

    def __init__(self):
        self.names = []
        self._real = argparse.ArgumentParser().add_subparsers()

    def add_parser(self, name, **kw):
        self.names.append(name)
        return self._real.add_parser(name, **kw)


def test_one_module_per_command_and_the_map_is_complete():
    from elastocal.cli import COMMANDS

    shared = {"__init__", "options", "inputs", "argtypes"}
    modules = {p.stem for p in (ROOT / "elastocal" / "commands").glob("*.py")} - shared
    assert {m.rsplit(".", 1)[1] for m in COMMANDS.values()} == modules
    for name, module in COMMANDS.items():
        rec = _Recorder()
        importlib.import_module(module).register(rec)
        assert rec.names == [name], (module, rec.names)


@pytest.mark.parametrize("question,path", [
    ("a pose table is read", "calib/tables/posetable.py"),
    ("the calibrate command", "elastocal/commands/calibrate.py"),
])
def test_architecture_page_answers_in_one_hop(question, path):
    text = (ROOT / "docs" / "architecture.md").read_text()
    assert path in text, question
    assert (ROOT / path).exists()
