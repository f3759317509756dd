"""Energy-flow analysis of controlled structures (McAlister 1994, reproduced exactly).

Modules, one concept each: :mod:`~pipeline.primitives` (components and ports),
:mod:`~pipeline.smd` (spring-mass-damper), :mod:`~pipeline.controllers`,
:mod:`~pipeline.simulate`, :mod:`~pipeline.ledger`, :mod:`~pipeline.study`,
:mod:`~pipeline.store`, :mod:`~pipeline.recording`, :mod:`~pipeline.app`.
See the README's "Conventions" section for signs, units, state order and the store.
"""

__version__ = "0.1.0"
