"""Shared fixtures: small configurations and a store in a temporary folder."""

from __future__ import annotations

import inspect
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

# Keep BLAS to one thread: the suite runs beside other jobs on 2 cores.
os.environ.setdefault("OMP_NUM_THREADS", "1")


def smd_config(**over):
    """A plain-dict configuration of the SMD study (what Hydra would compose)."""
    cfg = {
        "system": {"name": "smd", "mass": 1.0, "stiffness": 1.0, "zeta": 0.15, "damping": None},
        "controller": {"design": "dlqr", "q": None, "r": 1.0, "poles": None, "discrete": True,
                       "force_limit": None},
        "ic": {"name": "smd_fig4_1", "x0": [0.1, 0.0]},
        "sim": {"horizon": 4.0, "samples": 501},
        "store": {"root": "outputs/store"},
        "recording": {"enabled": False, "spawn": False, "application_id": "energyflow"},
        "experiment": None,
        "sweep_id": None,
    }
    for dotted, value in over.items():
        group, key = dotted.split("__")
        cfg[group][key] = value
    return cfg


@pytest.fixture(autouse=True)
def _logging_as_it_was():
    """Each test leaves the root logger's handlers and level as it found them. A test
    that runs Hydra's app in the test process gets Hydra's logging configuration: a
    handler on the stream pytest captured for that test, closed after it; a later test
    whose code logs a line would then print a "Logging error" on its own stderr."""
    import logging

    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    yield
    for handler in root.handlers:
        if handler not in handlers:
            root.removeHandler(handler)
    for handler in handlers:
        if handler not in root.handlers:
            root.addHandler(handler)
    root.setLevel(level)


@pytest.fixture
def store_root(tmp_path: Path) -> Path:
    return tmp_path / "store"


def snapshot(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` with its bytes (empty when root is missing)."""
    if not root.exists():
        return {}
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def run_cli(args: list[str], *, cwd: Path, env: dict | None = None, timeout: float = 240):
    """Run ``python -m pipeline`` in a subprocess; returns CompletedProcess."""
    import subprocess

    full_env = {**os.environ, "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "0", **(env or {})}
    return subprocess.run([sys.executable, "-m", "pipeline", *args], cwd=cwd, env=full_env,
                          capture_output=True, text=True, timeout=timeout)


#: Modules whose use means a test starts processes (``import subprocess`` inside a
#: function counts: its name is among the function's names too).
PROCESS_MODULES = frozenset({"subprocess", "multiprocessing"})


def _code_objects(code):
    """A code object and every one nested in it (inner functions, comprehensions)."""
    yield code
    for const in code.co_consts:
        if inspect.iscode(const):
            yield from _code_objects(const)


def starts_processes(func, seen: set | None = None) -> bool:
    """Whether ``func`` starts processes: it names :data:`PROCESS_MODULES`, or calls a
    function of the test helpers (``tests.*``, followed through one another) that does.

    Read from the functions' code, not run, so that ``-m "not processes"`` selects before
    anything starts; a helper of ``tests/conftest.py`` (``run_cli``) or
    ``tests/conftest_store.py`` (``start``, ``run``) is found like any other.
    """
    func = inspect.unwrap(func)
    code = getattr(func, "__code__", None)
    seen = set() if seen is None else seen
    if code is None or code in seen:
        return False
    seen.add(code)
    names = {name for c in _code_objects(code) for name in c.co_names}
    if names & PROCESS_MODULES:
        return True
    for name in names:
        target = func.__globals__.get(name)
        if inspect.ismodule(target) and target.__name__ in PROCESS_MODULES:
            return True
        if (inspect.isfunction(target) and target.__module__.startswith("tests.")
                and starts_processes(target, seen)):
            return True
    return False


def _fixture_functions(item):
    """The functions of every fixture ``item`` requests (its own and theirs)."""
    info = getattr(item, "_fixtureinfo", None)
    for definitions in (info.name2fixturedefs.values() if info else ()):
        for definition in definitions:
            yield definition.func


def pytest_collection_modifyitems(session, config, items):
    """Markers from what a test uses, then modules with the most ``slow`` tests first.

    ``processes`` goes on every test that starts one, itself, through a helper or
    through a fixture (:func:`starts_processes`); ``s3`` (and ``processes``: moto runs
    in its own process) on every test that takes the ``s3`` fixture of
    ``tests/store/test_store_s3.py``. Modules mark what no code reading can see
    (``notebooks``, ``ray``, joblib's workers) with a ``pytestmark``.

    ``make test`` spreads whole modules over the cores (pytest-xdist, ``--dist
    loadfile``, so a module's fixtures are built once); starting the longest first keeps
    one long module from running alone at the end.
    """
    for item in items:
        if "s3" in item.fixturenames:
            item.add_marker(pytest.mark.s3)
        if item.get_closest_marker("processes") is None and (
                item.get_closest_marker("s3") is not None
                or any(starts_processes(f) for f in [getattr(item, "function", None), *_fixture_functions(item)]
                       if f is not None)):
            item.add_marker(pytest.mark.processes)
    slow: dict[str, int] = {}
    for item in items:
        slow[item.module.__name__] = slow.get(item.module.__name__, 0) + (item.get_closest_marker("slow") is not None)
    items.sort(key=lambda item: -slow[item.module.__name__])
