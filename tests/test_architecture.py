"""The layers of docs/architecture.md, checked on every import in streamest/ (module top and inside
functions): an import points down the table, and the two estimators never import each other."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "streamest"

# Layer of each top-level module or package of streamest (docs/architecture.md).
LAYER = {
    "effects": 0, "model": 0, "parts": 0, "__version__": 0,
    "config": 1, "telemetry": 1, "serialise": 1, "outputs": 1, "defaults": 1,
    "spec": 2, "report": 2,
    "preprocess": 3, "sim": 3, "importer": 3,
    "ekf": 4, "interval_method": 4,
    "estimators": 5,
    "workflows": 6, "regression": 6, "live": 6,
    "api": 7, "cli": 7, "__init__": 7, "__main__": 7,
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
