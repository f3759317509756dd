"""Energy-flow analysis of controlled structures (McAlister 1994, reproduced exactly).

One subpackage per layer, imports pointing only down (``tests/test_architecture.py``):

- :mod:`pipeline.core`: primitives (components and ports) and numerical kernels;
- :mod:`pipeline.control`: feedback designs;
- :mod:`pipeline.dynamics`: loops and their exact simulation;
- :mod:`pipeline.energy`: integrator, crossings, gross split, ledger, allocation;
- :mod:`pipeline.systems`: one module or package per physical system (plug-ins);
- :mod:`pipeline.study`: a configuration built, simulated and accounted;
- :mod:`pipeline.io`: schema, tables, store, recording;
- :mod:`pipeline.cli`: the app, batches, reruns.

See the README's "Conventions" section for signs, units, state order and the store.
"""

__version__ = "0.1.0"
