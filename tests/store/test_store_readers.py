"""Other tools read the store (issue 18, item 7): deltalake, polars and DuckDB see the
same runs and rows as the analysis loaders, also after compaction and a delete; and the
runs table's config columns (every key of the resolved configuration by its dotted
path) have the types their values have."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest

from analysis.loaders import load_ledger, load_runs
from pipeline.io.store import Store
from pipeline.io.tables import config_array, config_columns, result_tables
from pipeline.study.build import build_study
from pipeline.study.result import execute_study
from tests.conftest import smd_config


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> Store:
    store = Store(tmp_path_factory.mktemp("readers") / "store")
    for i, r in enumerate((0.1, 1.0, 10.0)):
        cfg = smd_config(sim__samples=51, controller__r=r)
        result = execute_study(build_study(cfg))
        run_id = f"20261216T120000-{i:012d}"
        store.write_run(run_id=run_id, tables=result_tables(result, run_id=run_id, meta={"schema_version": 2}))
    return store


def _ledger_rows(store: Store) -> int:
    return len(load_ledger(store.root))


def test_polars_reads_runs_and_ledger(store):
    import polars as pl
    runs = pl.read_delta(store.table_uri("runs"))
    assert sorted(runs["controller.r"].to_list()) == [0.1, 1.0, 10.0]
    assert pl.read_delta(store.table_uri("ledger")).height == _ledger_rows(store)


def test_duckdb_reads_the_tables_file_list(store):
    import duckdb
    from deltalake import DeltaTable

    files = DeltaTable(store.table_uri("runs")).file_uris()
    rows = duckdb.sql(f"select \"controller.r\" as r from read_parquet({files!r}, union_by_name=true) order by r")
    assert [r for (r,) in rows.fetchall()] == [0.1, 1.0, 10.0]


def test_deltalake_datafusion_engine_matches_the_loaders(store):
    from deltalake import DeltaTable

    table = DeltaTable(store.table_uri("ledger")).to_pyarrow_table(engine="datafusion")
    def ordered(frame):
        frame = frame.astype({"run_id": str, "primitive": str})
        return frame.sort_values(["run_id", "primitive", "sample"]).reset_index(drop=True)

    ours, theirs = ordered(load_ledger(store.root)), ordered(table.to_pandas())
    assert np.array_equal(ours["power_W"].to_numpy(), theirs["power_W"].to_numpy())


def test_readers_agree_after_compaction_and_a_delete(store):
    import polars as pl
    store.compact()
    first = load_runs(store.root)["run_id"].iloc[0]
    store.delete_runs([first])
    runs = load_runs(store.root)
    assert first not in set(runs["run_id"]) and len(runs) == 2
    assert pl.read_delta(store.table_uri("runs")).height == 2
    assert pl.read_delta(store.table_uri("ledger")).height == _ledger_rows(store)
    assert set(load_ledger(store.root)["run_id"].astype(str)) == set(runs["run_id"])


def test_config_columns_are_dotted_leaves_without_storage_options():
    cfg = smd_config(controller__r=0.5)
    cfg["store"]["storage_options"] = {"AWS_SECRET_ACCESS_KEY": "secret"}
    columns = config_columns(cfg)
    assert columns["controller.r"] == 0.5 and columns["ic.x0"] == [0.1, 0.0]
    assert columns["system.name"] == "smd" and "system.damping" in columns
    assert not any("storage_options" in key for key in columns)
    assert "experiment" not in columns  # a pinned runs column already


@pytest.mark.parametrize(("values", "expected"), [
    ([1, 2, None], pa.int64()),
    ([1, 2.5], pa.float64()),
    ([True, False], pa.bool_()),
    (["a", None], pa.string()),
    ([[1, 2], [3.5]], pa.list_(pa.float64())),
    ([[0.1, 0.0], None], pa.list_(pa.float64())),
    ([["a"], []], pa.list_(pa.string())),
    ([[1, "a"]], pa.string()),  # mixed: JSON text
    ([[[1], [2]]], pa.string()),  # nested lists: JSON text
])
def test_config_array_types(values, expected):
    assert config_array(values).type == expected


def test_config_array_of_missing_values_has_no_type():
    assert config_array([None, None]) is None
    assert config_array([[], None, []]) is None  # an empty list says nothing of its items


def test_a_list_of_texts_after_empty_lists_is_kept(tmp_path):
    """The default ``disturbance.inputs: []`` first, then ``[mass]``: the second run's
    value reaches its runs column (an empty list once typed the column as numbers)."""
    from analysis.loaders import load_runs
    from tests.analysis.test_sweep_figures import composed_run

    root = tmp_path / "store"
    composed_run(root, ["system=smd", "sim.samples=51"])
    noisy = composed_run(root, ["system=smd", "sim.samples=51", "disturbance=white_noise", "disturbance.inputs=[mass]",
                                "disturbance.s0_N2_s_per_rad=1e-3"])
    runs = load_runs(root).set_index("run_id")
    assert list(runs.loc[noisy, "disturbance.inputs"]) == ["mass"]
