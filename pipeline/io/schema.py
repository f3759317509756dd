"""The parquet results store (schema in the README's "Conventions" section).

Layout under ``root``::

    store.json                 schema version of the store
    runs/<run_id>.parquet      one row per run (written last: a run exists once it is here)
    ledger/<run_id>.parquet    one row per sample and primitive
    totals/<run_id>.parquet    one row per primitive
    states/<run_id>.parquet    one row per sample and state/input channel
    root_locus/<run_id>.parquet          BPE stage output: closed-loop poles against N
    frequency_response/<run_id>.parquet  BPE stage output: sensor/actuator Bode magnitude
    allocation/<run_id>.parquet  whole-transient energy matrices W_p (stable runs)
    recordings/<run_id>.rrd    the rerun recording (optional)

Every file belongs to exactly one run and is written to a hidden temporary name
(``.<name>.tmp``, which pyarrow's dataset discovery skips) and renamed into place, so
parallel writers never touch the same file and a reader never sees half a file. The
``runs`` file is written after the run's other tables: a reader that starts from
``runs`` never sees a partial run.
"""

from __future__ import annotations

import pyarrow as pa



SCHEMA_VERSION = 1


TABLES = ("runs", "ledger", "totals", "states", "root_locus", "frequency_response", "allocation")


class StoreError(RuntimeError):
    """The store cannot be read or written (version mismatch, bad root)."""


RUNS_SCHEMA = pa.schema(
    [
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
        ("settling_time_1pct_s", pa.float64()),
        ("source_energy_J", pa.float64()),
        ("source_energy_total_J", pa.float64()),
        ("dissipated_energy_J", pa.float64()),
        ("peak_input", pa.float64()),
        ("saturated_samples", pa.int64()),
        # Physical parameters of every system, null where they do not apply, so that
        # sweeps can be filtered on columns rather than inside a config blob.
        ("mass_kg", pa.float64()),
        ("stiffness_N_per_m", pa.float64()),
        ("damping_N_s_per_m", pa.float64()),
        ("zeta", pa.float64()),
        # BPE (beam-piezoelectrics-electronics) parameters and figures.
        ("n_modes", pa.int32()),
        ("n_ratio", pa.float64()),
        ("stiffness_form", pa.string()),
        ("opamp_model", pa.string()),
        ("loop", pa.string()),
        ("settling_time_5pct_s", pa.float64()),
        ("settling_time_5pct_open_s", pa.float64()),
        ("stability_limit_positive", pa.float64()),
        ("stability_limit_negative", pa.float64()),
        ("natural_frequencies_Hz", pa.list_(pa.float64())),
        ("vcc_V", pa.float64()),
        ("iq_A", pa.float64()),
        ("opamp_cs_peak_power_W", pa.float64()),
        ("opamp_peak_power_ratio", pa.float64()),
        ("patch_peak_voltages_V", pa.list_(pa.float64())),
        ("patch_voltage_limits_V", pa.list_(pa.float64())),
        ("opamp_peak_power_W", pa.float64()),
        ("actuator_peak_voltage_V", pa.float64()),
        ("opamp_dissipation_ratio", pa.float64()),
        ("rating_exceeded", pa.bool_()),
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
        # The name of the files holding this run's tables: the run id, or the batch id
        # for a point of an in-process batch (one file per table for the whole batch).
        ("file_id", pa.string()),
    ]
)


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


ROOT_LOCUS_SCHEMA = pa.schema(
    [
        ("run_id", pa.string()),
        ("n_ratio", pa.float64()),
        ("pole", pa.int32()),
        ("real_per_s", pa.float64()),
        ("imag_rad_per_s", pa.float64()),
    ]
)


FREQUENCY_RESPONSE_SCHEMA = pa.schema(
    [
        ("run_id", pa.string()),
        ("frequency_Hz", pa.float64()),
        ("magnitude_V_per_V", pa.float64()),
    ]
)


#: One row per primitive and entry of its whole-transient energy matrix ``W_p`` (plant
#: state coordinates, ``E_p = x0^T W_p x0`` [J]); the ``initial_energy`` rows hold ``E``
#: with ``W0 = x0^T E x0`` (see :mod:`pipeline.allocation`).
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


SCHEMAS = {
    "runs": RUNS_SCHEMA,
    "ledger": LEDGER_SCHEMA,
    "totals": TOTALS_SCHEMA,
    "states": STATES_SCHEMA,
    "root_locus": ROOT_LOCUS_SCHEMA,
    "frequency_response": FREQUENCY_RESPONSE_SCHEMA,
    "allocation": ALLOCATION_SCHEMA,
}
