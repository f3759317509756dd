"""Result types that the store's readers share with the pipeline.

:mod:`analysis` reads the store and imports nothing from :mod:`pipeline` but
:mod:`pipeline.io`; when a reading of the store answers the same question as a
computation over the pipeline, both answer with one type, named here:

- :class:`~pipeline.study.crossover.Crossover` (and :data:`MEASURE_COLUMNS`): where a
  primitive's net energy changes sign along a parameter, from a stored sweep
  (:func:`analysis.crossover.crossover_from_sweep`) or by root-finding on in-process
  studies (:func:`pipeline.study.crossover.crossover_by_root`).
- :func:`~pipeline.energy.allocation.extreme_initial_conditions`: the initial states of
  unit energy that send the most and least into a primitive, from a stored allocation
  (:func:`analysis.loaders.load_energy_allocation`) as from a computed one.

The type is defined in the study layer, not here, because the study layer sits below
this one and cannot import from it; importing this module loads neither the study
builder nor the simulation.
"""

from __future__ import annotations

from pipeline.energy.allocation import ExtremeInitialConditions, extreme_initial_conditions
from pipeline.study.crossover import MEASURE_COLUMNS, Crossover

__all__ = ["Crossover", "MEASURE_COLUMNS", "ExtremeInitialConditions", "extreme_initial_conditions"]
