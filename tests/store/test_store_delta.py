"""The Delta Lake store (schema version 2) through its command lines and loaders:
broken and stray files (concurrency and killed runs: test_store_concurrency.py),
config columns, reruns, many processes in a row (the delta-rs exit-time abort), the run
catalog, and the migration of a version-1 store.

Runs, multiruns, batches, reruns, migrations and the refused commands are real processes
(Hydra's folders and the stores in tmp paths); catalog calls whose exit status is not the
point run their ``main`` in this process to save the ~2 s start-up each."""

from __future__ import annotations

import json
import random
import shutil
import threading
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from tests.conftest_store import (
    ABORT_TEXT,
    BATCH_LINE,
    JOB_LINE,
    RUN_LINE,
    SWEEP_LINE,
    completeness_problems,
    one_error_line,
    orphan_rows,
    referenced_files,
    run,
    run_all,
    snapshot,
    table_folders,
    unreferenced_files,
)

SMD = ["system=smd", "sim.samples=101", "recording=off"]


def _runs(root, **kw):
    from analysis.loaders import load_runs

    return load_runs(root, **kw)


# --------------------------------------------------------------------- a shared store
@dataclass
class Base:
    """A store with a default BPE run, a 3-job SMD multirun and a 3-point SMD batch,
    written by three processes at once."""

    root: Path
    bpe_run: str
    sweep_id: str
    sweep_runs: dict[float, str]  # controller.r -> run id
    batch_id: str
    batch_runs: dict[float, str]  # system.zeta -> run id

    @property
    def all_runs(self) -> set[str]:
        return {self.bpe_run, *self.sweep_runs.values(), *self.batch_runs.values()}

    def copy(self, dest: Path) -> Path:
        shutil.copytree(self.root, dest)
        return dest


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Base:
    work = tmp_path_factory.mktemp("base")
    root = work / "store"
    logs = work / "logs"
    bpe, sweep, batch = run_all([
        ("pipeline", [f"store.root={root}", "recording=off", "system.stages.root_locus=true",
                      f"hydra.run.dir={work}/h-bpe"]),
        ("pipeline", ["-m", *SMD, "controller.r=0.1,1,10", f"store.root={root}", f"hydra.sweep.dir={work}/h-sweep"]),
        ("pipeline", [*SMD, "batch.parameter=system.zeta", "batch.values=[0.1,0.3,0.5]", f"store.root={root}",
                      f"hydra.run.dir={work}/h-batch"]),
    ], cwd=work, logs=logs, parallel=3)
    for proc in (bpe, sweep, batch):
        assert proc.wait() == 0, proc.describe()
    (bpe_run,) = RUN_LINE.findall(bpe.stdout)
    ((sweep_id, count),) = SWEEP_LINE.findall(sweep.stdout)
    assert count == "3", sweep.describe()
    ((batch_id, points),) = BATCH_LINE.findall(batch.stdout)
    assert points == "3", batch.describe()
    runs = _runs(root)
    in_sweep = runs[runs["sweep_id"] == sweep_id]
    in_batch = runs[runs["batch_id"] == batch_id]
    assert len(runs) == 7 and len(in_sweep) == 3 and len(in_batch) == 3, runs[["run_id", "sweep_id", "batch_id"]]
    assert set(in_sweep["run_id"]) == {rid for _, rid, _ in JOB_LINE.findall(sweep.stdout)}
    return Base(root=root, bpe_run=bpe_run, sweep_id=sweep_id,
                sweep_runs=dict(zip(in_sweep["controller.r"], in_sweep["run_id"])),
                batch_id=batch_id, batch_runs=dict(zip(in_batch["system.zeta"], in_batch["run_id"])))


