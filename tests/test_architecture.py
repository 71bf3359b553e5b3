"""The package's layout rules, read from the source with ``ast``: no import cycle between modules,
no module over 1,000 lines, no class over 500 lines, and the CAD kernel (build123d / OCP) imported
only by ``pipeline/cad/`` and never at module level, so the numpy stages start fast."""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path


import pipeline

ROOT = Path(pipeline.__file__).resolve().parent
MAX_MODULE_LINES = 1000
MAX_CLASS_LINES = 500
KERNEL = ("build123d", "OCP")


def _name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def _is_type_checking(node: ast.AST) -> bool:
    t = node.test if isinstance(node, ast.If) else None
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def _import_nodes(tree: ast.AST, module_level: bool = False):
    """Import statements that run (not under ``if TYPE_CHECKING``); with ``module_level`` only those
    run when the module is imported (not inside functions)."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
            continue
        if module_level and isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            continue
        children = list(ast.iter_child_nodes(node))
        if _is_type_checking(node):
            children = node.orelse
        stack.extend(children)


def _targets(name: str, node: ast.AST) -> list[str]:
    """Absolute names an import statement of module ``name`` refers to (a submodule when the
    imported name is one, else the module it is taken from)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if node.level:
        base = name if MODULES[name].name == "__init__.py" else name.rpartition(".")[0]
        for _ in range(node.level - 1):
            base = base.rpartition(".")[0]
        mod = f"{base}.{node.module}" if node.module else base
    else:
        mod = node.module or ""
    return [f"{mod}.{a.name}" if f"{mod}.{a.name}" in MODULES else mod for a in node.names]


def import_graph() -> dict[str, set[str]]:
    """Module -> the modules of the package it imports (anywhere in its code)."""
    graph = {}
    for name, path in MODULES.items():
        tree = ast.parse(path.read_text(), str(path))
        graph[name] = {t for n in _import_nodes(tree) for t in _targets(name, n)
                       if t in MODULES and t != name}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, on, stack, out = {}, {}, set(), [], []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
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
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_the_import_graph_sees_relative_and_lazy_imports():
    g = import_graph()
    assert "pipeline.kinematics" in g["pipeline.optimizer.bounds"]  # module level, relative
    assert "pipeline.checks" in g["pipeline.build"]  # inside a function
    assert "pipeline.clearance" in g["pipeline.checks.bodies"]  # from .. import clearance


def test_no_two_modules_import_each_other():
    assert cycles(import_graph()) == []


def test_no_module_over_1000_lines():
    big = {n: len(p.read_text().splitlines()) for n, p in MODULES.items()}
    assert {n: k for n, k in big.items() if k > MAX_MODULE_LINES} == {}, "split these by concern"


def test_no_class_over_500_lines():
    big = {}
    for name, path in MODULES.items():
        for c in ast.walk(ast.parse(path.read_text())):
            if isinstance(c, ast.ClassDef) and c.end_lineno - c.lineno + 1 > MAX_CLASS_LINES:
                big[f"{name}.{c.name}"] = c.end_lineno - c.lineno + 1
    assert big == {}


def test_cad_kernel_not_imported_at_module_level():
    """No module imports build123d / OCP when it is itself imported (pipeline/cad/ imports them
    inside the functions that need the kernel; elsewhere only the bench does, to time it)."""
    bad = {}
    for name, path in MODULES.items():
        tree = ast.parse(path.read_text())
        hits = [t for n in _import_nodes(tree, module_level=True) for t in _targets(name, n)
                if t.split(".")[0] in KERNEL]
        if hits:
            bad[name] = hits
    assert bad == {}


def test_importing_any_module_loads_no_cad_kernel():
    """Importing every module of the package (pipeline/cad/ too: its kernel imports are lazy)
    leaves build123d and OCP unloaded, directly or through what the modules import."""
    names = [n for n in MODULES if n != "pipeline.__main__"]  # __main__ runs the CLI
    code = ("import importlib, sys\n"
            f"for n in {names!r}: importlib.import_module(n)\n"
            f"print(sorted(m for m in sys.modules if m.split('.')[0] in {KERNEL!r}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=ROOT.parent)
    assert out.stdout.strip() == "[]", out.stdout


def test_pose_search_knows_nothing_of_processes():
    """The optimizer, with all it imports, reads no fabrication, layer or CAD module: which links
    share a layer comes in as data (``optimize(same_layer=...)``)."""
    g = import_graph()
    seen, todo = set(), ["pipeline.optimizer"]
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo += g[m]
    fab = {m for m in seen if m.startswith(("pipeline.fabrication", "pipeline.layers", "pipeline.parts",
                                            "pipeline.cad", "pipeline.export"))}
    assert fab == set()
