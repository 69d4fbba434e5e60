"""The layers of docs/architecture.md, checked on every import in streamest/ (module top and inside
functions): an import points down the table, and the two estimators never import each other."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "streamest"

# Layer of each top-level module or package of streamest (docs/architecture.md).
LAYER = {
    "effects": 0, "model": 0, "channels": 0, "parts": 0, "version": 0,
    "config": 1, "telemetry": 1, "serialise": 1, "outputs": 1, "defaults": 1,
    "spec": 2,
    "preprocess": 3, "sim": 3, "importer": 3,
    "ekf": 4, "interval_method": 4,
    "estimators": 5,
    "workflows": 6, "regression": 6, "live": 6,
    "report": 7,
    "api": 8, "cli": 8, "__init__": 8, "__main__": 8,
}
ESTIMATORS = {"ekf", "interval_method"}


def _imports():
    """(file, line, importer's top-level name, imported top-level name) of every relative import."""
    for f in sorted(PACKAGE.rglob("*.py")):
        rel = f.relative_to(PACKAGE).with_suffix("").parts
        pkg = ["streamest", *rel[:-1]]
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level:
                base = pkg[:len(pkg) - (node.level - 1)]
                name = base + (node.module.split(".") if node.module else [])
                for target in [name[1]] if len(name) > 1 else [a.name for a in node.names]:
                    yield f.relative_to(PACKAGE.parent), node.lineno, rel[0], target
            elif isinstance(node, ast.Import):
                for a in node.names:
                    parts = a.name.split(".")
                    if parts[0] == "streamest" and len(parts) > 1:
                        yield f.relative_to(PACKAGE.parent), node.lineno, rel[0], parts[1]


def test_every_module_has_a_layer():
    names = {p.stem if p.is_file() else p.name for p in PACKAGE.iterdir()
             if (p.suffix == ".py" or (p.is_dir() and (p / "__init__.py").is_file()))}
    assert names <= set(LAYER), f"give these a layer in LAYER and docs/architecture.md: {sorted(names - set(LAYER))}"


def test_imports_point_down_the_layers():
    assert sum(1 for _ in _imports()) > 300  # every module's imports are read, not none
    up = [f"{f}:{line}: {src} (layer {LAYER[src]}) imports {dst} (layer {LAYER[dst]})"
          for f, line, src, dst in _imports() if dst != src and LAYER[dst] > LAYER[src]]
    assert not up, "\n".join(up)


def test_the_estimators_do_not_import_each_other():
    cross = [f"{f}:{line}: {src} imports {dst}" for f, line, src, dst in _imports()
             if src in ESTIMATORS and dst in ESTIMATORS and src != dst]
    assert not cross, "\n".join(cross)


def _modules() -> dict[str, Path]:
    """Dotted module name -> file, for every module of the package (a package is its __init__)."""
    out = {}
    for f in PACKAGE.rglob("*.py"):
        parts = ("streamest",) + f.relative_to(PACKAGE).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = f
    return out


def _edges():
    """(importer, imported, line, the names, inside a function) for every import of a streamest module."""
    mods = _modules()
    for name, f in sorted(mods.items()):
        is_pkg = f.name == "__init__.py"
        pkg = name.split(".") if is_pkg else name.split(".")[:-1]
        tree = ast.parse(f.read_text())
        inner = {id(n) for fn in ast.walk(tree) if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef))
                 for n in ast.walk(fn) if isinstance(n, (ast.Import, ast.ImportFrom))}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level:
                base = pkg[:len(pkg) - (node.level - 1)] + (node.module.split(".") if node.module else [])
                for a in node.names:
                    sub = ".".join(base + [a.name])
                    target = sub if sub in mods else ".".join(base)
                    yield name, target, node.lineno, a.name, id(node) in inner
            elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("streamest"):
                for a in node.names:
                    sub = f"{node.module}.{a.name}"
                    yield name, sub if sub in mods else node.module, node.lineno, a.name, id(node) in inner
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("streamest"):
                        yield name, a.name, node.lineno, a.name, id(node) in inner


def test_no_import_circles():
    """No two modules import each other, directly or around a circle (anywhere in the file)."""
    graph: dict[str, set[str]] = {}
    for src, dst, *_ in _edges():
        if src != dst:
            graph.setdefault(src, set()).add(dst)
    index, low, stack, on, circles = {}, {}, [], set(), []

    def visit(v):  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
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
                circles.append(sorted(comp))

    for v in list(graph):
        if v not in index:
            visit(v)
    assert len(graph) > 100  # the graph is read, not empty
    assert not circles, "import circles: " + "; ".join(" <-> ".join(c) for c in circles)


def test_no_private_name_is_imported_across_modules():
    bad = [f"{src}:{line} imports {name} from {dst}" for src, dst, line, name, _inner in _edges()
           if name.startswith("_") and not name.startswith("__")]
    assert not bad, "\n".join(bad)


def _listed_inner_imports() -> set[tuple[str, str]]:
    """(file, module) pairs of the table "Imports inside functions" in docs/architecture.md."""
    text = (PACKAGE.parent / "docs" / "architecture.md").read_text()
    section = text.split("## Imports inside functions", 1)[1].split("\n## ", 1)[0]
    out = set()
    for row in section.splitlines():
        cells = [c.strip() for c in row.strip().strip("|").split("|")]
        if len(cells) >= 3 and cells[0].startswith("`streamest/"):
            for mod in cells[1].split(","):
                out.add((cells[0].strip("`"), mod.strip().strip("`")))
    return out


def test_every_import_inside_a_function_below_the_entry_layer_is_listed_with_its_reason():
    found = set()
    for f in sorted(PACKAGE.rglob("*.py")):
        rel = f.relative_to(PACKAGE)
        if LAYER[rel.with_suffix("").parts[0]] >= LAYER["api"]:
            continue
        tree = ast.parse(f.read_text())
        for fn in ast.walk(tree):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for node in ast.walk(fn):
                    if isinstance(node, ast.ImportFrom):
                        found.add((f"streamest/{rel}", "." * node.level + (node.module or "")))
                    elif isinstance(node, ast.Import):
                        found |= {(f"streamest/{rel}", a.name) for a in node.names}
    listed = _listed_inner_imports()
    assert found, "no import inside a function was read"
    assert found <= listed, "list these in docs/architecture.md, Imports inside functions, with the reason: " + \
        ", ".join(f"{f}: {m}" for f, m in sorted(found - listed))
    assert listed <= found, "no longer inside a function, drop from docs/architecture.md: " + \
        ", ".join(f"{f}: {m}" for f, m in sorted(listed - found))


def test_the_api_lists_every_public_function():
    import inspect

    import streamest
    import streamest.api as api

    public = {n for n, v in vars(api).items() if not n.startswith("_") and inspect.isfunction(v)
              and v.__module__ == "streamest.api"}
    assert len(public) >= 10 and public <= set(api.__all__), sorted(public - set(api.__all__))
    ns: dict = {}
    exec("from streamest.api import *", ns)  # every name of __all__ imports, the lazy one too
    assert set(api.__all__) <= set(ns) and ns["SimulationResult"].__name__ == "SimulationResult"
    assert set(streamest.__all__) == set(api.__all__) | {"__version__"}
