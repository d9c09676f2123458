"""The code's structure (docs/architecture.md): no import circle between the modules of app/ and solver/, lazy
imports inside functions included; nothing in solver/ imports app/; no module over 600 lines."""
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("app", "solver")
MAX_LINES = 600


def _modules() -> dict:
    """{dotted name: path} of every module of the packages (a package's __init__ under the package's name)."""
    mods = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).glob("*.py")):
            mods[pkg if path.name == "__init__.py" else f"{pkg}.{path.stem}"] = path
    return mods


def import_graph() -> dict:
    """{module: {imported module: line}} over every import statement of each module, at any depth: `from . import
    x` and `from .x import y` name the module x, `from solver import Params` the package solver."""
    mods = _modules()
    graph = {m: {} for m in mods}
    for m, path in mods.items():
        pkg = m.split(".")[0]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            targets = []
            if isinstance(node, ast.ImportFrom):
                base = (f"{pkg}.{node.module}" if node.module else pkg) if node.level else node.module
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            for t in targets:
                if t in mods and t != m:
                    graph[m].setdefault(t, node.lineno)
    return graph


def circles(graph: dict) -> list:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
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

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_the_circle_finder_finds_a_circle():
    assert circles({"a": {"b": 1}, "b": {"c": 2}, "c": {"a": 3}, "d": {"a": 4}}) == [["a", "b", "c"]]
    assert circles({"a": {"b": 1}, "b": {}}) == []


def test_no_import_circle_between_modules_lazy_imports_included():
    graph = import_graph()
    assert graph["app.validate_cli"]  # the graph sees imports (the command line imports its validations)
    found = circles(graph)
    assert not found, "; ".join(" <-> ".join(c) + ": " + ", ".join(f"{a} line {graph[a][b]} imports {b}"
                                                                    for a in c for b in graph[a] if b in c)
                                for c in found)


def test_the_solver_imports_nothing_of_the_app():
    graph = import_graph()
    assert not [(m, t) for m, ts in graph.items() if m.startswith("solver") for t in ts if t.startswith("app")]


def test_no_module_over_600_lines():
    long = {m: n for m, p in _modules().items() if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long
