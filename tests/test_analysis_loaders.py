"""Loaders over a small store: filters in pyarrow, only completed runs, version check."""

from __future__ import annotations

import json
import shutil

import pandas as pd
import pyarrow.compute as pc
import pyarrow.parquet as pq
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
from tests.test_analysis_support import smd_run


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


def test_reading_runs_or_one_ledger_opens_no_other_ledger_file(store_copy):
    root, ids = store_copy
    # A corrupt ledger file: any loader that opened it would fail.
    (root / "ledger" / f"{ids['place']}.parquet").write_bytes(b"not parquet at all")
    assert len(load_runs(root)) == 4
    assert len(load_totals(root)) == 16
    assert not load_ledger(root, run_ids=[ids["low"]]).empty
    with pytest.raises(Exception):
        load_ledger(root, run_ids=[ids["place"]])


def test_incomplete_runs_and_hidden_files_are_ignored(store_copy, caplog):
    root, ids = store_copy
    # A run that wrote its ledger and totals but not (yet) its runs row.
    orphan = "20990101T000000-0123456789ab"
    for table in ("ledger", "totals"):
        data = pq.read_table(root / table / f"{ids['low']}.parquet").to_pandas()
        data["run_id"] = orphan
        data.to_parquet(root / table / f"{orphan}.parquet")
    # Temporary files as Store.write_run leaves them while writing.
    (root / "runs" / f".{orphan}.parquet.1a2b3c4d.tmp").write_bytes(b"half written")
    shutil.copy(root / "runs" / f"{ids['low']}.parquet", root / "runs" / f".{orphan}.parquet.5e6f7a8b.tmp")
    (root / "ledger" / f".{orphan}.parquet.9c0d1e2f.tmp").write_bytes(b"half written")

    assert set(load_runs(root)["run_id"]) == set(ids.values())
    assert orphan not in set(load_ledger(root, primitives="force")["run_id"].astype(str))
    assert orphan not in set(load_totals(root)["run_id"])
    with caplog.at_level("WARNING", logger="analysis.loaders"):
        assert load_ledger(root, run_ids=[orphan]).empty
    assert orphan in caplog.text


def test_schema_version_mismatch_names_both_versions(store_copy):
    root, _ = store_copy
    (root / "store.json").write_text(json.dumps({"schema_version": SCHEMA_VERSION + 98}))
    with pytest.raises(StoreVersionError, match=rf"version {SCHEMA_VERSION + 98}.*version {SCHEMA_VERSION}"):
        load_runs(root)
    with pytest.raises(StoreVersionError):
        load_ledger(root, run_ids=["x"])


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
