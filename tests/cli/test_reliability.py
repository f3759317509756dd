"""Reliability: rerunning stored runs, older stores, a recording that fails to write."""

from __future__ import annotations

import json
import re

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from analysis.loaders import load_ledger, load_runs

from pipeline.cli.app import run
from pipeline.cli.replay import main as rerun_main
from pipeline.io.schema import SCHEMA_VERSION, StoreError
from pipeline.io.store import DESCRIPTION, Store
from tests.conftest import smd_config, snapshot


def test_rerun_by_id_reproduces_the_ledger_bit_for_bit(tmp_path, capsys):
    cfg = smd_config(store__root=str(tmp_path))
    first = run(cfg)
    assert rerun_main([first["run_id"], "--store", str(tmp_path), "--check"]) == 0
    out = capsys.readouterr().out
    assert "ledgers identical" in out
    runs = load_runs(tmp_path)
    assert len(runs) == 2 and (runs["rerun_of"] == first["run_id"]).sum() == 1
    rerun = runs.loc[runs["rerun_of"] == first["run_id"]].iloc[0]
    assert pd.isna(rerun["sweep_id"]) and pd.isna(rerun["batch_id"])


def test_rerun_of_an_unknown_id_is_one_line_and_exit_2(tmp_path, capsys):
    run(smd_config(store__root=str(tmp_path)))
    assert rerun_main(["no-such-run", "--store", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"error: no run 'no-such-run' in {tmp_path}"


def test_store_of_a_newer_version_fails_naming_both_versions(tmp_path):
    """A store of another version is refused, by the writer and by the analysis loaders,
    with a message that names both versions; nothing is written to it."""
    version = SCHEMA_VERSION + 1
    run(smd_config(store__root=str(tmp_path)))
    Store(tmp_path).delta_table("runs").alter.set_table_description(
        DESCRIPTION.format(table="runs", version=version))
    before = snapshot(tmp_path)
    with pytest.raises(StoreError, match=rf"version {version}\b.*version {SCHEMA_VERSION}\b"):
        run(smd_config(store__root=str(tmp_path)))
    with pytest.raises(StoreError, match=rf"version {version}\b.*version {SCHEMA_VERSION}\b"):
        load_runs(tmp_path)
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("layout", ["store.json", "parquet_files"])
def test_a_version_1_store_is_refused_naming_the_migration(tmp_path, layout):
    """A version-1 store (a folder of parquet files, with or without its store.json) is
    refused by the writer and the loaders, naming the command that migrates it."""
    (tmp_path / "runs").mkdir()
    pq.write_table(pa.table({"run_id": ["20200101T000000-0123456789ab"], "schema_version": [1]}),
                   tmp_path / "runs" / "20200101T000000-0123456789ab.parquet")
    if layout == "store.json":
        (tmp_path / "store.json").write_text(json.dumps({"schema_version": 1}))
    before = snapshot(tmp_path)
    command = f"python -m pipeline.store migrate {tmp_path}"
    with pytest.raises(StoreError, match=re.escape(command)):
        run(smd_config(store__root=str(tmp_path)))
    with pytest.raises(StoreError, match=rf"schema version 1\b.*version {SCHEMA_VERSION}\b.*{re.escape(command)}"):
        load_runs(tmp_path)
    assert snapshot(tmp_path) == before


def test_a_failing_recording_does_not_lose_the_runs_tables(tmp_path, monkeypatch):
    import pipeline.io.recording as recording

    def broken(**kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(recording, "write_recording", broken)
    cfg = smd_config(store__root=str(tmp_path))
    cfg["recording"]["enabled"] = True
    out = run(cfg)
    runs = load_runs(tmp_path)
    assert out["recording"] is None and len(runs) == 1
    assert "recording failed: disk full" in runs.loc[0, "status_detail"]
    assert len(load_ledger(tmp_path, run_ids=[out["run_id"]])) == 501 * 4


def _on_disk_beside_the_logs(root) -> list[str]:
    """Files under the store's table folders that no table's log references."""
    store = Store(root)
    extra = []
    for table in store.existing_tables():
        held = {a["path"] for a in pa.table(store.delta_table(table).get_add_actions(flatten=True)).to_pylist()}
        extra += [f"{table}/{p.name}" for p in (root / table).iterdir() if p.is_file() and p.name not in held]
    return extra


def test_a_failing_table_write_leaves_no_run_and_no_partial_file(tmp_path, monkeypatch):
    from pipeline.io import store as store_module

    real = store_module._DataFile.write

    def fail_on_totals(self, table):
        if self.table == "totals":
            raise OSError("disk full")
        return real(self, table)

    monkeypatch.setattr(store_module._DataFile, "write", fail_on_totals)
    with pytest.raises(OSError, match="disk full"):
        run(smd_config(store__root=str(tmp_path)))
    monkeypatch.undo()
    assert load_runs(tmp_path).empty
    # Nothing was committed, and the ledger file already written was deleted.
    for table in Store(tmp_path).existing_tables():
        assert Store(tmp_path).scan(table).num_rows == 0, table
    assert _on_disk_beside_the_logs(tmp_path) == []
    assert not [p for p in tmp_path.rglob("*") if p.name.startswith(".") or p.name.endswith(".tmp")]


def test_a_failing_runs_commit_leaves_no_run_and_withdraws_its_rows(tmp_path, monkeypatch):
    run(smd_config(store__root=str(tmp_path)))
    kept = set(load_runs(tmp_path)["run_id"])
    before = {t: Store(tmp_path).scan(t).num_rows for t in ("runs", "ledger", "totals", "states", "allocation")}
    real = Store.commit

    def fail_on_runs(self, table, actions, **kw):
        if table == "runs":
            raise OSError("disk full")
        return real(self, table, actions, **kw)

    monkeypatch.setattr(Store, "commit", fail_on_runs)
    with pytest.raises(OSError, match="disk full"):
        run(smd_config(store__root=str(tmp_path)))
    monkeypatch.undo()
    # Its tables were committed before the runs row failed, then withdrawn: no reader,
    # loader or scan of the log, sees any of that run.
    assert set(load_runs(tmp_path)["run_id"]) == kept
    assert set(load_ledger(tmp_path)["run_id"].astype(str)) == kept
    assert {t: Store(tmp_path).scan(t).num_rows for t in before} == before
    for table in ("ledger", "totals", "states", "allocation"):
        ids = set(Store(tmp_path).scan(table, columns=["run_id"]).column("run_id").cast(pa.string()).to_pylist())
        assert ids == kept, table
    # The withdrawn files stay on disk until a vacuum removes them.
    assert sorted(path.split("/")[0] for path in _on_disk_beside_the_logs(tmp_path)) == [
        "allocation", "ledger", "states", "totals"]
    Store(tmp_path).vacuum(retention_hours=0)
    assert _on_disk_beside_the_logs(tmp_path) == []
    assert {t: Store(tmp_path).scan(t).num_rows for t in before} == before


def test_allocator_settings_apply_once_per_process():
    import sys

    from pipeline.cli import memory as allocator

    applied = allocator.configure_allocator()
    if sys.platform.startswith("linux"):
        assert applied is True  # glibc's mallopt accepted both settings
    assert allocator.configure_allocator() is applied  # idempotent
