"""The package's layers, checked from the modules' own imports (every import, also the
ones inside functions): imports point down or sideways, never up, and no module imports
itself back through others. ``analysis`` reads the store: from ``pipeline`` it imports
only the store's public API (``pipeline.io``). The command line is a front end: nothing
outside ``pipeline/cli/`` imports it but the ``python -m`` entry shims
(:data:`ENTRY_SHIMS`). No module of ``pipeline`` or ``analysis`` uses another project
module's private name (``from X import _name``, ``X._name``); tests may. Below the
configuration layer a configuration travels typed: no function takes one as a mapping
but the spec's construction and the readers of a run's record (:data:`CONFIG_TAKERS`),
and every system builds from its typed blocks."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

#: Bottom to top; a module may import from its own layer or any layer below.
LAYERS = ("core", "control", "dynamics", "energy", "systems", "study", "io", "config", "cli")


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


#: The ``python -m`` entries that only forward to a command-line ``main``: the one
#: exception to "nothing outside pipeline/cli/ imports pipeline.cli".
ENTRY_SHIMS = {"pipeline.__main__": "pipeline.cli.app", "pipeline.rerun": "pipeline.cli.replay",
               "pipeline.store": "pipeline.cli.catalog"}


def _is_cli(module: str) -> bool:
    return module == "pipeline.cli" or module.startswith("pipeline.cli.")


def test_nothing_outside_the_cli_imports_it():
    """The command line sits on top: :mod:`pipeline.api`, the layers and ``analysis``
    reach what they share with it below it (pipeline.config, pipeline.io.writer)."""
    graph = {**_graph("pipeline"), **_graph("analysis")}
    leaks = [f"{m} -> {dep}" for m, deps in graph.items() if not _is_cli(m) and m not in ENTRY_SHIMS
             for dep in sorted(deps) if _is_cli(dep)]
    assert not leaks, "imports of the command line from outside pipeline/cli/:\n" + "\n".join(leaks)


@pytest.mark.parametrize("shim", sorted(ENTRY_SHIMS))
def test_the_entry_shims_only_forward_to_a_cli_main(shim):
    """Each shim imports ``main`` from its command-line module and nothing else of the
    project, and defines nothing: it is ``python -m`` glue, not a way around the rule."""
    path = ROOT / Path(*shim.split(".")).with_suffix(".py")
    tree = ast.parse(path.read_text())
    imports = [(node.module, [a.name for a in node.names]) for node in ast.walk(tree)
               if isinstance(node, ast.ImportFrom)]
    assert imports == [(ENTRY_SHIMS[shim], ["main"])], imports
    assert not any(isinstance(node, (ast.Import, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))
                   for node in ast.walk(tree))


# ------------------------------------------------------------------ private names
def _project_module(name: str) -> bool:
    return name.split(".")[0] in ("pipeline", "analysis")


def _is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _is_module(dotted: str) -> bool:
    as_path = ROOT / Path(*dotted.split("."))
    return as_path.with_suffix(".py").exists() or (as_path / "__init__.py").exists()


def _dotted(node: ast.AST) -> list[str] | None:
    """``a.b.c`` of an attribute chain on a name, as its parts; None for anything else."""
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if not isinstance(node, ast.Name):
        return None
    return [node.id, *reversed(parts)]


def private_uses(source: str, *, module: str) -> list[str]:
    """Where ``source`` (the text of project module ``module``) uses a private name of
    another project module: ``from X import _name`` (also ``_name`` a private
    submodule), ``import X._mod``, and ``X._name`` on a name bound to a project module
    (``import X``, ``import X as m``, ``from P import X`` of a submodule)."""
    tree = ast.parse(source)
    found: list[str] = []
    bound: dict[str, str] = {}  # local name -> the project module it is bound to
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if not _project_module(alias.name):
                    continue
                parts = alias.name.split(".")
                if any(_is_private(p) for p in parts):
                    found.append(f"line {node.lineno}: import {alias.name}")
                if alias.asname:
                    bound[alias.asname] = alias.name
                else:
                    bound[parts[0]] = parts[0]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0 and _project_module(node.module):
            if node.module == module:
                continue  # a module's own names
            if any(_is_private(p) for p in node.module.split(".")):
                found.append(f"line {node.lineno}: from {node.module} import ...")
            for alias in node.names:
                if _is_private(alias.name):
                    found.append(f"line {node.lineno}: from {node.module} import {alias.name}")
                elif _is_module(f"{node.module}.{alias.name}"):
                    bound[alias.asname or alias.name] = f"{node.module}.{alias.name}"
    for node in ast.walk(tree):
        if not isinstance(node, ast.Attribute) or not _is_private(node.attr):
            continue
        parts = _dotted(node)
        if parts is None or parts[0] not in bound:
            continue
        # The longest module the chain names before its private attribute.
        chain = bound[parts[0]].split(".") + parts[1:-1]
        owner = next((".".join(chain[:i]) for i in range(len(chain), 0, -1) if _is_module(".".join(chain[:i]))),
                     None)
        if owner is not None and owner == ".".join(chain) and owner != module:
            found.append(f"line {node.lineno}: {'.'.join(parts)}")
    return found


def test_no_module_imports_another_modules_private_name():
    """A name shared between modules is public (no underscore, a docstring) or lives
    where it belongs; ``pipeline`` and ``analysis`` are checked, the tests may look
    inside."""
    leaks = []
    for package in ("pipeline", "analysis"):
        for path in sorted((ROOT / package).rglob("*.py")):
            leaks += [f"{_module_name(path)}: {use}"
                      for use in private_uses(path.read_text(), module=_module_name(path))]
    assert not leaks, "private names used across modules:\n" + "\n".join(leaks)


@pytest.mark.parametrize("source, flagged", [
    ("from pipeline.energy.crossings import _x\n", True),
    ("from pipeline.energy.crossings import SubGrid as _grid\n", False),
    ("import pipeline.io.store as st\nst._hidden()\n", True),
    ("import pipeline.io.store\npipeline.io.store._hidden()\n", True),
    ("from pipeline.io import store\nstore._hidden\n", True),
    ("from pipeline.io import store\nstore.Store()._cache\n", False),  # an object's, not the module's
    ("from hydra._internal.utils import run_and_report\n", False),  # not a project module
    ("from pipeline.study.build import __doc__\n", False),
    ("def f(self):\n    return self._x\n", False),
])
def test_private_uses_flags_what_it_should(source, flagged):
    """The check itself: a private name of another project module is flagged, however it
    is reached; an object's private attribute, a third party's or a dunder is not."""
    assert bool(private_uses(source, module="pipeline.some.module")) is flagged


def test_a_modules_own_private_names_are_its_own():
    assert private_uses("from pipeline.io.store import _hidden\n", module="pipeline.io.store") == []
    assert private_uses("import pipeline.io.store as st\nst._hidden\n", module="pipeline.io.store") == []


def test_analysis_reads_only_the_store_api():
    leaks = [f"{m} -> {dep}" for m, deps in _graph("analysis").items() for dep in deps
             if not (dep == "pipeline.io" or dep.startswith("pipeline.io."))]
    assert not leaks, "analysis imports beyond the store's API:\n" + "\n".join(leaks)


#: The one module below the CLI that turns a composed configuration (OmegaConf's
#: DictConfig) into plain data: :func:`pipeline.study.spec.plain_config`.
CONFIG_EDGE = {"pipeline.study.spec"}


def _third_party_imports(path: Path, package: str) -> list[tuple[str, tuple[str, ...]]]:
    """Every import of ``package`` (or a submodule) in ``path``: (module, names imported)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found += [(a.name, ()) for a in node.names if a.name.split(".")[0] == package]
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == package:
            found.append((node.module, tuple(a.name for a in node.names)))
    return found


