"""The shape of the pipeline package, read from its source (AST): no import cycle between
its modules (function-local imports and the package's lazy re-exports included), no
private name taken from another module, every function shorter than 80 lines, and the
stage registry in the order of ``STAGES``."""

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


def _lazy_targets(module: str, tree: ast.Module) -> list[str]:
    """Modules named in a ``calib.lazy.attach(__name__, {...})`` re-export map."""
    out = []
    for node in ast.walk(tree):
        if (isinstance(node, ast.Call) and getattr(node.func, "id", "") == "attach"
                and len(node.args) == 2 and isinstance(node.args[1], ast.Dict)):
            for v in node.args[1].values:
                rel = ast.ImportFrom(module=v.value.lstrip("."), level=1, names=[])
                out.append(_absolute(module, rel))
    return out


def _imports(module: str) -> list[tuple[str, list[str], int]]:
    """(imported module, imported names, line) for every import anywhere in ``module``."""
    tree = ast.parse(MODULES[module].read_text())
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, [], node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            out.append((_absolute(module, node), [a.name for a in node.names], node.lineno))
    out += [(m, [], 0) for m in _lazy_targets(module, tree)]
    return out


def _internal_edges() -> dict[str, set[str]]:
    """module -> pipeline modules it imports (``from . import x`` counts as module x)."""
    edges: dict[str, set[str]] = {m: set() for m in MODULES}
    for m in MODULES:
        for target, names, _ in _imports(m):
            subs = [f"{target}.{n}" for n in names if f"{target}.{n}" in MODULES]
            if subs:
                edges[m].update(subs)
            elif target in MODULES and target != PACKAGE:
                edges[m].add(target)
    return edges


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (or a self-import)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in edges[v]:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_the_import_graph_has_edges_and_no_cycle():
    edges = _internal_edges()
    # the check sees the graph: the driver reaches every stage through the registry
    assert {"pipeline.run", "pipeline.context"} <= set(edges)
    assert "pipeline.stages" in edges["pipeline.run"]
    assert {f"pipeline.stages.{s}" for s in ("vision", "report")} <= edges["pipeline.stages"]
    assert _cycles(edges) == []


def test_the_cycle_check_finds_a_planted_cycle():
    edges = _internal_edges()
    edges["pipeline.context"] = edges["pipeline.context"] | {"pipeline.stages.vision"}
    assert any("pipeline.context" in c and "pipeline.stages.vision" in c
               for c in _cycles(edges))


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
    if module == "pipeline.commands":  # the command line prints; nothing else does
        return
    tree = ast.parse(MODULES[module].read_text())
    calls = [n.lineno for n in ast.walk(tree) if isinstance(n, ast.Call)
             and getattr(n.func, "id", "") == "print"]
    assert calls == []


def test_registry_runs_the_stages_in_order():
    from pipeline.options import STAGES
    from pipeline.stages import REGISTRY

    assert tuple(REGISTRY) == STAGES
