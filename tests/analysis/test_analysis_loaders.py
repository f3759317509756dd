"""Loaders over a small store: filters in pyarrow, only completed runs, version check."""

from __future__ import annotations

import json
import re
import shutil
import uuid
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pytest

from analysis.frames import energy_budget, energy_shares, pivot_ledger, stored_energy, sweep_frame
from analysis.loaders import (
    StoreMissingError,
    StoreVersionError,
    load_ledger,
    load_runs,
    load_states,
    load_totals,
)
from analysis.selection import select_latest_run, select_latest_sweep
from pipeline.io.schema import SCHEMA_VERSION
from pipeline.io.store import DESCRIPTION, Store
from tests.analysis.test_analysis_support import smd_run


@pytest.fixture(scope="module")
def small_store(tmp_path_factory):
    """Four SMD runs: a two-point dlqr sweep, one place run, one fig4_1 run."""
    root = tmp_path_factory.mktemp("loaders") / "store"
    ids = {
        "low": smd_run(root, sweep_id="s1", system__zeta=0.1),
        "high": smd_run(root, sweep_id="s1", system__zeta=0.2),
        "place": smd_run(root, controller__design="place"),
        "fig4_1": smd_run(root, experiment="fig4_1"),
    }
    return root, ids


@pytest.fixture
def store_copy(small_store, tmp_path):
    root, ids = small_store
    copy = tmp_path / "store"
    shutil.copytree(root, copy)
    return copy, ids


def test_load_runs_filters_by_column_and_expression(small_store):
    root, ids = small_store
    runs = load_runs(root)
    # Oldest first: the order the runs were made in.
    assert list(runs["run_id"]) == [ids[k] for k in ("low", "high", "place", "fig4_1")]
    assert set(load_runs(root, sweep_id="s1")["run_id"]) == {ids["low"], ids["high"]}
    assert list(load_runs(root, controller="place")["run_id"]) == [ids["place"]]
    assert list(load_runs(root, experiment="fig4_1")["run_id"]) == [ids["fig4_1"]]
    assert load_runs(root, system="bpe").empty
    dnf = load_runs(root, filters=[("zeta", ">", 0.15), ("controller", "==", "dlqr")])
    assert set(dnf["run_id"]) == {ids["high"]}
    expr = load_runs(root, filters=pc.field("sweep_id").is_null(), columns=["run_id", "zeta"])
    assert list(expr.columns) == ["run_id", "zeta"]
    assert set(expr["run_id"]) == {ids["place"], ids["fig4_1"]}
    picked = load_runs(root, run_ids=[ids["place"], "no-such-run"], columns=["run_id"])
    assert list(picked["run_id"]) == [ids["place"]]


def test_load_runs_empty_result_keeps_columns(small_store):
    root, _ = small_store
    empty = load_runs(root, sweep_id="nothing", columns=["run_id", "zeta"])
    assert empty.empty and list(empty.columns) == ["run_id", "zeta"]
    with pytest.raises(KeyError, match="no column"):
        load_runs(root, columns=["run_id", "not_a_column"])


def test_run_tables_filter_by_run_and_primitive(small_store):
    root, ids = small_store
    ledger = load_ledger(root, run_ids=[ids["fig4_1"]], primitives=["damper", "force"])
    assert set(ledger["run_id"].astype(str)) == {ids["fig4_1"]}
    assert set(ledger["primitive"].astype(str)) == {"damper", "force"}
    assert len(ledger) == 2 * 501
    early = load_ledger(root, run_ids=[ids["fig4_1"]], primitives="force", filters=[("time_s", "<=", 1.0)],
                        columns=["time_s", "energy_J"])
    assert list(early.columns) == ["time_s", "energy_J"] and early["time_s"].max() <= 1.0
    totals = load_totals(root, primitives="force")
    assert len(totals) == 4 and set(totals["primitive"]) == {"force"}
    states = load_states(root, run_ids=[ids["low"], ids["high"]], channels="position_m")
    assert set(states["run_id"].astype(str)) == {ids["low"], ids["high"]}
    assert set(states["channel"].astype(str)) == {"position_m"}
    # Categories unified across files: one set for both runs.
    assert set(states["run_id"].cat.categories) == {ids["low"], ids["high"]}


def _file_of(root, table: str, run_id: str) -> Path:
    """The data file the table's log holds a run's rows in (each run commits its own)."""
    actions = pa.table(Store(root).delta_table(table).get_add_actions(flatten=True)).to_pylist()
    (path,) = [a["path"] for a in actions if a["min.run_id"] == a["max.run_id"] == run_id]
    return root / table / path


