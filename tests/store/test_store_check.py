"""Damaged data files and ``python -m pipeline.store check`` (issue 25, item 7).

A committed data file that is damaged (truncated, missing), and log entries that point
where the store must not go (a path with ``..``, a symbolic link to a file outside the
store): ``check`` names each with the runs it holds and exits non-zero, ``compact``
compacts around them with one line each, the loaders raise one StoreError line naming
file and run, ``check --repair`` removes them from their tables through the log and says
which runs lost which rows, a second check is clean, and nothing outside the store (a
canary folder) is touched; the same on the local S3 server. Damage met by vacuum and
delete is one line too, and stray files in ``runs/`` (item 8) are named, not taken for a
version-1 store.

The store is written in this process (three SMD runs); ``compact`` runs as a process,
since its one line on stderr is what is tested.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline.io.schema import StoreError
from pipeline.io.store import Store
from tests.conftest_store import run, snapshot
from tests.store.test_store_s3 import s3  # noqa: F401  (the local S3 server, a module fixture)

A, B, C = "20261225T010000-00000000000a", "20261225T010001-00000000000b", "20261225T010002-00000000000c"


@pytest.fixture(scope="module")
def smd_result():
    from pipeline.study.build import build_study
    from pipeline.study.result import execute_study
    from tests.conftest import smd_config

    return execute_study(build_study(smd_config(sim__samples=21)))


def _write(root: Path, result, run_ids) -> None:
    from pipeline.io.tables import result_tables

    store = Store(root)
    for run_id in run_ids:
        store.write_run(run_id=run_id, tables=result_tables(result, run_id=run_id, meta={}))


def _entry(root: Path, table: str, run_id: str) -> dict:
    """The log's entry of the file of ``table`` that holds ``run_id`` alone."""
    (entry,) = [e for e in Store(root).logged_files(table) if e["first_run"] == e["last_run"] == run_id]
    return entry


