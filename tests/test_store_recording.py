"""The results store (atomic per-run files, pinned schemas, version check) and recordings."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq
import pytest

from pipeline.io.tables import result_tables
from pipeline.io.recording import write_recording
from pipeline.io.schema import SCHEMA_VERSION, StoreError, table_schema
from pipeline.io.store import Store, new_run_id
from pipeline.study.build import build_study
from pipeline.study.result import execute_study
from tests.conftest import smd_config


@pytest.fixture(scope="module")
def result():
    return execute_study(build_study(smd_config()))


def write(store: Store, result, run_id: str):
    return store.write_run(run_id=run_id, tables=result_tables(result, run_id=run_id, meta={"schema_version": SCHEMA_VERSION}))


def test_each_run_is_its_own_file_with_the_pinned_schema(tmp_path, result):
    store = Store(tmp_path / "s")
    ids = [new_run_id() for _ in range(3)]
    assert len(set(ids)) == 3
    for run_id in ids:
        paths = write(store, result, run_id)
        for table, path in paths.items():
            assert path.name == f"{run_id}.parquet"
            assert pq.read_schema(path).remove_metadata() == table_schema(table).remove_metadata()
    runs = pd.read_parquet(store.root / "runs")
    assert sorted(runs["run_id"]) == sorted(ids)
    ledger = pd.read_parquet(store.root / "ledger", filters=[("run_id", "==", ids[1])])
    assert set(ledger["run_id"].astype(str)) == {ids[1]} and len(ledger) == 501 * 4
    assert not list(store.root.rglob(".*"))  # no temporary files left behind


def test_hidden_temporary_files_are_invisible_to_readers(tmp_path, result):
    store = Store(tmp_path / "s")
    write(store, result, "a")
    # A writer that died mid-write leaves only a hidden temporary file behind.
    (store.root / "runs" / ".b.parquet.1234.tmp").write_bytes(b"PAR1 half a file")
    assert list(pd.read_parquet(store.root / "runs")["run_id"]) == ["a"]


def test_runs_row_is_written_last(tmp_path, result, monkeypatch):
    store = Store(tmp_path / "s")
    order = []
    real = pq.write_table

    def spy(table, path, **kw):
        order.append(Path(path).parent.name)
        return real(table, path, **kw)

    monkeypatch.setattr(pq, "write_table", spy)
    write(store, result, "r")
    assert order[-1] == "runs" and set(order) == {"runs", "ledger", "totals", "states", "allocation"}


def test_store_of_another_schema_version_is_refused_naming_both(tmp_path, result):
    store = Store(tmp_path / "s")
    store.ensure()
    (store.root / "store.json").write_text(json.dumps({"schema_version": SCHEMA_VERSION + 1}))
    with pytest.raises(StoreError, match=rf"version {SCHEMA_VERSION + 1}.*version {SCHEMA_VERSION}"):
        write(store, result, "r")


def test_recording_has_every_channel_on_the_time_timeline(tmp_path, result):
    path = write_recording(result=result, path=tmp_path / "rec" / "r1.rrd", run_id="r1")
    assert path.is_file() and not list(path.parent.glob(".*"))
    rerun = Path(sys.executable).parent / "rerun"
    verify = subprocess.run([rerun, "rrd", "verify", str(path)], capture_output=True, text=True, timeout=60)
    assert verify.returncode == 0, verify.stderr
    printed = subprocess.run([rerun, "rrd", "print", str(path)], capture_output=True, text=True, timeout=60)
    text = printed.stdout + printed.stderr
    for entity in ("/states/position_m", "/states/velocity_m_per_s", "/states/force_N",
                   "/power/source/force", "/energy/dissipator/damper", "/stored/spring", "/energy/residual"):
        lines = [ln for ln in text.splitlines() if f"- {entity} -" in ln]
        assert any("with 501 rows" in ln and "Scalars" in ln for ln in lines), (entity, lines)


def test_ledger_stride_decimates_tables_but_not_totals(tmp_path):
    full = execute_study(build_study(smd_config(sim__samples=1001)))
    cfg = smd_config(sim__samples=1001)
    cfg["sim"]["ledger_stride"] = 10
    thin = execute_study(build_study(cfg))
    tables = result_tables(thin, run_id="t", meta={})
    ledger = tables["ledger"].to_pandas()
    assert sorted(ledger["sample"].unique()) == list(range(0, 1001, 10))
    assert len(tables["states"].to_pandas()) == 101 * 3
    # Totals and the residual use every sample: identical to the undecimated run.
    pd.testing.assert_frame_equal(thin.totals_frame(), full.totals_frame())
    assert thin.ledger.max_relative_residual == full.ledger.max_relative_residual


def test_streamed_tables_equal_whole_tables(tmp_path, result):
    store = Store(tmp_path / "s")
    store.write_run(run_id="a", tables=result_tables(result, run_id="a", meta={"schema_version": SCHEMA_VERSION}))
    store.write_run(run_id="b", tables=result_tables(result, run_id="b", meta={"schema_version": SCHEMA_VERSION},
                                                        streaming=True))
    for table in ("ledger", "states"):
        # Same rows; the category order of the dictionary columns may differ.
        a = pd.read_parquet(store.table_path(table, "a")).drop(columns="run_id")
        b = pd.read_parquet(store.table_path(table, "b")).drop(columns="run_id")
        for frame in (a, b):
            for col in frame.select_dtypes("category"):
                frame[col] = frame[col].astype(str)
        pd.testing.assert_frame_equal(a, b)
    assert pq.ParquetFile(store.table_path("ledger", "b")).metadata.num_row_groups == 4


def test_compacting_the_runs_table_keeps_every_run_once(tmp_path, result):
    from analysis import load_ledger, load_runs

    store = Store(tmp_path / "s")
    for run_id in ("a", "b", "c"):
        write(store, result, run_id)
    assert store.compact_runs() == 3
    assert len(list((store.root / "runs").glob("*.parquet"))) == 1
    write(store, result, "d")  # a run written after the compaction keeps its own file
    runs = load_runs(store.root)
    assert sorted(runs["run_id"]) == ["a", "b", "c", "d"]
    assert len(load_ledger(store.root, run_ids=["b"])) == 501 * 4
    # A reader during a compaction may see a run in two files: it is reported once.
    import shutil

    merged = next((store.root / "runs").glob("compact-*.parquet"))
    shutil.copy(merged, store.root / "runs" / "compact-copy.parquet")
    assert sorted(load_runs(store.root)["run_id"]) == ["a", "b", "c", "d"]
