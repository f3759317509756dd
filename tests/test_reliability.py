"""Reliability: rerunning stored runs, older stores, a recording that fails to write."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from pipeline.cli.app import run
from pipeline.cli.replay import main as rerun_main
from pipeline.io.schema import SCHEMA_VERSION, StoreError
from pipeline.io.store import Store
from tests.conftest import smd_config


def test_rerun_by_id_reproduces_the_ledger_bit_for_bit(tmp_path, capsys):
    cfg = smd_config(store__root=str(tmp_path))
    first = run(cfg)
    assert rerun_main([first["run_id"], "--store", str(tmp_path), "--check"]) == 0
    out = capsys.readouterr().out
    assert "ledgers identical" in out
    runs = pd.read_parquet(tmp_path / "runs")
    assert len(runs) == 2 and (runs["rerun_of"] == first["run_id"]).sum() == 1


def test_rerun_of_an_unknown_id_is_one_line_and_exit_2(tmp_path, capsys):
    run(smd_config(store__root=str(tmp_path)))
    assert rerun_main(["no-such-run", "--store", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"error: no run 'no-such-run' in {tmp_path}"


@pytest.mark.parametrize("version", [SCHEMA_VERSION - 1, SCHEMA_VERSION + 1])
def test_store_of_another_version_fails_naming_both_versions(tmp_path, version):
    """An older (or newer) store is refused, by the writer and by the analysis loaders,
    with a message that names both versions; nothing is written to it."""
    from analysis.loaders import load_runs

    run(smd_config(store__root=str(tmp_path)))
    (tmp_path / "store.json").write_text(json.dumps({"schema_version": version}))
    before = sorted(p.name for p in (tmp_path / "runs").iterdir())
    with pytest.raises(StoreError, match=rf"version {version}\b.*version {SCHEMA_VERSION}\b"):
        run(smd_config(store__root=str(tmp_path)))
    with pytest.raises(Exception, match=rf"{version}.*{SCHEMA_VERSION}|{SCHEMA_VERSION}.*{version}"):
        load_runs(tmp_path)
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == before


def test_a_failing_recording_does_not_lose_the_runs_tables(tmp_path, monkeypatch):
    import pipeline.io.recording as recording

    def broken(**kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(recording, "write_recording", broken)
    cfg = smd_config(store__root=str(tmp_path))
    cfg["recording"]["enabled"] = True
    out = run(cfg)
    runs = pd.read_parquet(tmp_path / "runs")
    assert out["recording"] is None and len(runs) == 1
    assert "recording failed: disk full" in runs.loc[0, "status_detail"]
    assert (tmp_path / "ledger" / f"{out['run_id']}.parquet").is_file()


def test_a_failing_table_write_leaves_no_run_and_no_partial_file(tmp_path, monkeypatch):
    import pyarrow.parquet as pq

    real = pq.write_table

    def fail_on_totals(table, path, **kw):
        if "totals" in str(path):
            raise OSError("disk full")
        return real(table, path, **kw)

    monkeypatch.setattr(pq, "write_table", fail_on_totals)
    with pytest.raises(OSError):
        run(smd_config(store__root=str(tmp_path)))
    assert not (tmp_path / "runs").exists() or not list((tmp_path / "runs").glob("*.parquet"))
    assert not list(tmp_path.rglob(".*.tmp"))


def test_allocator_settings_apply_once_per_process():
    import sys

    from pipeline.cli import memory as allocator

    applied = allocator.configure_allocator()
    if sys.platform.startswith("linux"):
        assert applied is True  # glibc's mallopt accepted both settings
    assert allocator.configure_allocator() is applied  # idempotent