# --------------------------------------------------------------------- 4. config columns
def test_sweep_frame_over_a_config_column_and_bpe_config_columns(base):
    from analysis.frames import sweep_frame
    from analysis.loaders import load_runs, load_totals

    runs = load_runs(base.root, sweep_id=base.sweep_id)
    totals = load_totals(base.root, run_ids=runs["run_id"])
    frame = sweep_frame(runs, totals, parameter="controller.r")
    assert len(frame) == 3
    assert frame["controller.r"].tolist() == [0.1, 1.0, 10.0]
    assert set(frame["run_id"]) == set(base.sweep_runs.values())
    assert np.isfinite(frame["force"]).all()

    bpe = load_runs(base.root, run_ids=[base.bpe_run])
    assert len(bpe) == 1
    assert bpe["system.circuit.r_f"].iloc[0] == 1e5
    assert bpe["system"].iloc[0] == "bpe"
    # A filter on a config column, evaluated while scanning.
    picked = load_runs(base.root, filters=[("controller.r", "==", 0.1)])
    assert picked["run_id"].tolist() == [base.sweep_runs[0.1]]
    # Batch points carry their own swept value as a column.
    zetas = load_runs(base.root, filters=[("batch_id", "==", base.batch_id)])
    assert sorted(zetas["system.zeta"]) == [0.1, 0.3, 0.5]
    assert (zetas["sim.samples"] == 101).all()


# --------------------------------------------------------------------- 2. broken files
def _all_loaders(root) -> dict[str, int]:
    from analysis import loaders

    out = {}
    for name in ("load_runs", "load_ledger", "load_totals", "load_states", "load_allocation", "load_root_locus",
                 "load_frequency_response", "load_open_loop_poles", "load_mode_shapes"):
        out[name] = len(getattr(loaders, name)(root))
    return out


def _scans(root) -> dict[str, tuple[int, frozenset]]:
    from pipeline.io.store import Store

    store = Store(root)
    out = {}
    for table in store.existing_tables():
        scanned = store.scan(table)
        out[table] = (scanned.num_rows, frozenset(scanned.column("run_id").cast(pa.string()).to_pylist()))
    return out


