"""The package's layers, checked from the modules' own imports (every import, also the
ones inside functions): imports point down or sideways, never up, and no module imports
itself back through others. ``analysis`` reads the store: from ``pipeline`` it imports
only the store's public API (``pipeline.io``)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

#: Bottom to top; a module may import from its own layer or any layer below.
LAYERS = ("core", "control", "dynamics", "energy", "systems", "study", "io", "cli")


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """Every ``pipeline...`` module ``path`` imports (a ``from X import name`` of a
    submodule counts as that submodule)."""
    tree = ast.parse(path.read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            for a in node.names:
                candidate = f"{node.module}.{a.name}"
                as_path = ROOT / Path(*candidate.split("."))
                if as_path.with_suffix(".py").exists() or (as_path / "__init__.py").exists():
                    found.add(candidate)
    return {m for m in found if m == "pipeline" or m.startswith("pipeline.")}


def _graph(package: str) -> dict[str, set[str]]:
    return {_module_name(p): _imports(p) for p in sorted((ROOT / package).rglob("*.py"))}


def _layer(module: str) -> int:
    parts = module.split(".")
    if len(parts) < 2 or parts[1] not in LAYERS:
        return len(LAYERS)  # pipeline's own entry modules (__main__, rerun, store shims)
    return LAYERS.index(parts[1])


def test_every_module_lives_in_a_layer():
    stray = [m for m in _graph("pipeline") if _layer(m) == len(LAYERS)
             and m not in ("pipeline", "pipeline.__main__", "pipeline.api", "pipeline.rerun", "pipeline.store")]
    assert not stray, f"modules outside the layers: {stray}"


def test_imports_point_down():
    upward = [f"{m} -> {dep}" for m, deps in _graph("pipeline").items() for dep in deps
              if dep != "pipeline" and _layer(dep) > _layer(m)]
    assert not upward, "upward imports:\n" + "\n".join(upward)


def test_no_import_circle():
    graph = {m: {d for d in deps if d in _graph_cache} for m, deps in _graph_cache.items()}
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        path.append(node)
        for dep in sorted(graph.get(node, ())):
            if dep == node or dep == "pipeline":
                continue
            if state.get(dep) == 1:
                cycle = path[path.index(dep):] + [dep]
                pytest.fail("import circle: " + " -> ".join(cycle))
            if dep not in state:
                visit(dep)
        path.pop()
        state[node] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module)


_graph_cache = _graph("pipeline")


def test_analysis_reads_only_the_store_api():
    leaks = [f"{m} -> {dep}" for m, deps in _graph("analysis").items() for dep in deps
             if not (dep == "pipeline.io" or dep.startswith("pipeline.io."))]
    assert not leaks, "analysis imports beyond the store's API:\n" + "\n".join(leaks)
