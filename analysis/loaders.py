"""Read the results store into pandas frames, filtering inside pyarrow.

The store (:mod:`pipeline.io.store`, "What a run writes" in docs/quickstart.md) is a set of Delta
Lake tables under one root (a folder or an ``s3://`` URI). Every loader reads a table
through its transaction log, so what a loader sees is one committed version: never a
file of a run still being written, of a killed run, or one that compaction replaced,
and never a stray file. A run exists once its ``runs`` row does (that row is committed
last), so every loader here starts from the ``runs`` table:

- :func:`load_runs` reads only ``runs``; filters are pyarrow expressions (or DNF
  tuples) evaluated while scanning, on any column, the config columns (``controller.r``)
  included.
- :func:`load_ledger`, :func:`load_totals`, :func:`load_states` and the other table
  loaders resolve the selected run ids against the runs table first and read only
  those runs' rows (files whose ``run_id`` statistics cannot hold them are not opened).

Every loader checks the store's schema version first and raises
:class:`StoreVersionError` naming both versions (and, for a version-1 store, the
command that migrates it). A data file the log names that cannot be read (truncated,
missing) raises :class:`pipeline.io.store.DamagedFileError`, a :class:`StoreError` of
one line naming the file and its runs (``python -m pipeline.store check --repair``).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.dataset as ds
import pyarrow.parquet as pq

from pipeline.io.schema import SCHEMA_VERSION, StoreError, table_schema
from pipeline.io.store import Store

log = logging.getLogger(__name__)

#: A filter as pyarrow takes it: an expression, or pandas-style DNF tuples
#: (``[("zeta", ">=", 0.5)]`` or ``[[...], [...]]`` for OR of ANDs).
Filters = ds.Expression | Sequence[tuple] | Sequence[Sequence[tuple]]

#: A store root: a folder or a URI (``s3://bucket/prefix``).
Root = str | Path


class StoreVersionError(StoreError):
    """The store was written with another schema version than this code reads."""


class StoreMissingError(StoreError):
    """``root`` is not a results store (no runs table)."""


def _store(root: Root, storage_options: Mapping[str, str] | None) -> Store:
    return Store(root, storage_options=storage_options)


# --------------------------------------------------------------------- checks
def read_schema_version(root: Root, *, storage_options: Mapping[str, str] | None = None) -> int:
    """Schema version of the store at ``root`` (1 for a folder-of-parquet store).

    Raises
    ------
    StoreMissingError
        If there is no store (no runs table) under ``root``.
    StoreError
        If ``root`` holds a Delta table that is not a results store's.
    """
    store = _store(root, storage_options)
    version = store.schema_version()
    if version is None:
        stray = store.stray_text()
        raise StoreMissingError(
            f"{store.root} is not a results store (no runs table{'; ' + stray if stray else ''}); "
            f"make a run first, e.g. `python -m pipeline store.root={store.root}`"
        )
    return version


def check_schema_version(root: Root, *, storage_options: Mapping[str, str] | None = None) -> None:
    """Raise :class:`StoreVersionError` unless the store is at :data:`SCHEMA_VERSION`."""
    found = read_schema_version(root, storage_options=storage_options)
    if found == 1 and SCHEMA_VERSION != 1:
        raise StoreVersionError(
            f"store {root} has schema version 1 (a folder of parquet files), but this code reads "
            f"schema version {SCHEMA_VERSION}; migrate it with: python -m pipeline.store migrate {root}")
    if found != SCHEMA_VERSION:
        raise StoreVersionError(
            f"store {root} has schema version {found}, but this code reads schema "
            f"version {SCHEMA_VERSION}; regenerate the store or use a matching checkout"
        )


# --------------------------------------------------------------------- helpers
def _as_expression(filters: Filters | None) -> ds.Expression | None:
    if filters is None:
        return None
    if isinstance(filters, ds.Expression):
        return filters
    return pq.filters_to_expression(filters)


def _and(*parts: ds.Expression | None) -> ds.Expression | None:
    present = [p for p in parts if p is not None]
    if not present:
        return None
    out = present[0]
    for part in present[1:]:
        out = out & part
    return out


def _equals_or_isin(column: str, value: str | Iterable[str] | None) -> ds.Expression | None:
    if value is None:
        return None
    if isinstance(value, str):
        return pc.field(column) == value
    return pc.field(column).isin(list(value))


def _to_pandas(arrow: pa.Table) -> pd.DataFrame:
    # Each file carries its own dictionary for the categorical columns; unify them so
    # that pandas gets one set of categories per column.
    return arrow.unify_dictionaries().to_pandas()


# --------------------------------------------------------------------- loaders
def load_runs(
    root: Root,
    *,
    sweep_id: str | Iterable[str] | None = None,
    system: str | Iterable[str] | None = None,
    controller: str | Iterable[str] | None = None,
    experiment: str | Iterable[str] | None = None,
    run_ids: Iterable[str] | None = None,
    filters: Filters | None = None,
    columns: Sequence[str] | None = None,
    storage_options: Mapping[str, str] | None = None,
) -> pd.DataFrame:
    """The runs table: one row per completed run, oldest first.

    Parameters
    ----------
    root : str or Path
        Store root: a folder or a URI (``s3://bucket/prefix``).
    sweep_id, system, controller, experiment : str or iterable of str, optional
        Keep runs whose column equals the value (or is one of the values).
    run_ids : iterable of str, optional
        Keep only these runs; only their files are opened.
    filters : pyarrow Expression or list of tuples, optional
        Further conditions on any runs column, e.g. ``[("zeta", ">=", 0.5)]``
        (pandas/pyarrow DNF form), ``[("controller.r", "==", 0.1)]`` or
        ``pyarrow.compute.field("stable")``.
    columns : sequence of str, optional
        Columns to read (all by default). Filters may use columns not read.
    storage_options : mapping, optional
        delta-rs storage options for an object-storage root (else the environment's).

    Returns
    -------
    pandas.DataFrame
        Columns of :func:`pipeline.io.schema.runs_schema`, then one per config key
        (``controller.r``, ``system.circuit.r_f``; or ``columns``), sorted by
        ``created_utc`` then ``run_id`` when those are read; empty (with the columns)
        when nothing matches.

    Raises
    ------
    StoreMissingError, StoreVersionError
    """
    check_schema_version(root, storage_options=storage_options)
    ids = None if run_ids is None else list(dict.fromkeys(str(r) for r in run_ids))
    expression = _and(
        _equals_or_isin("run_id", ids),
        _equals_or_isin("sweep_id", sweep_id),
        _equals_or_isin("system", system),
        _equals_or_isin("controller", controller),
        _equals_or_isin("experiment", experiment),
        _as_expression(filters),
    )
    arrow = _store(root, storage_options).scan("runs", columns=list(columns) if columns is not None else None,
                                               filter=expression, run_ids=ids)
    frame = _to_pandas(arrow)
    order = [c for c in ("created_utc", "run_id") if c in frame.columns]
    if order:
        frame = frame.sort_values(order, kind="stable").reset_index(drop=True)
    return frame


def _load_run_table(
    root: Root,
    *,
    table: str,
    run_ids: Iterable[str] | None,
    selector: tuple[str, str | Iterable[str] | None] | None,
    filters: Filters | None,
    columns: Sequence[str] | None,
    storage_options: Mapping[str, str] | None = None,
) -> pd.DataFrame:
    run_ids = None if run_ids is None else [str(r) for r in run_ids]
    # Resolving against the runs table drops the rows of incomplete runs (no runs row).
    runs = load_runs(root, run_ids=run_ids, columns=["run_id"], storage_options=storage_options)
    ids = runs["run_id"].tolist()
    if run_ids is not None:
        missing = sorted(set(run_ids) - set(ids))
        if missing:
            log.warning("no completed run with id(s) %s in %s", missing, root)
    names = table_schema(table).names
    if columns is not None:
        unknown = sorted(set(columns) - set(names))
        if unknown:
            raise KeyError(f"table {table!r} has no column(s) {unknown}; known: {', '.join(names)}")
    if not ids:
        schema = table_schema(table)
        return schema.empty_table().select(list(columns) if columns is not None else schema.names).to_pandas()
    column_filter = _equals_or_isin(*selector) if selector is not None else None
    # run_id is dictionary-encoded in the long tables: compare it as a string.
    id_filter = pc.field("run_id").cast(pa.string()).isin(ids)
    arrow = _store(root, storage_options).scan(
        table, columns=list(columns) if columns is not None else None, run_ids=ids,
        filter=_and(id_filter, column_filter, _as_expression(filters)))
    return _to_pandas(arrow).reset_index(drop=True)


def load_ledger(
    root: Root,
    *,
    run_ids: Iterable[str] | None = None,
    primitives: str | Iterable[str] | None = None,
    filters: Filters | None = None,
    columns: Sequence[str] | None = None,
    storage_options: Mapping[str, str] | None = None,
) -> pd.DataFrame:
    """Per-sample power and energy of each primitive (the ``ledger`` table).

    Parameters
    ----------
    root : str or Path
        Store root.
    run_ids : iterable of str, optional
        Runs to read (default: every completed run). Only these runs' ledger files
        are opened; ids without a runs row are ignored with a warning.
    primitives : str or iterable of str, optional
        Keep these primitives (e.g. ``["damper", "force"]``).
    filters : pyarrow Expression or list of tuples, optional
        Further conditions, e.g. ``[("time_s", "<=", 2.0)]``.
    columns : sequence of str, optional
        Columns to read (all by default).

    Returns
    -------
    pandas.DataFrame
        One row per run, primitive and sample (N samples x P primitives per run):
        ``run_id``, ``sample``, ``time_s`` [s], ``primitive``, ``kind``, ``domain``
        (categorical), ``power_W`` [W], ``energy_J`` [J], ``energy_simpson_J`` [J],
        ``stored_J`` [J] (NaN except for storage primitives). Signs as in
        "Conventions" in docs/concepts.md.
    """
    return _load_run_table(root, table="ledger", run_ids=run_ids,
                           selector=("primitive", primitives), filters=filters, columns=columns,
                           storage_options=storage_options)


def load_totals(
    root: Root,
    *,
    run_ids: Iterable[str] | None = None,
    primitives: str | Iterable[str] | None = None,
    filters: Filters | None = None,
    columns: Sequence[str] | None = None,
    storage_options: Mapping[str, str] | None = None,
) -> pd.DataFrame:
    """Per-primitive totals of each run (the ``totals`` table).

    Parameters
    ----------
    root : str or Path
        Store root.
    run_ids : iterable of str, optional
        Runs to read (default: every completed run).
    primitives : str or iterable of str, optional
        Keep these primitives.
    filters : pyarrow Expression or list of tuples, optional
        Further conditions on totals columns.
    columns : sequence of str, optional
        Columns to read (all by default).

    Returns
    -------
    pandas.DataFrame
        One row per run and primitive: ``energy_end_J`` (energy over the simulated
        horizon) [J], ``energy_total_J`` (over the whole transient; NaN for unstable
        or saturating loops) [J], ``share_of_initial`` and ``share_total_of_initial``
        [-], ``energy_simpson_J`` [J], ``gross_supplied_J``, ``gross_absorbed_J`` [J],
        ``sign_changes``, ``peak_power_W`` [W].
    """
    return _load_run_table(root, table="totals", run_ids=run_ids,
                           selector=("primitive", primitives), filters=filters, columns=columns,
                           storage_options=storage_options)


def load_mean_power(
    root: Root,
    *,
    run_ids: Iterable[str] | None = None,
    primitives: str | Iterable[str] | None = None,
    filters: Filters | None = None,
    columns: Sequence[str] | None = None,
    storage_options: Mapping[str, str] | None = None,
) -> pd.DataFrame:
    """Stationary mean power of each primitive of disturbed runs (the ``mean_power`` table).

    Parameters
    ----------
    root : str or Path
        Store root.
    run_ids : iterable of str, optional
        Runs to read (default: every completed run; runs without a disturbance have no rows).
    primitives : str or iterable of str, optional
        Keep these primitives.
    filters : pyarrow Expression or list of tuples, optional
        Further conditions, e.g. ``[("frequency_Hz", "<=", 100.0)]``.
    columns : sequence of str, optional
        Columns to read (all by default).

    Returns
    -------
    pandas.DataFrame
        One row per run, frequency and primitive: ``frequency_Hz`` [Hz] (NaN for white
        noise), ``primitive``, ``kind``, ``domain``, ``mean_power_W`` [W] (docs/concepts.md
        "Conventions": positive into storage, dissipators and couplings, out of sources),
        ``share_of_injected`` [-] and the disturbance's ``injected_power_W`` [W].
    """
    return _load_run_table(root, table="mean_power", run_ids=run_ids,
                           selector=("primitive", primitives), filters=filters, columns=columns,
                           storage_options=storage_options)


def load_states(
    root: Root,
    *,
    run_ids: Iterable[str] | None = None,
    channels: str | Iterable[str] | None = None,
    filters: Filters | None = None,
    columns: Sequence[str] | None = None,
    storage_options: Mapping[str, str] | None = None,
) -> pd.DataFrame:
    """States and inputs at the samples (the ``states`` table).

    Parameters
    ----------
    root : str or Path
        Store root.
    run_ids : iterable of str, optional
        Runs to read (default: every completed run).
    channels : str or iterable of str, optional
        Keep these channels (e.g. ``"position_m"``; names carry their SI unit).
    filters : pyarrow Expression or list of tuples, optional
        Further conditions.
    columns : sequence of str, optional
        Columns to read (all by default).

    Returns
    -------
    pandas.DataFrame
        One row per run, channel and sample: ``run_id``, ``sample``, ``time_s`` [s],
        ``channel``, ``value`` [unit in the channel name].
    """
    return _load_run_table(root, table="states", run_ids=run_ids,
                           selector=("channel", channels), filters=filters, columns=columns,
                           storage_options=storage_options)




def load_allocation(root: Root, *, run_ids: Iterable[str] | None = None,
                    primitives: str | Iterable[str] | None = None,
        storage_options: Mapping[str, str] | None = None) -> pd.DataFrame:
    """Whole-transient energy matrices of stable runs (the ``allocation`` table).

    Returns
    -------
    pandas.DataFrame
        One row per run, primitive and matrix entry: ``primitive`` (``initial_energy``
        rows hold E, with W0 = x0^T E x0), ``kind``, ``domain``, ``i``, ``j``,
        ``state_i``, ``state_j``, ``value`` [J per product of the states' units].
    """
    return _load_run_table(root, table="allocation", run_ids=run_ids,
                           selector=("primitive", primitives), filters=None, columns=None,
                           storage_options=storage_options)


def load_energy_allocation(root: Root, *, run_id: str,
                           storage_options: Mapping[str, str] | None = None):
    """The :class:`pipeline.energy.allocation.EnergyAllocation` of one stored run.

    Its ``split(x0s)`` evaluates where the energy of any initial conditions goes, without
    simulating; :func:`pipeline.energy.allocation.extreme_initial_conditions` takes it too.
    The rows become the object in the store layer
    (:func:`pipeline.io.tables.allocation_from_table`).

    Raises
    ------
    LookupError
        If the run has no allocation (only stable, unsaturated runs do).
    """
    # Imported on use: pipeline.io.tables loads the study layer, which none of the
    # other loaders needs.
    from pipeline.io.tables import allocation_from_table

    frame = load_allocation(root, run_ids=[run_id], storage_options=storage_options)
    if frame.empty:
        raise LookupError(f"run {run_id!r} has no allocation in {root} (only stable runs do)")
    return allocation_from_table(frame)


def load_root_locus(root: Root, *, run_ids: Iterable[str] | None = None,
        storage_options: Mapping[str, str] | None = None) -> pd.DataFrame:
    """Closed-loop poles against the turns ratio N of BPE runs (``root_locus`` table):
    ``n_ratio``, ``pole``, ``real_per_s`` [1/s], ``imag_rad_per_s`` [rad/s]."""
    return _load_run_table(root, table="root_locus", run_ids=run_ids, selector=None, filters=None, columns=None,
                           storage_options=storage_options)


def load_frequency_response(root: Root, *, run_ids: Iterable[str] | None = None,
        storage_options: Mapping[str, str] | None = None) -> pd.DataFrame:
    """Open-loop sensor/actuator Bode magnitude of BPE runs (``frequency_response``):
    ``frequency_Hz`` [Hz], ``magnitude_V_per_V`` [V/V]."""
    return _load_run_table(root, table="frequency_response", run_ids=run_ids, selector=None,
                           filters=None, columns=None,
                           storage_options=storage_options)


def load_open_loop_poles(root: Root, *, run_ids: Iterable[str] | None = None,
        storage_options: Mapping[str, str] | None = None) -> pd.DataFrame:
    """Open-loop poles of BPE runs (``open_loop_poles`` table; BEAM2O.M's ``A_o``, the
    beam with its electrodes shorted): ``pole`` (index, sorted by magnitude then angle),
    ``real_per_s`` [1/s], ``imag_rad_per_s`` [rad/s]; 2 n_modes rows per run."""
    return _load_run_table(root, table="open_loop_poles", run_ids=run_ids, selector=None,
                           filters=None, columns=None,
                           storage_options=storage_options)


def load_mode_shapes(root: Root, *, run_ids: Iterable[str] | None = None,
        storage_options: Mapping[str, str] | None = None) -> pd.DataFrame:
    """Cantilever mode shapes of BPE runs' models (``mode_shapes`` table): ``mode``
    (1 = fundamental), ``x_m`` [m] from the clamp to the tip, ``shape`` [-] with
    ``psi_n(l) = 2 (-1)^(n+1)``; n_modes x 201 rows per run, mode by mode."""
    return _load_run_table(root, table="mode_shapes", run_ids=run_ids, selector=None,
                           filters=None, columns=None,
                           storage_options=storage_options)


__all__ = [
    "StoreVersionError",
    "StoreMissingError",
    "read_schema_version",
    "check_schema_version",
    "load_runs",
    "load_supply",
    "load_supply_trace",
    "load_design",
    "load_front",
    "load_ledger",
    "load_totals",
    "load_states",
    "load_mean_power",
    "load_allocation",
    "load_energy_allocation",
    "load_root_locus",
    "load_frequency_response",
    "load_open_loop_poles",
    "load_mode_shapes",
]


def load_supply(root: Root, *, run_ids: Iterable[str] | None = None, primitives: str | Iterable[str] | None = None,
                storage_options: Mapping[str, str] | None = None) -> pd.DataFrame:
    """The supply analysis of runs made with ``supply.enabled`` (the ``supply`` table;
    docs/studies.md "Supply analysis"): one row per run and analysed source.

    Returns
    -------
    pandas.DataFrame
        ``primitive``, ``buffer_kind``, ``capacity_J`` [J] (NaN: unbounded),
        ``capacitance_F`` [F], ``voltage_V`` [V], ``efficiency`` [-] (round trip),
        ``supplied_J`` / ``absorbed_J`` (gross) [J], ``external_energy_no_buffer_J`` and
        ``external_energy_J`` (with the buffer) [J], ``saved_energy_J`` [J],
        ``saved_fraction`` [-], ``reusable_energy_J`` (what an unbounded buffer saves) [J],
        ``min_buffer_J`` (the smallest buffer that saves that) [J], ``min_capacitance_F``
        [F], ``final_buffer_J``, ``spilled_J`` [J], ``peak_power_no_buffer_W`` and
        ``peak_external_power_W`` [W], ``peak_external_time_s`` [s], ``breakpoints``,
        ``exact``.
    """
    return _load_run_table(root, table="supply", run_ids=run_ids, selector=("primitive", primitives),
                           filters=None, columns=None, storage_options=storage_options)


def load_supply_trace(root: Root, *, run_ids: Iterable[str] | None = None,
                      primitives: str | Iterable[str] | None = None,
                      storage_options: Mapping[str, str] | None = None) -> pd.DataFrame:
    """The buffer's course at the samples (the ``supply_trace`` table): ``time_s`` [s],
    ``source_power_W`` (positive out of the source) [W], ``buffer_energy_J`` (state of
    charge) [J], ``external_power_W`` [W], ``external_energy_J`` (cumulative) [J]."""
    frame = _load_run_table(root, table="supply_trace", run_ids=run_ids, selector=("primitive", primitives),
                            filters=None, columns=None, storage_options=storage_options)
    return frame.sort_values(["run_id", "primitive", "sample"], kind="stable").reset_index(drop=True)


def load_design(root: Root, *, design_id: str | None = None,
                storage_options: Mapping[str, str] | None = None) -> pd.DataFrame:
    """Candidates of design studies (the ``design`` table; docs/studies.md "Energy-aware design"):
    ``design_id``, ``candidate``, ``parameters`` / ``values`` (the searched keys and
    their values), ``objective``, ``objective_value`` [its unit], ``violation`` [-],
    ``feasible``, ``optimum`` (the study's answer), ``reference``."""
    frame = _load_run_table(root, table="design", run_ids=None, selector=("design_id", design_id),
                            filters=None, columns=None, storage_options=storage_options)
    return frame.sort_values(["design_id", "candidate"], kind="stable").reset_index(drop=True)


def load_front(root: Root, *, front_id: str | None = None,
               storage_options: Mapping[str, str] | None = None) -> pd.DataFrame:
    """Candidates of trade-off fronts (the ``front`` table): ``objective_x`` / ``x_value``,
    ``objective_y`` / ``y_value``, ``feasible``, ``pareto`` (non-dominated, both
    minimised), ``reference`` (the thesis' design), ``parameters`` / ``values``."""
    frame = _load_run_table(root, table="front", run_ids=None, selector=("front_id", front_id),
                            filters=None, columns=None, storage_options=storage_options)
    return frame.sort_values(["front_id", "candidate"], kind="stable").reset_index(drop=True)