def test_no_hydra_or_dictconfig_below_the_configuration_layer():
    """Below ``pipeline.config`` (composing, for the CLI and the API) nothing composes a
    configuration or holds a DictConfig: Hydra is the configuration layer's and the CLI's,
    and OmegaConf appears only as the schemas' ``MISSING`` sentinel (a required
    field of a dataclass the CLI registers) and in the one module that makes a composed
    configuration plain (:data:`CONFIG_EDGE`); everything else reads the typed spec."""
    leaks = []
    for path in sorted((ROOT / "pipeline").rglob("*.py")):
        module = _module_name(path)
        if _layer(module) >= LAYERS.index("config"):  # composing, the CLI, the entry modules
            continue
        leaks += [f"{module} imports {name}" for name, _ in _third_party_imports(path, "hydra")]
        for name, names in _third_party_imports(path, "omegaconf"):
            if module in CONFIG_EDGE or (name == "omegaconf" and names == ("MISSING",)):
                continue
            leaks.append(f"{module} imports {name} {', '.join(names)}".rstrip())
    assert not leaks, "Hydra or OmegaConf below the configuration layer:\n" + "\n".join(leaks)


#: Below the configuration layer, the functions that take a configuration as a mapping:
#: those that make the typed spec of it (its construction, and the entries that accept a
#: configuration in place of a spec and make one), and the readers of a run's record
#: (the plain configuration a run keeps for its ``config_json`` and config columns).
CONFIG_TAKERS = {
    "pipeline.study.spec": {"plain_config", "spec_from_config"},
    "pipeline.study.build": {"_spec", "check_study", "build_study"},
    "pipeline.study.crossover": {"_study_spec", "compute_energy", "crossover_by_root"},
    "pipeline.study.result": {"recorded_config"},
    "pipeline.io.tables": {"config_columns", "runs_table"},
    "pipeline.io.writer": {"_write_chunks"},
    "pipeline.io.store": {"store_for_writing"},
}

