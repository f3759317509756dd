"""How the figures show a system's primitives: the display tables of the systems' plug-ins.

Each system declares, beside its model, a legend label and a colour for the primitives
it names (``display`` on its :class:`~pipeline.systems.base.System`, a mapping of
primitive name to :class:`~pipeline.systems.base.PrimitiveDisplay`). :mod:`analysis`
reads the store and imports nothing of :mod:`pipeline` but :mod:`pipeline.io`, so it
reads those tables here; a primitive no system declares is drawn with a colour made
from its name and the name as its label (:mod:`analysis.plots.style`).
"""

from __future__ import annotations

import functools

from pipeline.systems import get_system, registry
from pipeline.systems.base import PrimitiveDisplay


def system_display(system: str) -> dict[str, PrimitiveDisplay]:
    """Primitive name -> display of one system (empty for an unknown system or one that
    declares none)."""
    try:
        plugin = get_system(system)
    except KeyError:
        return {}
    return dict(getattr(plugin, "display", None) or {})


@functools.cache
def display_table() -> dict[str, PrimitiveDisplay]:
    """Primitive name -> display over every registered system, found once per process.

    Systems are read in the registry's order (by name); a name two systems declare keeps
    the first one's display, so one primitive looks the same in every figure.
    """
    table: dict[str, PrimitiveDisplay] = {}
    for name in registry():
        for primitive, display in system_display(name).items():
            table.setdefault(primitive, display)
    return table


__all__ = ["PrimitiveDisplay", "display_table", "system_display"]