def test_broken_and_stray_files_are_never_read_and_vacuum_removes_them(base, tmp_path):
    from analysis.loaders import load_energy_allocation
    from pipeline.io.schema import table_names
    from pipeline.io.store import Store

    root = base.copy(tmp_path / "store")
    loaders_before = _all_loaders(root)
    scans_before = _scans(root)
    assert all(n > 0 for n in loaders_before.values()), loaders_before
    tables = table_folders(root)
    # A table is created when first written: those the base store's runs wrote.
    assert set(tables) <= set(table_names()) and {"runs", "ledger", "totals", "states"} <= set(tables), tables
    placed: dict[str, list[str]] = {}
    rng = random.Random(7)
    for table in tables:
        folder = root / table
        live = sorted(referenced_files(root, table))
        source = folder / live[0] if live else next((root / "ledger").glob("part-*.parquet"))
        data = source.read_bytes()
        names = [f"part-{uuid.uuid4().hex}.zstd.parquet", "garbage.parquet", "empty.parquet", "notes.txt"]
        (folder / names[0]).write_bytes(data[: len(data) // 2])  # truncated copy of a live file
        (folder / names[1]).write_bytes(b"PAR1" + rng.randbytes(2000) + b"PAR1")
        (folder / names[2]).write_bytes(b"")
        (folder / names[3]).write_text("a note someone left in the table's folder\n")
        placed[table] = names

    assert _all_loaders(root) == loaders_before
    assert _scans(root) == scans_before
    assert len(load_energy_allocation(root, run_id=base.sweep_runs[1.0]).names) == 4

    removed = Store(root).vacuum(retention_hours=0)
    for table, names in placed.items():
        left = [n for n in names if (root / table / n).exists()]
        assert not left, f"vacuum left {left} in {table}/ (it reported {removed.get(table)})"
    assert unreferenced_files(root) == {}
    assert _all_loaders(root) == loaders_before
    assert _scans(root) == scans_before


# --------------------------------------------------------------------- 5. reruns
def test_rerun_of_a_batch_point_and_of_a_multirun_job(base, tmp_path):
    from analysis.loaders import load_ledger, load_runs

    root = base.copy(tmp_path / "store")
    point = base.batch_runs[0.3]
    job = base.sweep_runs[10.0]
    rerun_point, rerun_job = run_all([
        ("pipeline.rerun", [point, "--store", str(root), "--check"]),
        ("pipeline.rerun", [job, "--store", str(root), "--check"]),
    ], cwd=tmp_path, logs=tmp_path / "logs")
    for proc in (rerun_point, rerun_job):
        assert proc.wait() == 0, proc.describe()
        assert "ledgers identical" in proc.stdout, proc.describe()

    runs = load_runs(root)
    assert len(runs) == len(base.all_runs) + 2
    assert not runs["run_id"].duplicated().any()
    for old, swept, value in ((point, "system.zeta", 0.3), (job, "controller.r", 10.0)):
        new = runs[runs["rerun_of"] == old]
        assert len(new) == 1, runs[["run_id", "rerun_of"]]
        assert new["sweep_id"].isna().all() and new["batch_id"].isna().all(), new[["sweep_id", "batch_id"]]
        assert new[swept].iloc[0] == value
        new_id = new["run_id"].iloc[0]
        a = load_ledger(root, run_ids=[old]).sort_values(["primitive", "sample"]).reset_index(drop=True)
        b = load_ledger(root, run_ids=[new_id]).sort_values(["primitive", "sample"]).reset_index(drop=True)
        assert len(a) == len(b) == 101 * 4
        for column in ("time_s", "power_W", "energy_J", "energy_simpson_J"):
            assert np.array_equal(a[column].to_numpy(), b[column].to_numpy()), column
    # The rerun of a job does not join its sweep, nor the point's rerun its batch.
    sweep = load_runs(root, sweep_id=base.sweep_id)
    assert set(sweep["run_id"]) == set(base.sweep_runs.values())
    assert set(load_runs(root, filters=[("batch_id", "==", base.batch_id)])["run_id"]) == set(base.batch_runs.values())
    assert set(load_runs(root, sweep_id=base.batch_id)["run_id"]) == set(base.batch_runs.values())
    assert completeness_problems(root) == []


# --------------------------------------------------------------------- 7. the catalog
def _catalog(*args: str) -> tuple[str, list[str]]:
    return ("pipeline.store", list(args))


def _catalog_in_process(capsys, *args: str) -> str:
    """``python -m pipeline.store ARGS`` in this process (its ``main``): stdout, asserting
    exit status 0 and nothing on stderr."""
    from pipeline.cli.catalog import main

    capsys.readouterr()
    status = main(list(args))
    out, err = capsys.readouterr()
    assert status == 0 and err == "", (args, status, err)
    return out


def test_catalog_list_show_diff_delete_and_bad_input(base, tmp_path, capsys):
    from pipeline.io.store import Store

    root = base.copy(tmp_path / "store")
    s = str(root)
    r01, r10 = base.sweep_runs[0.1], base.sweep_runs[10.0]
    victim = base.batch_runs[0.1]
    logs = tmp_path / "logs"

    # Bad input: one line on stderr, exit status 2, nothing changed (real processes).
    before = snapshot(root)
    refused = run_all([
        _catalog("list", "--store", str(tmp_path / "no-store"), "--json"),
        _catalog("show", "20260101T000000-000000000000", "--store", s),
        _catalog("list", "--store", s, "--where", "controller.rr=0.1"),
        _catalog("list", "--store", s, "--where", "controller.r"),
        _catalog("delete", victim, "20260101T000000-000000000000", "--store", s),
    ], cwd=tmp_path, logs=logs, parallel=3)
    for proc in refused:
        assert proc.wait() == 2, proc.describe()
        assert one_error_line(proc).startswith("error: "), proc.describe()
        assert proc.stdout.strip() == "", proc.describe()
    assert snapshot(root) == before, "a refused catalog command changed the store"
    assert not (tmp_path / "no-store").exists()
    assert "controller.rr" in refused[2].stderr

    listed = json.loads(_catalog_in_process(capsys, "list", "--store", s, "--json"))
    assert {row["run_id"] for row in listed} == base.all_runs
    created = [row["created_utc"] for row in listed]
    assert created == sorted(created, reverse=True), "list is not newest first"
    assert all(row["controller.r"] is not None for row in listed if row["system"] == "smd")
    where = json.loads(_catalog_in_process(capsys, "list", "--store", s, "--where", "controller.r=0.1",
                                           "--where", "sim.samples=101", "--json"))
    assert [row["run_id"] for row in where] == [r01]
    where = json.loads(_catalog_in_process(capsys, "list", "--store", s, "--where", "system.zeta=0.3", "--json"))
    assert [row["run_id"] for row in where] == [base.batch_runs[0.3]]
    limited = json.loads(_catalog_in_process(capsys, "list", "--store", s, "--system", "smd", "--status", "ok",
                                             "--sweep", base.sweep_id, "--limit", "2", "--json"))
    # Newest by creation time (run ids made in the same second do not sort by it).
    sweep = _runs(root, sweep_id=base.sweep_id).sort_values(["created_utc", "run_id"], ascending=False)
    newest_two = list(sweep["run_id"][:2])
    assert len(limited) == 2 and {row["sweep_id"] for row in limited} == {base.sweep_id}
    assert sorted(row["run_id"] for row in limited) == sorted(newest_two)
    assert json.loads(_catalog_in_process(capsys, "list", "--store", s, "--system", "chain", "--json")) == []
    text = _catalog_in_process(capsys, "list", "--store", s)
    assert text.strip().splitlines()[-1] == f"{len(base.all_runs)} runs"
    assert text.splitlines()[0].split()[:2] == ["run_id", "created_utc"]

    shown = json.loads(_catalog_in_process(capsys, "show", r01, "--store", s, "--json"))
    assert shown["run"]["run_id"] == r01 and shown["run"]["sweep_id"] == base.sweep_id
    assert shown["config"]["controller.r"] == 0.1 and shown["config"]["system.name"] == "smd"
    assert shown["headline"]["status"] == "ok" and shown["headline"]["samples"] == 101
    assert shown["where"]["tables"]["ledger"] == 101 * 4
    assert shown["where"]["tables"]["totals"] == 4
    assert shown["where"]["tables"]["states"] == 101 * 3

    diff = json.loads(_catalog_in_process(capsys, "diff", r01, r10, "--store", s, "--json"))
    assert diff["runs"] == [r01, r10]
    assert diff["config"]["controller.r"] == {"a": 0.1, "b": 10.0}
    assert "system.zeta" not in diff["config"]
    assert "controller.r" in _catalog_in_process(capsys, "diff", r01, r10, "--store", s)

    # delete (a real process): gone from every table and from the list.
    deleted = run("pipeline.store", ["delete", victim, "--store", s, "--json"], cwd=tmp_path, logs=logs)
    assert deleted.wait() == 0, deleted.describe()
    assert json.loads(deleted.stdout)["deleted"] == [victim]
    after = json.loads(_catalog_in_process(capsys, "list", "--store", s, "--json"))
    assert {row["run_id"] for row in after} == base.all_runs - {victim}
    store = Store(root)
    for table in store.existing_tables():
        ids = set(store.scan(table, columns=["run_id"]).column("run_id").cast(pa.string()).to_pylist())
        assert victim not in ids, f"{table} still has rows of the deleted run"
    # delete --sweep: every run of the sweep, and nothing else.
    gone = json.loads(_catalog_in_process(capsys, "delete", "--sweep", base.sweep_id, "--store", s, "--json"))
    assert sorted(gone["deleted"]) == sorted(base.sweep_runs.values())
    left = json.loads(_catalog_in_process(capsys, "list", "--store", s, "--json"))
    assert {row["run_id"] for row in left} == base.all_runs - {victim, *base.sweep_runs.values()}
    assert orphan_rows(root) == {}
    assert completeness_problems(root) == []


def test_catalog_where_value_of_the_wrong_type_is_bad_input(base, tmp_path):
    """``--where controller.r=abc`` (text for a float column) is bad input like an unknown
    column: one line on stderr, exit status 2, not a traceback."""
    root = base.copy(tmp_path / "store")
    before = snapshot(root)
    proc = run("pipeline.store", ["list", "--store", str(root), "--where", "controller.r=abc"], cwd=tmp_path,
               logs=tmp_path / "logs")
    assert proc.wait() == 2, proc.describe()
    assert "controller.r" in one_error_line(proc), proc.describe()
    assert snapshot(root) == before


# --------------------------------------------------------------------- 8. migration
def _write_version_one(source: Path, dest: Path) -> dict[str, list[str]]:
    """A version-1 store at ``dest`` holding ``source``'s runs: ``store.json``, and per
    table one parquet file per run (per batch for batch points) in version 1's schemas
    (runs: ``file_id`` where version 2 has ``batch_id``, no config columns)."""
    from pipeline.io.schema import runs_schema, table_schema
    from pipeline.io.store import Store

    store = Store(source)
    pinned = runs_schema()
    v1_runs = pa.schema([pa.field("file_id", pa.string()) if f.name == "batch_id" else f for f in pinned])
    runs = store.scan("runs", columns=[n for n in pinned.names])
    file_ids = [b if b is not None else r for r, b in zip(runs.column("run_id").to_pylist(),
                                                          runs.column("batch_id").to_pylist())]
    runs = runs.drop_columns(["batch_id"]).append_column("file_id", pa.array(file_ids, pa.string()))
    runs = runs.set_column(runs.schema.get_field_index("schema_version"), "schema_version",
                           pa.array([1] * runs.num_rows, pa.int32()))
    runs = runs.select(v1_runs.names).cast(v1_runs)
    dest.mkdir(parents=True)
    (dest / "store.json").write_text(json.dumps({"schema_version": 1}))
    written: dict[str, list[str]] = {}
    groups: dict[str, list[str]] = {}
    for run_id, file_id in zip(runs.column("run_id").to_pylist(), file_ids):
        groups.setdefault(file_id, []).append(run_id)
    for table in ("runs", "ledger", "totals", "states"):
        rows = runs if table == "runs" else store.scan(table).cast(table_schema(table))
        (dest / table).mkdir()
        for file_id, ids in groups.items():
            part = rows.filter(pc.is_in(rows.column("run_id").cast(pa.string()), value_set=pa.array(ids)))
            assert part.num_rows > 0
            pq.write_table(part, dest / table / f"{file_id}.parquet")
            written.setdefault(table, []).append(f"{file_id}.parquet")
    return written


def test_version_one_store_is_refused_until_migrated(base, tmp_path, capsys):
    from analysis.loaders import StoreVersionError, load_ledger, load_runs, load_states, load_totals

    root = tmp_path / "v1"
    written = _write_version_one(base.root, root)
    before = snapshot(root)
    logs = tmp_path / "logs"
    refused_run, refused_list = run_all([
        ("pipeline", [*SMD, f"store.root={root}", f"hydra.run.dir={tmp_path}/h"]),
        ("pipeline.store", ["list", "--store", str(root)]),
    ], cwd=tmp_path, logs=logs)
    for proc in (refused_run, refused_list):
        assert proc.wait() == 2, proc.describe()
        assert "python -m pipeline.store migrate" in one_error_line(proc), proc.describe()
    for loader in (load_runs, load_ledger):
        with pytest.raises(StoreVersionError, match="python -m pipeline.store migrate"):
            loader(root)
    assert snapshot(root) == before, "a refused command or loader changed the version-1 store"

    migrated = run("pipeline.store", ["migrate", str(root)], cwd=tmp_path, logs=logs)
    assert migrated.wait() == 0, migrated.describe()

    old, new = load_runs(base.root), load_runs(root)
    assert sorted(new["run_id"]) == sorted(old["run_id"])
    assert not new["run_id"].duplicated().any()
    old, new = old.set_index("run_id").sort_index(), new.set_index("run_id").sort_index()
    for column in ("controller.r", "system.zeta", "sim.samples", "system.circuit.r_f", "system.name", "batch_id",
                   "sweep_id", "initial_energy_J", "source_energy_J"):
        assert column in new.columns, f"migrated runs table lacks {column}"
        a, b = old[column], new[column]
        assert a.isna().equals(b.isna()), column
        assert (a[a.notna()] == b[b.notna()]).all(), column
    assert (new["schema_version"] == 2).all()
    for loader, keys in ((load_ledger, ["run_id", "primitive", "sample"]), (load_totals, ["run_id", "primitive"]),
                         (load_states, ["run_id", "channel", "sample"])):
        a = loader(base.root).astype({"run_id": str}).sort_values(keys).reset_index(drop=True)
        b = loader(root).astype({"run_id": str}).sort_values(keys).reset_index(drop=True)
        assert len(a) == len(b) > 0, loader.__name__
        for column in a.columns:
            x, y = a[column].to_numpy(), b[column].to_numpy()
            if x.dtype.kind == "f":
                assert np.array_equal(x, y, equal_nan=True), (loader.__name__, column)
            else:
                assert [str(v) for v in x] == [str(v) for v in y], (loader.__name__, column)
    assert completeness_problems(root) == []
    backup = root / "v1-backup"
    assert (backup / "store.json").is_file()
    for table, names in written.items():
        assert sorted(p.name for p in (backup / table).iterdir()) == sorted(names), table
    assert not (root / "store.json").exists()
    # The migrated store is an ordinary version-2 store now.
    listed = json.loads(_catalog_in_process(capsys, "list", "--store", str(root), "--json"))
    assert {row["run_id"] for row in listed} == base.all_runs


# --------------------------------------------------------------------- 6. many processes
@pytest.mark.slow
def test_fifty_cli_processes_in_a_row_all_exit_zero(base, tmp_path):
    """25 SMD runs and 25 catalog calls (list, show, compact, vacuum), in two lanes of 25
    consecutive processes each: every one exits 0 (the delta-rs exit-time abort would be
    exit status 134 with ``terminate called`` on stderr)."""
    root = base.copy(tmp_path / "store")
    s = str(root)
    catalog = [["list", "--store", s, "--json"], ["show", base.bpe_run, "--store", s, "--json"],
               ["compact", s], ["vacuum", s], ["list", "--store", s, "--where", "controller.r=0.1"]]
    lanes: list[list[tuple[str, list[str]]]] = [[], []]
    for i in range(50):
        k, j = i % 2, i // 2  # lane 0: run, catalog, run, ...; lane 1: catalog, run, ...
        if (j + k) % 2 == 0:
            lanes[k].append(("pipeline", ["system=smd", "sim.samples=51", "recording=off",
                                          f"controller.r={1 + i / 10}", f"store.root={s}",
                                          f"hydra.run.dir={tmp_path}/h/{i}"]))
        else:
            lanes[k].append(("pipeline.store", catalog[i % len(catalog)]))
    assert sum(m == "pipeline" for lane in lanes for m, _ in lane) == 25
    results: list[list] = [[], []]

    def go(k: int) -> None:
        for module, args in lanes[k]:
            results[k].append(run(module, args, cwd=tmp_path, logs=tmp_path / "logs" / str(k)))

    threads = [threading.Thread(target=go, args=(k,)) for k in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    procs = results[0] + results[1]
    assert len(procs) == 50
    failed = [p for p in procs if p.wait() != 0 or ABORT_TEXT in p.stderr]
    assert not failed, "\n\n".join(p.describe() for p in failed)
    runs = _runs(root)
    assert len(runs) == len(base.all_runs) + 25 and not runs["run_id"].duplicated().any()
    assert completeness_problems(root) == []


def test_vacuum_and_compact_after_a_table_creation_was_killed(base, tmp_path):
    """A writer killed while creating the store's tables leaves a table folder whose
    ``_delta_log`` holds no commit: maintenance must still work (and the next writer
    creates the table)."""
    root = base.copy(tmp_path / "store")
    log = root / "mode_shapes" / "_delta_log"
    shutil.rmtree(root / "mode_shapes")
    log.mkdir(parents=True)
    (log / f"_commit_{uuid.uuid4()}.json.tmp").write_text("{")
    procs = run_all([("pipeline.store", ["vacuum", str(root), "--retention-hours", "0"]),
                     ("pipeline.store", ["compact", str(root)])], cwd=tmp_path, logs=tmp_path / "logs", parallel=1)
    for proc in procs:
        assert proc.wait() == 0, proc.describe()
    assert len(_runs(root)) == len(base.all_runs)


def test_vacuum_between_the_commits_of_a_long_batch_keeps_its_rows(base, tmp_path, monkeypatch):
    """A batch's points get their run ids (their UTC time) when each point is computed,
    and are committed together at the end, ``runs`` last. A vacuum with the default
    retention that runs after the batch's ledger commit and before its runs commit must
    not take the rows of points computed more than the retention ago for orphans (here,
    a point made two hours ago; the vacuum runs where a concurrent one could)."""
    from datetime import datetime, timedelta, timezone

    from pipeline.io.store import Store, new_run_id

    root = base.copy(tmp_path / "store")
    store = Store(root)
    old = base.sweep_runs[1.0]
    point = new_run_id(now=datetime.now(timezone.utc) - timedelta(hours=2))

    def as_point(table: pa.Table) -> pa.Table:
        i = table.schema.get_field_index("run_id")
        ids = pa.array([point] * table.num_rows, pa.string())
        typ = table.schema.field(i).type
        return table.set_column(i, "run_id", pc.dictionary_encode(ids).cast(typ)
                                if pa.types.is_dictionary(typ) else ids)

    writer = store.open_run(run_id="batch-" + point)
    for name in ("ledger", "totals", "states"):
        writer.append(name, as_point(store.scan(name, filter=pc.field("run_id").cast(pa.string()) == old)))
    runs_row = as_point(store.scan("runs", filter=pc.field("run_id") == old))
    commit = Store.commit
    vacuumed = []

    def commit_after_a_vacuum(self, table, actions, **kw):
        if table == "runs":
            vacuumed.append(Store(root).vacuum())  # default retention, as a cron job would
        return commit(self, table, actions, **kw)

    monkeypatch.setattr(Store, "commit", commit_after_a_vacuum)
    writer.commit(runs=runs_row)
    monkeypatch.undo()
    assert vacuumed, "the vacuum did not run"
    assert point in set(_runs(root)["run_id"])
    assert completeness_problems(root) == [], f"vacuum took {vacuumed[0]['orphan runs']} for orphans"


def test_tables_are_checkpointed_every_ten_versions(tmp_path):
    """The store's tables write a checkpoint every CHECKPOINT_INTERVAL versions, so a
    commit or a reader replays fewer commits than that (Delta's default is 100); the
    tables read whole across the checkpoint."""
    import deltalake

    from pipeline.io.store import CHECKPOINT_INTERVAL, Store
    from pipeline.io.tables import result_tables
    from pipeline.study.build import build_study
    from pipeline.study.result import execute_study
    from tests.conftest import smd_config

    result = execute_study(build_study(smd_config(sim__samples=21)))
    store = Store(tmp_path / "store")
    ids = [f"r{k:03d}" for k in range(CHECKPOINT_INTERVAL + 1)]
    for run_id in ids:
        store.write_run(run_id=run_id, tables=result_tables(result, run_id=run_id, meta={}))
    for table in ("runs", "ledger"):
        dt = deltalake.DeltaTable(str(tmp_path / "store" / table))
        assert dt.metadata().configuration["delta.checkpointInterval"] == str(CHECKPOINT_INTERVAL)
        log = tmp_path / "store" / table / "_delta_log"
        checkpoints = sorted(int(p.name.split(".")[0]) for p in log.glob("*.checkpoint.parquet"))
        # Delta's default would have none before version 100.
        assert checkpoints and dt.version() - checkpoints[-1] < CHECKPOINT_INTERVAL, (table, checkpoints)
        rows = Store(tmp_path / "store").scan(table, columns=["run_id"]).column("run_id").cast(pa.string())
        assert set(rows.to_pylist()) == set(ids)


def test_a_table_is_created_when_first_written(tmp_path):
    """A store's first run creates the tables it writes, not every table; each carries
    the store's description (its schema version) and checkpoint interval."""
    import contextlib
    import io

    import deltalake

    from pipeline.cli.app import run
    from pipeline.io.schema import SCHEMA_VERSION, table_names
    from pipeline.io.store import CHECKPOINT_INTERVAL, Store
    from tests.conftest import smd_config

    root = tmp_path / "store"
    with contextlib.redirect_stdout(io.StringIO()):
        run(smd_config(store__root=str(root)))
    created = set(table_folders(root))
    assert {"runs", "ledger", "totals", "states"} <= created < set(table_names()), created
    assert not {"design", "front", "mean_power"} & created, created
    for table in created:
        metadata = deltalake.DeltaTable(str(root / table)).metadata()
        assert metadata.description.endswith(f"schema version {SCHEMA_VERSION}"), (table, metadata.description)
        assert metadata.configuration["delta.checkpointInterval"] == str(CHECKPOINT_INTERVAL), table
    assert Store(root).scan("runs").num_rows == 1
