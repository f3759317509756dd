"""The store's tables and their pinned schemas (see "Conventions" in docs/concepts.md).

Layout under ``root`` (a folder or an object-storage URI), one Delta Lake table each::

    runs/                  one row per run (committed last: a run exists once it is here);
                           the pinned columns below, then one column per key of the
                           resolved configuration, named by its dotted path
    ledger/                one row per sample and primitive
    totals/                one row per primitive
    states/                one row per sample and state/input channel
    allocation/            whole-transient energy matrices W_p (stable runs)
    supply/                one row per analysed source: external energy with and
                           without a buffer, smallest buffer, peak external power
                           (runs with supply.enabled; docs/studies.md "Supply analysis")
    supply_trace/          one row per analysed source and sample: the buffer's state
                           of charge and the external supply's power
    design/                one row per candidate of a design search (its run, the
                           objective, feasibility, the optimum marked)
    front/                 one row per candidate of a trade-off front (two objectives,
                           Pareto-optimal and reference designs marked)
    mean_power/            one row per primitive (and frequency) of a disturbed run:
                           its stationary mean power (pipeline.energy.disturbance)
    <stage table>/         a system's stage outputs (System.stage_tables; the BPE's
                           root_locus, frequency_response, open_loop_poles, mode_shapes)
    recordings/<run_id>.rrd  the rerun recording (optional)

Each table folder holds parquet data files and the transaction log ``_delta_log/``, which
alone says which files the table holds (:mod:`pipeline.io.store`). Every table's Delta
description names the schema version. Categorical columns are dictionaries in the
pinned schemas and plain strings in Delta's (:func:`delta_schema`), which has no
dictionary type.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import pyarrow as pa

from pipeline.systems import registry
from pipeline.systems.base import FieldType

#: 2: Delta Lake tables and config columns (1: a folder of parquet files per table).
SCHEMA_VERSION = 2

#: Where runs write when ``store.root`` is not given (relative to the working directory).
DEFAULT_STORE_ROOT = "outputs/store"


@dataclass
class StoreConfig:
    """The ``store`` config block (the schema the CLI registers): where runs are written: a folder or an object-storage URI (``s3://bucket/prefix``)."""

    root: str = DEFAULT_STORE_ROOT  # relative paths are taken from the working directory
    # delta-rs storage options (AWS_ENDPOINT_URL, AWS_ACCESS_KEY_ID, ...); the environment
    # gives what is not here. Never recorded in a run's config (they can be credentials).
    storage_options: dict[str, str] = field(default_factory=dict)
    # Compact every table when a multirun ends (a failure is a warning, never the sweep's).
    compact_after_multirun: bool = True


#: The tables every run may write; systems add their stage tables (:func:`table_names`).
CORE_TABLES = ("runs", "ledger", "totals", "states", "allocation", "mean_power", "supply", "supply_trace", "design",
               "front")


class StoreError(RuntimeError):
    """The store cannot be read or written (version mismatch, bad root)."""


#: The runs table's own columns before the systems' columns (see :func:`runs_schema`).
RUN_HEAD_FIELDS = [
        ("run_id", pa.string()),
        ("created_utc", pa.timestamp("us", tz="UTC")),
        ("schema_version", pa.int32()),
        ("system", pa.string()),
        ("controller", pa.string()),
        ("experiment", pa.string()),
        ("status", pa.string()),
        ("status_detail", pa.string()),
        ("sweep_id", pa.string()),
        ("job_num", pa.int32()),
        ("horizon_s", pa.float64()),
        ("samples", pa.int64()),
        ("period_s", pa.float64()),
        ("sampled_loop", pa.bool_()),
        ("stable", pa.bool_()),
        ("integrator", pa.string()),
        ("initial_energy_J", pa.float64()),
        ("residual_max_J", pa.float64()),
        ("residual_max_rel", pa.float64()),
        # What the status judges (docs/concepts.md "Conventions", "Status"): the magnitude of the
        # balance's terms [J], and max |residual| over it [-].
        ("balance_scale_J", pa.float64()),
        ("residual_max_of_scale", pa.float64()),
        ("settling_time_1pct_s", pa.float64()),
        ("settling_time_1pct_sampled_s", pa.float64()),
        ("source_energy_J", pa.float64()),
        ("source_energy_total_J", pa.float64()),
        ("dissipated_energy_J", pa.float64()),
        ("peak_input", pa.float64()),
        ("saturated_samples", pa.int64()),
        # A disturbed run's headline mean powers (white noise, or one harmonic frequency;
        # null for a frequency grid, whose rows are in mean_power) [W] ...
        ("injected_power_W", pa.float64()),
        ("dissipated_mean_power_W", pa.float64()),
        ("source_mean_power_W", pa.float64()),
        # ... its worst balance residual over the frequencies, of the injected power [-] ...
        ("mean_power_residual_rel", pa.float64()),
        # ... and relative to the magnitude of the balance's terms (what the status judges) ...
        ("mean_power_residual_of_scale", pa.float64()),
        # ... and, for white noise over several inputs, the unit directions of the density
        # (S0 = w w^T) that make the sources absorb the largest and smallest share of the
        # injected power, and those shares [-].
        ("noise_absorbed_share_max", pa.float64()),
        ("noise_direction_absorbed_max", pa.list_(pa.float64())),
        ("noise_absorbed_share_min", pa.float64()),
        ("noise_direction_absorbed_min", pa.list_(pa.float64())),
]

#: The runs table's own columns after the systems' columns.
RUN_TAIL_FIELDS = [
        ("ic", pa.string()),
        ("x0", pa.list_(pa.float64())),
        ("gain", pa.list_(pa.float64())),
        ("overrides", pa.list_(pa.string())),
        ("config_json", pa.string()),
        ("design_json", pa.string()),
        ("code_version", pa.string()),
        ("package_versions_json", pa.string()),
        ("recording_path", pa.string()),
        ("rerun_of", pa.string()),
        # The in-process batch a point belongs to (null for other runs); its sweep_id is
        # the batch's id too, or the multirun's when the batch is one job of a multirun.
        ("batch_id", pa.string()),
]

_FIELD_TYPES = {
    FieldType.FLOAT: pa.float64(),
    FieldType.INT: pa.int32(),
    FieldType.TEXT: pa.string(),
    FieldType.BOOL: pa.bool_(),
    FieldType.FLOAT_LIST: pa.list_(pa.float64()),
    FieldType.INT_LIST: pa.list_(pa.int32()),
    FieldType.TEXT_LIST: pa.list_(pa.string()),
}


@functools.cache
def runs_schema() -> pa.Schema:
    """The runs table's pinned schema: its own columns, then every registered system's
    :attr:`~pipeline.systems.base.System.run_fields` (a column two systems share, such
    as ``zeta``, once), then the provenance columns. Null where a column does not apply.

    Raises
    ------
    TypeError
        When two systems declare one column with different types.
    """
    fields = [pa.field(name, typ) for name, typ in RUN_HEAD_FIELDS]
    names = {f.name: f.type for f in fields}
    for system in registry().values():
        for run_field in system.run_fields:
            typ = _FIELD_TYPES[run_field.type]
            if run_field.name in names:
                if names[run_field.name] != typ:
                    raise TypeError(f"runs column {run_field.name!r}: system {system.name!r} declares "
                                    f"{typ}, another declares {names[run_field.name]}")
                continue
            names[run_field.name] = typ
            fields.append(pa.field(run_field.name, typ))
    for name, typ in RUN_TAIL_FIELDS:
        if name in names:
            raise TypeError(f"runs column {name!r} is the store's own; a system cannot declare it")
        fields.append(pa.field(name, typ))
    return pa.schema(fields)


_CATEGORY = pa.dictionary(pa.int32(), pa.string())


LEDGER_SCHEMA = pa.schema(
    [
        ("run_id", _CATEGORY),
        ("sample", pa.int64()),
        ("time_s", pa.float64()),
        ("primitive", _CATEGORY),
        ("kind", _CATEGORY),
        ("domain", _CATEGORY),
        ("power_W", pa.float64()),
        ("energy_J", pa.float64()),
        ("energy_simpson_J", pa.float64()),
        ("stored_J", pa.float64()),
    ]
)


TOTALS_SCHEMA = pa.schema(
    [
        ("run_id", pa.string()),
        ("primitive", pa.string()),
        ("kind", pa.string()),
        ("domain", pa.string()),
        ("energy_end_J", pa.float64()),
        ("energy_total_J", pa.float64()),
        ("share_of_initial", pa.float64()),
        ("share_total_of_initial", pa.float64()),
        ("energy_simpson_J", pa.float64()),
        ("gross_supplied_J", pa.float64()),
        ("gross_absorbed_J", pa.float64()),
        ("sign_changes", pa.int64()),
        ("peak_power_W", pa.float64()),
    ]
)


STATES_SCHEMA = pa.schema(
    [
        ("run_id", _CATEGORY),
        ("sample", pa.int64()),
        ("time_s", pa.float64()),
        ("channel", _CATEGORY),
        ("value", pa.float64()),
    ]
)


ALLOCATION_SCHEMA = pa.schema(
    [
        ("run_id", pa.string()),
        ("primitive", pa.string()),
        ("kind", pa.string()),
        ("domain", pa.string()),
        ("i", pa.int64()),
        ("j", pa.int64()),
        ("state_i", pa.string()),
        ("state_j", pa.string()),
        ("value", pa.float64()),
    ]
)


SUPPLY_SCHEMA = pa.schema(
    [
        ("run_id", pa.string()),
        ("primitive", pa.string()),
        ("buffer_kind", pa.string()),
        ("capacity_J", pa.float64()),  # null: unbounded
        ("capacitance_F", pa.float64()),
        ("voltage_V", pa.float64()),
        ("efficiency", pa.float64()),
        ("supplied_J", pa.float64()),
        ("absorbed_J", pa.float64()),
        ("external_energy_no_buffer_J", pa.float64()),
        ("external_energy_J", pa.float64()),
        ("saved_energy_J", pa.float64()),
        ("saved_fraction", pa.float64()),
        ("reusable_energy_J", pa.float64()),
        ("min_buffer_J", pa.float64()),
        ("min_capacitance_F", pa.float64()),
        ("final_buffer_J", pa.float64()),
        ("spilled_J", pa.float64()),
        ("peak_power_no_buffer_W", pa.float64()),
        ("peak_external_power_W", pa.float64()),
        ("peak_external_time_s", pa.float64()),
        ("breakpoints", pa.int64()),
        ("exact", pa.bool_()),
    ]
)


SUPPLY_TRACE_SCHEMA = pa.schema(
    [
        ("run_id", _CATEGORY),
        ("primitive", _CATEGORY),
        ("sample", pa.int64()),
        ("time_s", pa.float64()),
        ("source_power_W", pa.float64()),
        ("buffer_energy_J", pa.float64()),
        ("external_power_W", pa.float64()),
        ("external_energy_J", pa.float64()),
    ]
)


DESIGN_SCHEMA = pa.schema(
    [
        ("run_id", pa.string()),
        ("design_id", pa.string()),
        ("candidate", pa.int64()),
        ("parameters", pa.list_(pa.string())),
        ("values", pa.list_(pa.float64())),
        ("objective", pa.string()),
        ("objective_value", pa.float64()),
        ("violation", pa.float64()),
        ("feasible", pa.bool_()),
        ("optimum", pa.bool_()),
        ("reference", pa.bool_()),
    ]
)


FRONT_SCHEMA = pa.schema(
    [
        ("run_id", pa.string()),
        ("front_id", pa.string()),
        ("candidate", pa.int64()),
        ("parameters", pa.list_(pa.string())),
        ("values", pa.list_(pa.float64())),
        ("objective_x", pa.string()),
        ("x_value", pa.float64()),
        ("objective_y", pa.string()),
        ("y_value", pa.float64()),
        ("feasible", pa.bool_()),
        ("pareto", pa.bool_()),
        ("reference", pa.bool_()),
    ]
)


MEAN_POWER_SCHEMA = pa.schema(
    [
        ("run_id", pa.string()),
        # The forcing frequency; null for white noise.
        ("frequency_Hz", pa.float64()),
        ("primitive", pa.string()),
        ("kind", pa.string()),
        ("domain", pa.string()),
        ("mean_power_W", pa.float64()),
        ("share_of_injected", pa.float64()),
        # The disturbance's own mean input power at this frequency (repeated per row).
        ("injected_power_W", pa.float64()),
    ]
)


#: The pinned schemas of the tables other than ``runs`` (whose columns depend on the
#: registered systems: :func:`runs_schema`; both through :func:`table_schema`).
SCHEMAS = {
    "ledger": LEDGER_SCHEMA,
    "totals": TOTALS_SCHEMA,
    "states": STATES_SCHEMA,
    "allocation": ALLOCATION_SCHEMA,
    "supply": SUPPLY_SCHEMA,
    "supply_trace": SUPPLY_TRACE_SCHEMA,
    "design": DESIGN_SCHEMA,
    "front": FRONT_SCHEMA,
    "mean_power": MEAN_POWER_SCHEMA,
}


@functools.cache
def stage_schemas() -> dict[str, pa.Schema]:
    """The stage tables every registered system declares (``System.stage_tables``), each
    a ``run_id`` column then the system's columns.

    Raises
    ------
    TypeError
        When two systems declare one stage table with different columns.
    """
    out: dict[str, pa.Schema] = {}
    for system in registry().values():
        for name, columns in system.stage_tables.items():
            schema = pa.schema([pa.field("run_id", pa.string()),
                                *(pa.field(c.name, _FIELD_TYPES[c.type]) for c in columns)])
            if name in CORE_TABLES or (name in out and out[name] != schema):
                raise TypeError(f"stage table {name!r} of system {system.name!r} clashes with another table")
            out[name] = schema
    return out


def table_names() -> tuple[str, ...]:
    """Every table of the store: the core tables, then the systems' stage tables."""
    return (*CORE_TABLES, *stage_schemas())


def table_schema(table: str) -> pa.Schema:
    """The pinned schema of a store table (KeyError for an unknown table)."""
    if table == "runs":
        return runs_schema()
    return SCHEMAS[table] if table in SCHEMAS else stage_schemas()[table]


def _without_dictionaries(typ: pa.DataType) -> pa.DataType:
    if pa.types.is_dictionary(typ):
        return typ.value_type
    if pa.types.is_list(typ):
        return pa.list_(_without_dictionaries(typ.value_type))
    return typ


def delta_schema(table: str) -> pa.Schema:
    """A table's pinned schema as its Delta table declares it: categorical (dictionary)
    columns as their values' type (Delta has no dictionary type; the parquet files keep
    their dictionary encoding)."""
    return pa.schema([pa.field(f.name, _without_dictionaries(f.type)) for f in table_schema(table)])