def test_reading_runs_or_one_ledger_opens_no_other_ledger_file(store_copy):
    root, ids = store_copy
    # A corrupt ledger file in the log: any loader that opened it would fail.
    _file_of(root, "ledger", ids["place"]).write_bytes(b"not parquet at all")
    assert len(load_runs(root)) == 4
    assert len(load_totals(root)) == 16
    assert not load_ledger(root, run_ids=[ids["low"]]).empty
    with pytest.raises(Exception):
        load_ledger(root, run_ids=[ids["place"]])


def _commit_without_runs_row(root, run_id: str, rows: dict[str, pa.Table], monkeypatch) -> None:
    """Commit a run's tables as a writer killed just before its runs row would (nothing
    of it runs after: it withdraws nothing)."""
    from pipeline.io.store import RunWriter

    store = Store(root)
    real = Store.commit

    def killed(self, table, actions, **kw):
        if table == "runs":
            raise KeyboardInterrupt
        return real(self, table, actions, **kw)

    with monkeypatch.context() as patch:
        patch.setattr(Store, "commit", killed)
        patch.setattr(RunWriter, "_withdraw", lambda self, tables, run_ids: None)
        writer = store.open_run(run_id=run_id)
        for table, data in rows.items():
            writer.append(table, data)
        row = store.scan("runs").slice(0, 1)
        row = row.set_column(row.schema.get_field_index("run_id"), "run_id", pa.array([run_id]))
        with pytest.raises(KeyboardInterrupt):
            writer.commit(runs=row)


