"""The shape of the pipeline package, read from its source (AST): no private name taken
from another module (function-local imports included), every function shorter than 80
lines, no print outside the command line, and the stage registry in the order of
``STAGES``. (Import cycles: tests/test_layers.py, for every package.)"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "pipeline"
MAX_FUNCTION_LINES = 80  # the house rule: a function past ~80 lines is split into its steps


def _modules() -> dict[str, Path]:
    out = {}
    for p in sorted((ROOT / PACKAGE).rglob("*.py")):
        parts = list(p.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


MODULES = _modules()


def _package_of(module: str) -> str:
    path = MODULES[module]
    return module if path.name == "__init__.py" else module.rsplit(".", 1)[0]


def _absolute(module: str, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = _package_of(module).split(".")
    base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(module: str) -> list[tuple[str, list[str], int]]:
    """(imported module, imported names, line) for every import anywhere in ``module``."""
    tree = ast.parse(MODULES[module].read_text())
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, [], node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            out.append((_absolute(module, node), [a.name for a in node.names], node.lineno))
    return out


def test_no_private_name_from_another_module():
    bad = []
    for m in MODULES:
        for target, names, line in _imports(m):
            private = [n for n in names + target.split(".")
                       if n.startswith("_") and not n.startswith("__")]
            if private:
                bad.append(f"{MODULES[m].relative_to(ROOT)}:{line}: {target} {private}")
    assert bad == []


def test_every_function_is_shorter_than_80_lines():
    long = []
    for path in MODULES.values():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1
                if n >= MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} {n} lines")
    assert long == []


@pytest.mark.parametrize("module", sorted(MODULES))
def test_library_modules_do_not_print(module):
    # the command line (elastocal/commands/run.py) prints; nothing in pipeline does
    tree = ast.parse(MODULES[module].read_text())
    calls = [n.lineno for n in ast.walk(tree) if isinstance(n, ast.Call)
             and getattr(n.func, "id", "") == "print"]
    assert calls == []


def test_registry_runs_the_stages_in_order():
    from pipeline.options import STAGES
    from pipeline.stages import REGISTRY

    assert tuple(REGISTRY) == STAGES
