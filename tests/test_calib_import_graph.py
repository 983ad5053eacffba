"""calib's import graph, read from the source (AST), imports inside functions included.

Two house rules that Python itself does not enforce: no import cycle among calib's modules
(a function-local import only hides one: the modules still need each other), and no
private (``_name``) module or name imported from another module. The graph counts what an
import statement runs: ``from .a.b import f`` needs module ``a.b`` and also the package
``a`` (its ``__init__`` runs first), unless the importer is itself inside ``a`` -- stricter
than the per-package cycle test of tests/test_layers.py, which follows the named module only.

    python tests/test_calib_import_graph.py     # prints the graph's cycles and private imports
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def modules(root: Path, package: str) -> dict[str, tuple[Path, bool]]:
    """Dotted module name -> (file, is_package) of every module in ``package``."""
    out = {}
    for path in sorted((root / package).rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        out[".".join(parts[:-1] if is_pkg else parts)] = (path, is_pkg)
    return out


def _ancestors(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def _is_private(word: str) -> bool:
    return word.startswith("_") and not word.startswith("__")


def imports_of(name: str, path: Path, is_pkg: bool, mods: dict) -> tuple[set[str], list[str]]:
    """Modules of ``mods`` that importing ``name`` may run (module level and inside
    functions), and the private names or modules it imports from other modules."""
    here = name.split(".") if is_pkg else name.split(".")[:-1]
    targets: set[str] = set()
    private: list[str] = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found = [(a.name, None) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = ".".join(here[: len(here) - node.level + 1] + ([node.module] if node.module else [])
                            ) if node.level else node.module
            found = [(f"{base}.{a.name}", None) if f"{base}.{a.name}" in mods else (base, a.name)
                     for a in node.names]
        else:
            continue
        for module, attr in found:
            if module not in mods:
                continue
            where = f"{path.relative_to(ROOT)}:{node.lineno}"
            if module != name and any(_is_private(w) for w in module.split(".")):
                private.append(f"{where} imports module {module}")
            if attr is not None and _is_private(attr) and module != name:
                private.append(f"{where} imports {module}.{attr}")
            mine = set(_ancestors(name)) | {name}
            targets |= {m for m in [*_ancestors(module), module] if m in mods and m not in mine}
    return targets, list(dict.fromkeys(private))


def import_graph(package: str = "calib") -> tuple[dict[str, set[str]], list[str]]:
    mods = modules(ROOT, package)
    graph, private = {}, []
    for name, (path, is_pkg) in mods.items():
        graph[name], priv = imports_of(name, path, is_pkg, mods)
        private += priv
    return graph, private


def unorderable(graph: dict[str, set[str]]) -> list[str]:
    """Modules no import order can place (Kahn's algorithm: repeatedly remove the modules
    that import nothing left): those on a cycle and those that import one; [] without
    cycles."""
    left = {m: set(t) for m, t in graph.items()}
    while True:
        free = [m for m, t in left.items() if not t & left.keys()]
        if not free:
            return sorted(left)
        for m in free:
            del left[m]


def test_the_graph_sees_a_planted_cycle():
    # the check must be able to fail: a two-module cycle, and a module that imports it
    assert unorderable({"a": {"b"}, "b": {"a"}, "c": {"a"}, "d": set()}) == ["a", "b", "c"]
    assert unorderable({"a": {"b"}, "b": set()}) == []
    graph, _ = import_graph("calib")
    assert "calib.effects.base" in graph["calib.effects.backlash"]
    assert "calib.effects" in graph["calib.lab.diagnose.candidates"]  # package __init__ counts


def test_no_import_cycle_inside_calib():
    graph, _ = import_graph("calib")
    assert unorderable(graph) == []


def test_no_private_name_imported_across_calib_modules():
    _, private = import_graph("calib")
    assert private == []


if __name__ == "__main__":
    g, priv = import_graph(sys.argv[1] if len(sys.argv) > 1 else "calib")
    print(f"{len(g)} modules, {sum(len(v) for v in g.values())} import edges")
    for m in unorderable(g):
        print("on or behind an import cycle:", m)
    for p in priv:
        print("private:", p)
