"""Energy-flow analysis of controlled structures (McAlister 1994, reproduced exactly).

One subpackage per layer, imports pointing only down (``tests/integration/test_architecture.py``):

- :mod:`pipeline.core`: primitives (components and ports) and numerical kernels;
- :mod:`pipeline.control`: feedback designs;
- :mod:`pipeline.dynamics`: loops and their exact simulation;
- :mod:`pipeline.energy`: integrator, crossings, gross split, ledger, allocation;
- :mod:`pipeline.systems`: one module or package per physical system (plug-ins);
- :mod:`pipeline.study`: a configuration built, simulated and accounted;
- :mod:`pipeline.io`: schema, tables, store, recording;
- :mod:`pipeline.config`: the configuration's folders, typed schemas and composition;
- :mod:`pipeline.cli`: the app, batches, reruns.

See "Conventions" in docs/concepts.md for signs, units, state order and the store.

``pipeline.__version__`` is the installed distribution's version (``energyflow``, from
its metadata: ``pyproject.toml`` is the one place it is written), looked up on first use.
"""


def __getattr__(name: str):
    # PEP 562: the metadata lookup is made when the version is asked for, not on import.
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version

        try:
            value = version("energyflow")
        except PackageNotFoundError:  # a source tree on sys.path, never installed
            value = "0+unknown"
        globals()["__version__"] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