def test_incomplete_runs_and_stray_files_are_ignored(store_copy, caplog, monkeypatch):
    root, ids = store_copy
    store = Store(root)
    # A run that committed its ledger and totals but not its runs row (killed), made
    # long ago (a vacuum's retention is long past).
    orphan = "20200101T000000-0123456789ab"
    rows = {}
    for table in ("ledger", "totals"):
        data = store.scan(table, filter=pc.field("run_id").cast(pa.string()) == ids["low"])
        rows[table] = data.set_column(0, "run_id", pa.array([orphan] * data.num_rows, pa.string()))
    _commit_without_runs_row(root, orphan, rows, monkeypatch)
    assert len(store.scan("ledger", filter=pc.field("run_id").cast(pa.string()) == orphan)) == 501 * 4
    # Files in the table folders that no log references: a killed writer's whole runs
    # file, a half-written one, a truncated copy of a ledger file, a text file.
    runs_row = store.scan("runs", filter=pc.field("run_id") == ids["low"]).to_pandas().assign(run_id=orphan)
    runs_row.to_parquet(root / "runs" / f"part-{uuid.uuid4().hex}.zstd.parquet")
    (root / "runs" / f"part-{uuid.uuid4().hex}.zstd.parquet").write_bytes(b"half written")
    whole = _file_of(root, "ledger", ids["high"]).read_bytes()
    (root / "ledger" / f"part-{uuid.uuid4().hex}.zstd.parquet").write_bytes(whole[: len(whole) // 3])
    (root / "totals" / "README.txt").write_text("not a table file")

    def check() -> None:
        assert set(load_runs(root)["run_id"]) == set(ids.values()) and len(load_runs(root)) == 4
        assert orphan not in set(load_ledger(root, primitives="force")["run_id"].astype(str))
        assert len(load_ledger(root, primitives="force")) == 4 * 501
        assert orphan not in set(load_totals(root)["run_id"]) and len(load_totals(root)) == 16
        assert store.scan("runs").num_rows == 4
        with caplog.at_level("WARNING", logger="analysis.loaders"):
            assert load_ledger(root, run_ids=[orphan]).empty
        assert orphan in caplog.text

    check()
    # A vacuum removes the orphan's rows and every file the log does not reference.
    removed = store.vacuum(retention_hours=0)
    assert removed["orphan runs"] == [orphan]
    assert len(removed["runs"]) == 2 and "README.txt" in removed["totals"]
    check()
    assert store.scan("ledger", filter=pc.field("run_id").cast(pa.string()) == orphan).num_rows == 0
    for table in ("runs", "ledger", "totals"):
        referenced = {a["path"] for a in pa.table(store.delta_table(table).get_add_actions(flatten=True)).to_pylist()}
        assert {p.name for p in (root / table).iterdir() if p.is_file()} == referenced, table


def test_schema_version_mismatch_names_both_versions(store_copy):
    root, _ = store_copy
    Store(root).delta_table("runs").alter.set_table_description(
        DESCRIPTION.format(table="runs", version=SCHEMA_VERSION + 98))
    with pytest.raises(StoreVersionError, match=rf"version {SCHEMA_VERSION + 98}.*version {SCHEMA_VERSION}"):
        load_runs(root)
    with pytest.raises(StoreVersionError):
        load_ledger(root, run_ids=["x"])


def test_a_version_1_store_is_refused_naming_the_migration(store_copy):
    root, _ = store_copy
    (root / "store.json").write_text(json.dumps({"schema_version": 1}))
    for load in (load_runs, load_ledger, load_totals):
        with pytest.raises(StoreVersionError, match=re.escape(f"python -m pipeline.store migrate {root}")):
            load(root)


def test_missing_store_says_so(tmp_path):
    with pytest.raises(StoreMissingError, match="not a results store"):
        load_runs(tmp_path / "nowhere")


def test_pivot_ledger_one_and_several_runs(small_store):
    root, ids = small_store
    one = pivot_ledger(load_ledger(root, run_ids=[ids["fig4_1"]]))
    assert one.shape == (501, 4)
    assert list(one.columns) == ["mass", "spring", "damper", "force"]  # the model's order
    assert one.index.name == "time_s" and one.index.is_monotonic_increasing
    both = pivot_ledger(load_ledger(root, run_ids=[ids["low"], ids["high"]]), value="power_W",
                        primitives=["force", "damper"])
    assert both.shape == (501, 4)
    assert both.columns.names == ["run_id", "primitive"]
    assert set(both.columns.get_level_values("primitive")) == {"force", "damper"}
    stored = stored_energy(load_ledger(root, run_ids=[ids["fig4_1"]]))
    assert stored.iloc[0] == pytest.approx(0.005, rel=1e-12)


def test_energy_shares_and_budget_balance(small_store):
    root, ids = small_store
    totals = load_totals(root, run_ids=[ids["fig4_1"]])
    shares = energy_shares(totals)
    by_name = shares.set_index("primitive")["share"]
    assert by_name["damper"] == pytest.approx(0.3037, abs=1e-3)
    assert by_name["force"] == pytest.approx(-0.6867, abs=1e-3)
    for measure in ("horizon", "transient"):
        budget = energy_budget(energy_shares(totals, measure=measure))
        sums = budget.groupby("side")["share"].sum()
        assert sums["in"] == pytest.approx(sums["out"], rel=1e-9)
        assert (budget["share"] >= 0).all()
    with pytest.raises(ValueError, match="measure"):
        energy_shares(totals, measure="forever")


def test_sweep_frame_sorts_and_keeps_latest_repeat(store_copy):
    root, ids = store_copy
    repeat = smd_run(root, sweep_id="s1", system__zeta=0.1)
    runs = load_runs(root, sweep_id="s1")
    frame = sweep_frame(runs, load_totals(root, run_ids=runs["run_id"]), parameter="zeta",
                        primitive=["force", "damper"], value="energy_end_J")
    assert list(frame.columns) == ["run_id", "zeta", "force", "damper"]
    assert list(frame["zeta"]) == [0.1, 0.2]
    assert frame.loc[0, "run_id"] == repeat
    assert frame.attrs["value"] == "energy_end_J"


def test_selection_prefers_experiment_runs_outside_sweeps():
    t = pd.Timestamp("2026-01-01", tz="UTC")
    runs = pd.DataFrame({
        "run_id": ["a", "b", "c", "d", "e"],
        "created_utc": [t + pd.Timedelta(seconds=i) for i in range(5)],
        "experiment": ["fig4_1", "fig4_1", "fig4_1", None, None],
        "sweep_id": [None, None, "sw", "sw2", "sw2"],
        "system": ["smd"] * 5,
        "zeta": [0.15, 0.15, 1.0, 0.1, 0.2],
    })
    assert select_latest_run(runs, experiments="fig4_1")["run_id"] == "b"
    assert select_latest_run(runs, experiments=("fig4_9", "fig4_1"))["run_id"] == "b"
    assert select_latest_run(runs, experiments="fig4_5") is None
    fallback = select_latest_run(runs, experiments="fig4_5", predicate=lambda r: r["zeta"] < 0.15)
    assert fallback["run_id"] == "d"
    assert select_latest_sweep(runs, parameter="zeta", min_points=2) == "sw2"
    assert select_latest_sweep(runs, parameter="zeta", min_points=3) is None