#: The names the project gives a configuration mapping.
CONFIG_NAMES = {"cfg", "plain", "config", "configs", "sys_cfg"}


def config_parameters(source: str) -> list[tuple[str, str]]:
    """(function, parameter) for every parameter of ``source``'s functions that is named as
    a configuration and not typed otherwise (no annotation, or one naming ``Mapping``,
    ``dict`` or ``Any``)."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        args = node.args
        for arg in [*args.posonlyargs, *args.args, *args.kwonlyargs]:
            if arg.arg not in CONFIG_NAMES:
                continue
            note = ast.unparse(arg.annotation) if arg.annotation is not None else ""
            if not note or any(word in note for word in ("Mapping", "dict", "Any")):
                found.append((node.name, arg.arg))
    return found


def test_no_configuration_dict_below_the_configuration_layer():
    """Below ``pipeline.config`` a configuration travels typed (the StudySpec and its
    blocks): no function takes one as a mapping but those of :data:`CONFIG_TAKERS`."""
    leaks = []
    for path in sorted((ROOT / "pipeline").rglob("*.py")):
        module = _module_name(path)
        if _layer(module) >= LAYERS.index("config"):
            continue
        allowed = CONFIG_TAKERS.get(module, set())
        leaks += [f"{module}.{fn}({arg})" for fn, arg in config_parameters(path.read_text()) if fn not in allowed]
    assert not leaks, "functions taking a configuration mapping below the configuration layer:\n" + "\n".join(leaks)


@pytest.mark.parametrize(("source", "flagged"), [
    ("def build(self, cfg): ...", [("build", "cfg")]),
    ("def build(self, cfg: Mapping[str, Any]): ...", [("build", "cfg")]),
    ("def f(*, plain: dict): ...", [("f", "plain")]),
    ("def f(*, config: DisturbanceConfig, system: SMDSystemConfig): ...", []),
    ("def f(*, spec: StudySpec, values: dict): ...", []),
])
def test_config_parameters_flags_what_it_should(source, flagged):
    assert config_parameters(source) == flagged


def _keywords(function) -> set[str]:
    import inspect

    params = inspect.signature(function).parameters.values()
    assert all(p.kind is inspect.Parameter.KEYWORD_ONLY for p in params), function
    return {p.name for p in params}


def test_every_system_builds_from_its_typed_blocks():
    """Every registered system's :meth:`~pipeline.systems.base.System.build` takes the
    typed ``system`` and ``ic`` blocks, and its optional ``size_hint`` and
    ``disturbance_inputs`` their typed blocks, all by keyword (no configuration dict)."""
    from pipeline.systems import registry

    for name, system in registry().items():
        assert _keywords(system.build) == {"system", "ic"}, name
        if hasattr(system, "size_hint"):
            assert _keywords(system.size_hint) == {"system"}, name
        if hasattr(system, "disturbance_inputs"):
            assert _keywords(system.disturbance_inputs) == {"disturbance", "parts"}, name