def _truncate(root: Path, table: str, run_id: str) -> dict:
    entry = _entry(root, table, run_id)
    path = root / table / entry["path"]
    with open(path, "r+b") as handle:
        handle.truncate(path.stat().st_size // 2)
    return entry


def _log_entry(root: Path, table: str, path: str, *, rows: int, size: int, run_id: str) -> None:
    """Commit an add action naming ``path`` to ``table`` (as a hostile writer of a
    shared store could)."""
    import deltalake
    from deltalake.transaction import AddAction

    dt = deltalake.DeltaTable(str(root / table))
    stats = json.dumps({"numRecords": rows, "minValues": {"run_id": run_id}, "maxValues": {"run_id": run_id}})
    dt.create_write_transaction([AddAction(path, size, {}, 0, True, stats)], mode="append", schema=dt.schema())


def _check(capsys, root: Path, *args: str) -> tuple[int, list[str]]:
    from pipeline.cli.catalog import main

    code = main(["check", str(root), *args])
    captured = capsys.readouterr()
    return code, captured.out.strip().splitlines()


@pytest.fixture
def damaged(tmp_path, smd_result):
    """A store of runs A, B, C with damage in four tables and two hostile log entries,
    and a canary folder outside it (also linked from inside)."""
    root = tmp_path / "store"
    _write(root, smd_result, [A, B, C])
    outside = tmp_path / "outside"
    outside.mkdir()
    canary = outside / "canary.parquet"
    pq.write_table(pa.table({"run_id": [A], "value": [1.0]}), canary)
    (outside / "canary.txt").write_text("keep me")
    os.symlink(outside, root / "totals" / "evil")  # a linked folder inside a table folder
    os.symlink(canary, root / "states" / "link.zstd.parquet")
    damage = {
        ("ledger", A): _truncate(root, "ledger", A),
        ("totals", A): _truncate(root, "totals", A),
        ("runs", B): _truncate(root, "runs", B),
    }
    missing = _entry(root, "allocation", C)
    (root / "allocation" / missing["path"]).unlink()
    damage[("allocation", C)] = missing
    size = canary.stat().st_size
    _log_entry(root, "states", "link.zstd.parquet", rows=1, size=size, run_id=A)
    _log_entry(root, "totals", "../../outside/canary.parquet", rows=1, size=size, run_id=A)
    return root, outside, damage


def test_check_compact_loaders_and_repair_around_damaged_files(damaged, capsys, tmp_path):
    from analysis.loaders import load_ledger, load_runs, load_totals

    root, outside, damage = damaged
    outside_before = snapshot(outside)

    # check: one line per damaged file naming it and its run, exit status 1.
    code, lines = _check(capsys, root)
    assert code == 1, lines
    problems = [line for line in lines if line.startswith("damaged: ")]
    assert len(problems) == 6, lines
    for (table, run_id), entry in damage.items():
        (line,) = [p for p in problems if f"{table}/{entry['path']}" in p]
        assert f"run {run_id}" in line and f"{entry['rows']} row(s)" in line, line
    assert any("truncated" in p for p in problems) and any("missing" in p for p in problems)
    assert any("states/link.zstd.parquet is a symbolic link" in p for p in problems), problems
    assert any("../../outside/canary.parquet is a path outside" in p for p in problems), problems

    # The loaders: one StoreError line naming the file and the run, not a raw ArrowInvalid.
    with pytest.raises(StoreError) as caught:
        load_ledger(root, run_ids=[A])
    message = str(caught.value)
    assert "\n" not in message and damage[("ledger", A)]["path"] in message and A in message, message
    assert not isinstance(caught.value, pa.ArrowException)
    with pytest.raises(StoreError) as caught:
        load_runs(root)
    assert damage[("runs", B)]["path"] in str(caught.value) and B in str(caught.value)
    with pytest.raises(StoreError, match="outside the table's folder"):
        load_totals(root, run_ids=[A])  # the escaping entry is refused before any file is opened

    # compact: goes on around the damaged files, one line each on stderr, exit 0.
    before = {t: len(Store(root).logged_files(t)) for t in ("ledger", "runs", "totals", "allocation")}
    proc = run("pipeline.store", ["compact", str(root)], cwd=tmp_path, logs=tmp_path / "logs")
    assert proc.wait() == 0, proc.describe()
    assert "Traceback" not in proc.stderr, proc.describe()
    warned = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(warned) == 6, proc.describe()
    for (table, run_id), entry in damage.items():
        assert sum(f"{table}/{entry['path']}" in line and run_id in line for line in warned) == 1, proc.describe()
    assert "skipped 6 damaged file(s)" in proc.stdout, proc.describe()
    after = {t: len(Store(root).logged_files(t)) for t in before}
    # Each table's two sound files became one; the damaged one is still there.
    assert after == {t: n - 1 for t, n in before.items()}, (before, after)

    # check --repair: removes them through the log, says which runs lost which rows.
    code, lines = _check(capsys, root, "--repair")
    assert code == 0, lines
    for (table, run_id), entry in damage.items():
        (line,) = [line for line in lines if f"removed {table}/{entry['path']}" in line]
        if table == "runs":
            assert f"run(s) {run_id} lost their runs row" in line, line
        else:
            assert f"run(s) {run_id} lost {entry['rows']} row(s) of {table}" in line, line
    assert lines[-1].endswith("removed from their tables (the files stay until a vacuum removes them)"), lines
    code, lines = _check(capsys, root)
    assert code == 0 and lines[-1].endswith(": clean"), lines

    # The store reads again: B is gone, A lost its ledger and totals rows, C its allocation.
    assert sorted(load_runs(root)["run_id"]) == [A, C]
    assert set(load_ledger(root)["run_id"].astype(str)) == {C}
    assert set(load_totals(root)["run_id"].astype(str)) == {C}
    # The damaged files are left for vacuum; nothing outside the store changed, and the links are still links.
    for (table, _), entry in damage.items():
        if table != "allocation":
            assert (root / table / entry["path"]).is_file()
    assert snapshot(outside) == outside_before
    assert (outside / "canary.txt").read_text() == "keep me"
    assert (root / "totals" / "evil").is_symlink() and (root / "states" / "link.zstd.parquet").is_symlink()


def test_check_of_a_sound_store_is_clean_and_json(tmp_path, smd_result, capsys):
    root = tmp_path / "store"
    _write(root, smd_result, [A, B])
    before = snapshot(root)
    code, lines = _check(capsys, root)
    assert code == 0 and lines[-1].endswith(": clean"), lines
    code, lines = _check(capsys, root, "--repair")
    assert code == 0 and lines[-1].endswith(": clean"), lines
    assert snapshot(root) == before, "check of a sound store changed it"
    _truncate(root, "totals", B)
    code, lines = _check(capsys, root, "--json")
    report = json.loads("\n".join(lines))
    assert code == 1 and [d["table"] for d in report["damaged"]] == ["totals"], report
    assert report["damaged"][0]["first_run"] == B and report["removed"] == []


# --------------------------------------------------------------------- stray files (item 8)
def test_a_stray_file_in_runs_is_named_not_taken_for_a_version_one_store(tmp_path, capsys):
    from analysis.loaders import StoreMissingError, load_runs
    from pipeline.cli.catalog import main

    root = tmp_path / "not-a-store"
    (root / "runs").mkdir(parents=True)
    (root / "runs" / "junk.parquet").write_bytes(b"not parquet at all" * 20)
    (root / "runs" / "notes.txt").write_text("x")
    assert Store(root).schema_version() is None
    Store(root).check_version()  # a new store, not a version-1 one
    assert main(["list", "--store", str(root)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "runs/junk.parquet" in err and "migrate" not in err, repr(err)
    with pytest.raises(StoreMissingError, match="runs/junk.parquet"):
        load_runs(root)
    # Beside a version-1 runs file (a parquet file with runs rows) it is still version 1.
    pq.write_table(pa.table({"run_id": [A], "status": ["ok"]}), root / "runs" / f"{A}.parquet")
    assert Store(root).schema_version() == 1


def test_stray_files_do_not_stop_a_store_and_vacuum_removes_them(tmp_path, smd_result, capsys):
    from analysis.loaders import load_runs
    from pipeline.cli.catalog import main

    root = tmp_path / "store"
    _write(root, smd_result, [A])
    strays = [root / "runs" / "junk.parquet", root / "runs" / f"{B}.parquet"]
    strays[0].write_bytes(b"garbage" * 50)
    pq.write_table(pa.table({"run_id": [B], "status": ["ok"]}), strays[1])  # looks like a version-1 runs file
    old = 1_000_000_000  # 2001: older than any retention
    for path in strays:
        os.utime(path, (old, old))
    Store(root).check_version()
    assert main(["list", "--store", str(root), "--json"]) == 0
    assert [r["run_id"] for r in json.loads(capsys.readouterr().out)] == [A]
    _write(root, smd_result, [C])
    assert sorted(load_runs(root)["run_id"]) == [A, C]
    removed = Store(root).vacuum(retention_hours=1)
    assert sorted(Path(p).name for p in removed["runs"]) == sorted(p.name for p in strays), removed
    assert not strays[0].exists() and not strays[1].exists()
    assert sorted(load_runs(root)["run_id"]) == [A, C]


def test_vacuum_and_delete_name_a_damaged_file_in_one_line(tmp_path, smd_result):
    from pipeline.io.store import DamagedFileError

    root = tmp_path / "store"
    _write(root, smd_result, [A, B])
    entry = _truncate(root, "ledger", A)
    for action in (lambda: Store(root).vacuum(retention_hours=0), lambda: Store(root).delete_runs([A])):
        with pytest.raises(DamagedFileError) as caught:
            action()
        message = str(caught.value)
        assert "\n" not in message and entry["path"] in message and f"run {A}" in message, message
        assert "check" in message and "--repair" in message


# --------------------------------------------------------------------- object storage
@pytest.mark.slow
def test_check_and_repair_on_object_storage(s3, smd_result, capsys):
    import boto3

    from analysis.loaders import load_totals
    from pipeline.io.tables import result_tables

    options = s3.options()
    root = f"s3://{s3.bucket}/check-store"
    store = Store(root, storage_options=options)
    for run_id in (A, B):
        store.write_run(run_id=run_id, tables=result_tables(smd_result, run_id=run_id, meta={}))
    client = boto3.client("s3", endpoint_url=s3.endpoint, aws_access_key_id="testing",
                          aws_secret_access_key="testing", region_name="us-east-1")
    canaries = {"outside/canary.txt": b"keep me", "check-store-sibling/totals/x.parquet": b"keep me too"}
    for key, body in canaries.items():
        client.put_object(Bucket=s3.bucket, Key=key, Body=body)
    entry = _entry_of(store, "totals", A)
    key = f"check-store/totals/{entry['path']}"
    body = client.get_object(Bucket=s3.bucket, Key=key)["Body"].read()
    client.put_object(Bucket=s3.bucket, Key=key, Body=body[: len(body) // 2])
    flags = [item for k, v in options.items() for item in ("--storage-option", f"{k}={v}")]

    from pipeline.cli.catalog import main

    assert main(["check", root, *flags]) == 1
    out = capsys.readouterr().out
    assert f"totals/{entry['path']} is truncated" in out and f"run {A}" in out, out
    damaged: list = []
    Store(root, storage_options=options).compact(damaged=damaged)
    assert [p.path for p in damaged] == [entry["path"]]
    assert main(["check", root, "--repair", *flags]) == 0
    out = capsys.readouterr().out
    assert f"run(s) {A} lost {entry['rows']} row(s) of totals" in out, out
    assert main(["check", root, *flags]) == 0
    assert capsys.readouterr().out.strip().endswith(": clean")
    assert set(load_totals(root, storage_options=options)["run_id"].astype(str)) == {B}
    for key, body in canaries.items():
        assert client.get_object(Bucket=s3.bucket, Key=key)["Body"].read() == body, key


def _entry_of(store: Store, table: str, run_id: str) -> dict:
    (entry,) = [e for e in store.logged_files(table) if e["first_run"] == e["last_run"] == run_id]
    return entry
