"""Systems: one module (or package) per physical model, each a :class:`~pipeline.systems.base.System`.

A system registers itself by defining ``SYSTEM`` in ``pipeline/systems/<name>.py`` (or in
``pipeline/systems/<name>/system.py`` for a package); a system from another
distribution registers under the entry-point group ``energyflow.systems``. Nothing else
in the project names a system: :func:`registry` finds them when first asked.
"""

from __future__ import annotations

import functools
import importlib
import importlib.metadata
import pkgutil

from pipeline.systems.base import System

ENTRY_POINT_GROUP = "energyflow.systems"


@functools.cache
def registry() -> dict[str, System]:
    """Every known system by name, found once per process (sorted by name)."""
    found: dict[str, System] = {}
    for info in pkgutil.iter_modules(__path__):
        if info.name == "base":
            continue
        module = importlib.import_module(f"{__name__}.{info.name}" + (".system" if info.ispkg else ""))
        system = getattr(module, "SYSTEM", None)
        if system is not None:
            found[system.name] = system
    for entry in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        system = entry.load()
        found.setdefault(system.name, system)
    return dict(sorted(found.items()))


def get_system(name: str) -> System:
    """The system called ``name``; KeyError names the known ones."""
    systems = registry()
    if name not in systems:
        raise KeyError(f"unknown system {name!r} (known: {', '.join(systems)})")
    return systems[name]
