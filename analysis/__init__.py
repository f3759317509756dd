"""Loaders and plots over the results store (see docs/store.md).

Modules, one concept each (importing this package loads none of them; the names
below are also reachable as ``analysis.<name>``, imported on first use):

- :mod:`analysis.loaders`: ``load_runs``, ``load_ledger``, ``load_totals``,
  ``load_states`` read the store's Delta Lake tables (``<store>/<table>/``, a folder or
  an ``s3://`` URI) through their transaction logs into pandas frames, with filters
  evaluated inside pyarrow (the runs table's config columns, ``controller.r``,
  included); only runs with a ``runs`` row count, and the store's schema version is
  checked first; ``load_allocation``, ``load_energy_allocation`` and the stage tables of
  BPE runs too (``load_root_locus``, ``load_open_loop_poles``, ``load_mode_shapes``, ...).
- :mod:`analysis.frames`: ``pivot_ledger`` (wide, one column per primitive),
  ``stored_energy``, ``energy_shares``, ``energy_budget``, ``sweep_frame``.
- :mod:`analysis.selection`: the latest run of an experiment, the latest sweep over a
  parameter, a run's configuration.
- :mod:`analysis.crossover`: where a source's net energy changes sign along a
  parameter (thesis Fig. 4.3), from a stored sweep (refined by root-finding on
  in-process studies in :mod:`pipeline.study.crossover`, which is no reading of the store).
- :mod:`analysis.signals`, :mod:`analysis.studies`: numbers the figures show beside the
  ledger (sign changes, dominant frequency, envelopes; a BPE sweep's rows, stability
  limits, root loci, settling, the exact power between samples), computed, not drawn.
- :mod:`analysis.plots`: frames in, matplotlib figures out (no pyplot, no display), one
  module per family (``run``, ``smd``, ``bpe``, ``sweeps``, ``supply``, ``design``) and
  one style (``style``).
- :mod:`analysis.figures`: the thesis' figures as a registry (``registry``, the figures
  by family beside it), and the command ``python -m analysis.figures [--store
  outputs/store] [--out outputs/figures]`` (``cli``).

Sign convention, units and column names are "Conventions" in docs/concepts.md.
"""

from importlib import import_module as _import_module

#: Public names re-exported lazily (``analysis.load_runs`` works without importing
#: pandas, pyarrow or matplotlib when the package is imported).
_EXPORTS = {
    "load_runs": "analysis.loaders",
    "load_ledger": "analysis.loaders",
    "load_totals": "analysis.loaders",
    "load_states": "analysis.loaders",
    "load_mean_power": "analysis.loaders",
    "load_allocation": "analysis.loaders",
    "load_energy_allocation": "analysis.loaders",
    "load_root_locus": "analysis.loaders",
    "load_frequency_response": "analysis.loaders",
    "load_open_loop_poles": "analysis.loaders",
    "load_mode_shapes": "analysis.loaders",
    "load_supply": "analysis.loaders",
    "load_supply_trace": "analysis.loaders",
    "load_design": "analysis.loaders",
    "load_front": "analysis.loaders",
    "StoreVersionError": "analysis.loaders",
    "StoreMissingError": "analysis.loaders",
    "pivot_ledger": "analysis.frames",
    "stored_energy": "analysis.frames",
    "energy_shares": "analysis.frames",
    "energy_budget": "analysis.frames",
    "sweep_frame": "analysis.frames",
    "Crossover": "analysis.crossover",
    "crossover_from_sweep": "analysis.crossover",
    "select_latest_run": "analysis.selection",
    "select_latest_sweep": "analysis.selection",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(_import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'analysis' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + list(_EXPORTS))
