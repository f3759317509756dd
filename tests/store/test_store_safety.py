"""Store maintenance deletes nothing it must keep and nothing outside the store (issue 25,
items 1-3 and the store's part of 8).

- Symbolic links (to folders and to files, outside the store and inside it) in every
  table folder and in ``recordings/``, a linked ``recordings/`` and a linked table folder:
  ``delete``, ``vacuum``, ``compact`` and ``migrate`` never follow one; a canary folder
  outside the store keeps every file, byte for byte.
- Run ids are data, never paths: rows of another writer (a deltalake append to ``runs``
  with the pinned schema) whose run id holds ``..``, ``/`` or an absolute path make no
  command touch a file outside the store; the store refuses to write such an id.
- Every recording a runs row names (a run's own, a multirun's ``<sweep_id>.rrd``, a
  batch's ``<batch_id>.rrd``) survives ``vacuum`` at any retention; orphan recordings go;
  ``delete`` removes a shared recording only with the last run that names it. Locally and
  on the S3 test server (moto, as in tests/store/test_store_s3.py).
- ``store.root`` at a folder of other files is refused; the catalog's bad arguments are
  one line and exit status 2.

The stores are written in this process (SMD runs of 101 samples, a 2-point batch, a
2-job "multirun" through the job path of :func:`pipeline.io.writer.write_result`); the
catalog commands run through its ``main``.
"""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from tests.conftest import smd_config
from tests.conftest_store import PY, REPO, cli_env, completeness_problems, snapshot, table_folders
from tests.store.test_store_s3 import s3  # noqa: F401  (the moto server fixture)
from tests.store.test_store_delta import _write_version_one

#: Three hours ago: older than the default retention (1 h).
OLD = time.time() - 3 * 3600

#: Run ids no writer of this store makes, each a path of some kind.
BAD_IDS = ("../../outside/canary", "../outside/canary", "sub/dir", "..", ".hidden", "", "a b", "x" * 129)


# --------------------------------------------------------------------- helpers
def _age(path: Path) -> None:
    """Make ``path`` (a link itself, not its target) three hours old."""
    os.utime(path, (OLD, OLD), follow_symlinks=False)


@dataclass
class Made:
    """A store with a run of its own recording, a batch and a multirun (each one shared
    recording), all recordings on."""

    root: str
    options: dict
    single: str
    batch_id: str
    batch_runs: list[str]
    sweep_id: str
    sweep_runs: list[str]

    @property
    def all_runs(self) -> set[str]:
        return {self.single, *self.batch_runs, *self.sweep_runs}


def _make_store(root: str, *, options: dict | None = None, sweep_id: str = "sweep-a") -> Made:
    from pipeline.cli.app import run
    from pipeline.cli.batch import run_batch
    from pipeline.io.recording import write_sweep_recording_from_store
    from pipeline.io.store import store_for_writing
    from pipeline.io.writer import write_result
    from pipeline.study.build import build_study
    from pipeline.study.result import execute_study

    def config():
        cfg = smd_config(store__root=root, sim__samples=101)
        cfg["store"]["storage_options"] = dict(options or {})
        cfg["recording"]["enabled"] = True
        return cfg

    with contextlib.redirect_stdout(io.StringIO()):
        single = run(config())["run_id"]
        cfg = config()
        cfg["batch"] = {"parameter": "system.zeta", "values": [0.1, 0.3], "linspace": None, "progress": False}
        batch = run_batch(cfg, overrides=[])
    # A multirun's jobs: each names the sweep's one recording, written when the sweep ends.
    cfg = config()
    cfg["sweep_id"] = sweep_id
    store = store_for_writing(cfg["store"])
    sweep_runs = []
    for job in range(2):
        cfg["controller"]["r"] = 0.5 + job
        written = write_result(execute_study(build_study(cfg)), store=store, overrides=[], job_num=job)
        assert written.recording == store.recording_location(sweep_id)
        sweep_runs.append(written.run_id)
    local = store.recording_path(sweep_id)
    write_sweep_recording_from_store(store=store, sweep_id=sweep_id, path=local)
    store.publish_recording(local)
    batch_runs = store.scan("runs", columns=["run_id"], filter=pc.field("batch_id") == batch["batch_id"])
    return Made(root=root, options=dict(options or {}), single=single, batch_id=batch["batch_id"],
                batch_runs=batch_runs.column("run_id").to_pylist(), sweep_id=sweep_id, sweep_runs=sweep_runs)


@pytest.fixture(scope="module")
def made(tmp_path_factory) -> Made:
    return _make_store(str(tmp_path_factory.mktemp("made") / "store"))


def _copy(made: Made, dest: Path) -> Made:
    shutil.copytree(made.root, dest)
    return Made(**{**made.__dict__, "root": str(dest)})


def _outside(folder: Path) -> Path:
    """A canary folder beside the store: files of the names a store holds, three hours old."""
    folder.mkdir()
    (folder / "sub").mkdir()
    for name, text in (("canary.rrd", "a recording"), ("canary.parquet", "not a parquet file"),
                       ("abs-canary.rrd", "b"), ("sub/deep.txt", "c"), ("part-0.zstd.parquet", "d")):
        (folder / name).write_text(text)
        _age(folder / name)
    _age(folder / "sub")
    return folder


def _intact(before: dict[str, bytes], folder: Path, *, after: str) -> None:
    """Every file that was in ``folder`` is there with the same bytes."""
    now = snapshot(folder)
    lost = sorted(name for name, data in before.items() if now.get(name) != data)
    assert not lost, f"{after} removed or changed {lost} outside the store"


def _catalog(capsys, *args: str) -> tuple[int, str, str]:
    from pipeline.cli.catalog import main

    capsys.readouterr()
    status = main(list(args))
    out, err = capsys.readouterr()
    return status, out, err


def _ok(capsys, *args: str) -> str:
    status, out, err = _catalog(capsys, *args)
    assert status == 0, (args, out, err)
    return out


def _run_ids(root: str, options: dict | None = None) -> set[str]:
    from pipeline.io.store import Store

    return set(Store(root, storage_options=options).scan("runs", columns=["run_id"]).column("run_id").to_pylist())


def _recordings(root: Path) -> set[str]:
    folder = root / "recordings"
    return {p.name for p in folder.iterdir()} if folder.is_dir() else set()


def _row_counts(root: str) -> dict[str, int]:
    from pipeline.io.store import Store

    store = Store(root)
    return {name: store.scan(name, columns=["run_id"]).num_rows for name in store.existing_tables()}


def _forge(root: str, ids: list[str], *, like: str, options: dict | None = None, recording_path=None,
           sweep_id=None) -> None:
    """Rows of another writer: for each id, a copy of run ``like``'s runs row (the pinned
    columns) and of its ledger rows under that id, appended with deltalake."""
    from deltalake import write_deltalake

    from pipeline.io.schema import delta_schema
    from pipeline.io.store import Store

    store = Store(root, storage_options=options)
    uri = lambda table: f"{root}/{table}"  # noqa: E731
    runs_schema = delta_schema("runs")
    row = store.scan("runs", columns=runs_schema.names, filter=pc.field("run_id") == like).to_pylist()[0]
    rows = [{**row, "run_id": i, "recording_path": recording_path, "sweep_id": sweep_id, "batch_id": None}
            for i in ids]
    write_deltalake(uri("runs"), pa.Table.from_pylist(rows, schema=runs_schema), mode="append",
                    schema_mode="merge", storage_options=options or None)
    ledger_schema = delta_schema("ledger")
    ledger = store.scan("ledger", filter=pc.field("run_id").cast(pa.string()) == like).cast(ledger_schema)
    pieces = [ledger.set_column(ledger.schema.get_field_index("run_id"), "run_id",
                                pa.array([i] * ledger.num_rows, pa.string())) for i in ids]
    write_deltalake(uri("ledger"), pa.concat_tables(pieces), mode="append", storage_options=options or None)


# --------------------------------------------------------------------- 1. symlinks
def _plant_links(root: Path, outside: Path, *, within: bool) -> dict[str, list[Path]]:
    """In every table folder and in recordings/: a link to the outside folder and one to
    a file outside; with ``within``, also a link to another table's folder of the store
    (two such make a loop) and a real subfolder holding a link to the outside folder.
    Every link three hours old."""
    planted: dict[str, list[Path]] = {}
    for folder in [*table_folders(root), "recordings"]:
        here = root / folder
        links = {here / "linked-folder": outside,
                 here / ("linked-file.rrd" if folder == "recordings" else "linked-file.parquet"):
                     outside / ("canary.rrd" if folder == "recordings" else "canary.parquet")}
        if within:
            links[here / "inside-link"] = root / ("ledger" if folder != "ledger" else "totals")
            (here / "real-sub").mkdir()
            links[here / "real-sub" / "deeper"] = outside
        for link, target in links.items():
            link.symlink_to(target, target_is_directory=target.is_dir())
            _age(link)
        if within:
            _age(here / "real-sub")
        planted[folder] = list(links)
    return planted


@pytest.mark.slow
@pytest.mark.parametrize("within", [False, True], ids=["links-out", "links-out-in-and-loops"])
def test_maintenance_follows_no_symlink_in_any_table_folder_or_recordings(made, tmp_path, capsys, within):
    from pipeline.io.store import Store

    work = _copy(made, tmp_path / "store")
    root = Path(work.root)
    Store(root).ensure()  # every table's folder: a run creates only the tables it writes
    outside = _outside(tmp_path / "outside")
    before = snapshot(outside)
    planted = _plant_links(root, outside, within=within)
    assert len(planted) == len(table_folders(root)) + 1 >= 10
    rows = _row_counts(work.root)

    dry = Store(root).vacuum(retention_hours=0, dry_run=True)
    _intact(before, outside, after="a dry-run vacuum")
    # Nothing reached through a link is even a candidate; a linked file no table
    # references is (the link alone).
    listed = [name for key, names in dry.items() if key != "orphan runs" for name in names]
    assert not [n for n in listed if "linked-folder/" in n or "inside-link/" in n or "deeper/" in n], listed
    assert "linked-file.parquet" in dry["runs"] and "recordings/linked-file.rrd" in dry["recordings"]

    # The commands, as a maintainer runs them: delete one run (with its own vacuum),
    # compact, vacuum the files the compaction replaced.
    _ok(capsys, "delete", made.single, "--store", work.root, "--retention-hours", "0")
    _intact(before, outside, after="delete")
    for args in (["compact", work.root], ["vacuum", work.root, "--retention-hours", "0"]):
        _ok(capsys, *args)
        _intact(before, outside, after=args[0])
    # The store's own data: every other run whole, no row lost (the links to a live
    # table's folder were never followed to its files).
    assert _run_ids(work.root) == made.all_runs - {made.single}
    assert completeness_problems(root) == []
    after = _row_counts(work.root)
    assert after["runs"] == rows["runs"] - 1 and after["ledger"] == rows["ledger"] * 4 // 5
    # Links to files no table references were unlinked (the links, not their targets);
    # links to folders and what real subfolders hold were left alone.
    for folder, links in planted.items():
        for link in links:
            if "linked-file" in link.name:
                assert not os.path.lexists(link), link
            else:
                assert link.is_symlink(), link


@pytest.mark.slow
def test_a_linked_recordings_folder_and_table_folder_are_left_alone(made, tmp_path, capsys):
    """The layouts a user might make to put part of a store on another disk: the whole
    ``recordings/`` and a table's folder are links. Maintenance works on the rest and
    deletes nothing there."""
    work = _copy(made, tmp_path / "store")
    root = Path(work.root)
    outside = _outside(tmp_path / "outside")
    for name in ("recordings", "totals"):
        shutil.move(root / name, outside / name)
        (root / name).symlink_to(outside / name, target_is_directory=True)
    for name in ("orphan.rrd", "totals/stray.parquet"):
        target = outside / ("recordings" if name == "orphan.rrd" else "") / name
        target.write_text("an orphan a vacuum of the linked folder would take")
        _age(target)
    before = snapshot(outside)

    _ok(capsys, "vacuum", work.root, "--retention-hours", "0")
    _ok(capsys, "delete", *made.sweep_runs, "--store", work.root, "--retention-hours", "0")
    _ok(capsys, "compact", work.root)
    _ok(capsys, "vacuum", work.root, "--retention-hours", "0")
    _intact(before, outside, after="maintenance of a store with linked folders")
    assert _run_ids(work.root) == made.all_runs - set(made.sweep_runs)
    assert completeness_problems(root) == []


# --------------------------------------------------------------------- 2. run ids
@pytest.mark.slow
def test_rows_of_another_writer_with_path_like_run_ids_touch_nothing_outside(made, tmp_path, capsys, caplog):
    work = _copy(made, tmp_path / "store")
    root = Path(work.root)
    outside = _outside(tmp_path / "outside")
    absolute = str(outside / "abs-canary")
    forged = ["../../outside/canary", "../outside/canary", "sub/dir", "..", absolute, ".hidden"]
    # Also what an id like that would name inside the store, to see it is left alone too.
    (root / "recordings" / "sub").mkdir()
    for name in ("sub/dir.rrd", "...rrd"):
        (root / "recordings" / name).write_text("x")
        _age(root / "recordings" / name)
    _forge(work.root, forged, like=made.single)
    # A row naming a recording outside, as a sweep of another writer might.
    _forge(work.root, ["20990101T000000-forgedforged"], like=made.single, sweep_id="../../outside/canary",
           recording_path=str(root / "recordings" / ".." / ".." / "outside" / "canary.rrd"))
    before = snapshot(outside)
    assert _run_ids(work.root) >= set(forged)

    # Every command beside the forged rows; then their deletion; then maintenance again.
    out = _ok(capsys, "list", "--store", work.root, "--json")
    assert "../../outside/canary" in out
    for args in (["vacuum", work.root, "--retention-hours", "0"], ["compact", work.root],
                 ["delete", made.batch_runs[0], "--store", work.root, "--retention-hours", "0"]):
        _ok(capsys, *args)
        _intact(before, outside, after=args[0])
    caplog.clear()
    status, out, err = _catalog(capsys, "delete", *forged, "20990101T000000-forgedforged", "--store", work.root,
                                "--retention-hours", "0")
    assert status == 0, err
    _intact(before, outside, after="delete of the forged runs")
    # The foreign rows go (the user named them); no file is derived from their ids.
    (warning,) = [r.getMessage() for r in caplog.records if "not ids of this store" in r.getMessage()]
    assert "no file is derived from them" in warning and "\n" not in warning
    for args in (["vacuum", work.root, "--retention-hours", "0"], ["compact", work.root]):
        _ok(capsys, *args)
        _intact(before, outside, after=args[0])
    assert _run_ids(work.root) == made.all_runs - {made.batch_runs[0]}
    assert completeness_problems(root) == []
    assert (root / "recordings" / "sub" / "dir.rrd").is_file()  # in a subfolder: never looked at


@pytest.mark.parametrize("bad", BAD_IDS + ("/abs/path",))
def test_an_id_that_is_not_of_the_store_form_never_becomes_a_path(tmp_path, bad):
    from pipeline.io.schema import StoreError
    from pipeline.io.store import Store

    store = Store(tmp_path / "s")
    for call in (store.recording_path, store.recording_location):
        with pytest.raises(StoreError, match="is not an id of this store") as caught:
            call(bad)
        assert "\n" not in str(caught.value)
    with pytest.raises(StoreError, match="is not an id of this store"):
        store.open_run(run_id=bad)


def test_a_run_with_a_path_like_id_is_refused_and_nothing_is_written(made, tmp_path):
    from pipeline.io.schema import StoreError
    from pipeline.io.store import Store

    work = _copy(made, tmp_path / "store")
    store = Store(work.root)
    runs = store.scan("runs", filter=pc.field("run_id") == made.single)
    ledger = store.scan("ledger", filter=pc.field("run_id").cast(pa.string()) == made.single)
    before = snapshot(Path(work.root))
    for column, bad in (("run_id", "../../outside/canary"), ("run_id", "/tmp/abs"), ("batch_id", "../b"),
                        ("sweep_id", "s/../../x")):
        forged = runs.set_column(runs.schema.get_field_index(column), column, pa.array([bad], pa.string()))
        with pytest.raises(StoreError, match=f"{column.replace('_', ' ')} .* is not an id of this store"):
            store.write_run(run_id="20990101T000000-aaaaaaaaaaaa", tables={"runs": forged, "ledger": ledger})
        assert snapshot(Path(work.root)) == before, f"a refused run with a bad {column} left files"


@pytest.mark.parametrize("multirun", [False, True])
def test_a_path_like_sweep_id_is_bad_input(tmp_path, multirun):
    from pipeline.api import run_study
    from pipeline.cli.app import BadInput, validate

    overrides = ["system=smd", "recording=off", f"store.root={tmp_path / 's'}", "sweep_id=../../outside/x"]
    if multirun:
        overrides.append("controller.r=0.1,1")
    with pytest.raises(BadInput, match="sweep_id '../../outside/x' is not an id of this store") as caught:
        validate(overrides, multirun=multirun)
    assert "\n" not in str(caught.value)
    if not multirun:
        with pytest.raises(ValueError, match="sweep_id .* is not an id of this store"):
            run_study(["system=smd", "sim.samples=101", "sweep_id=a/b"], store=tmp_path / "s")
    assert not (tmp_path / "s").exists()


# --------------------------------------------------------------------- 3. recordings kept
@pytest.mark.slow
def test_every_recording_a_row_names_survives_vacuum_and_orphans_go(made, tmp_path, capsys):
    from pipeline.io.store import Store, new_run_id

    work = _copy(made, tmp_path / "store")
    root = Path(work.root)
    named = {f"{made.single}.rrd", f"{made.batch_id}.rrd", f"{made.sweep_id}.rrd"}
    assert _recordings(root) == named
    store = Store(root)
    paths = store.scan("runs", columns=["run_id", "recording_path"]).to_pylist()
    assert {Path(r["recording_path"]).name for r in paths} == named  # each shared one named by its rows
    old_orphans = {f"{new_run_id()}.rrd", "notes.txt", f"batch-{new_run_id()}.rrd"}
    young_orphan = f"{new_run_id()}.rrd"
    for name in [*old_orphans, young_orphan]:
        (root / "recordings" / name).write_text("orphan")
    for name in [*named, *old_orphans]:
        _age(root / "recordings" / name)

    dry = store.vacuum(dry_run=True)
    assert set(dry["recordings"]) == {f"recordings/{n}" for n in old_orphans}
    assert _recordings(root) == named | old_orphans | {young_orphan}
    store.vacuum()  # default retention: the young orphan may be a writer's
    assert _recordings(root) == named | {young_orphan}
    _ok(capsys, "vacuum", str(root), "--retention-hours", "0")
    assert _recordings(root) == named
    assert _run_ids(work.root) == made.all_runs

    # delete: a shared recording goes with the last run that names it, not before.
    steps = [([made.sweep_runs[0]], named), ([made.batch_runs[0]], named),
             ([made.sweep_runs[1]], named - {f"{made.sweep_id}.rrd"}),
             ([made.single, made.batch_runs[1]], set())]
    for ids, left in steps:
        # (delete's own vacuum, at retention 0, keeps what the rows left name too)
        _ok(capsys, "delete", *ids, "--store", str(root), "--retention-hours", "0")
        assert _recordings(root) == left, ids


# --------------------------------------------------------------------- migrate
def test_migrate_follows_no_link_and_skips_path_like_run_ids(made, tmp_path, capsys):
    from pipeline.io.store import Store

    outside = _outside(tmp_path / "outside")
    root = tmp_path / "v1"
    _write_version_one(Path(made.root), root)
    # A foreign row and its ledger rows, with a path for a run id.
    for table in ("runs", "ledger"):
        part = pq.read_table(root / table / f"{made.single}.parquet")
        ids = pa.array(["../../outside/canary"] * part.num_rows, pa.string()).cast(part.schema.field("run_id").type)
        pq.write_table(part.set_column(part.schema.get_field_index("run_id"), "run_id", ids),
                       root / table / "forged.parquet")
    for folder in ("runs", "ledger", "totals"):
        (root / folder / "linked-folder").symlink_to(outside, target_is_directory=True)
        (root / folder / "linked.parquet").symlink_to(outside / "canary.parquet")
    before = snapshot(outside)

    # A backup or staging folder that is a link: refused, nothing moved or deleted.
    for name in ("v1-backup", ".migrating-v2"):
        (root / name).symlink_to(outside, target_is_directory=True)
        listing = sorted(p.name for p in root.iterdir())
        status, out, err = _catalog(capsys, "migrate", str(root))
        assert status == 2 and "symbolic link" in err and len(err.strip().splitlines()) == 1, (out, err)
        assert sorted(p.name for p in root.iterdir()) == listing
        _intact(before, outside, after=f"migrate beside a linked {name}")
        (root / name).unlink()

    _ok(capsys, "migrate", str(root))
    _intact(before, outside, after="migrate")
    assert _run_ids(str(root)) == made.all_runs
    assert completeness_problems(root) == []
    _ok(capsys, "vacuum", str(root), "--retention-hours", "0")
    _ok(capsys, "compact", str(root))
    _intact(before, outside, after="maintenance of the migrated store")
    assert Store(root).scan("ledger", columns=["run_id"]).num_rows == _row_counts(made.root)["ledger"]


# --------------------------------------------------------------------- 8. root and arguments
def test_store_root_at_a_folder_of_other_files_is_refused(made, tmp_path):
    from pipeline.cli.app import BadInput, validate
    from pipeline.io.schema import StoreError
    from pipeline.io.store import Store, check_root

    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "thesis.tex").write_text("mine")
    (busy / "figures").mkdir()
    listing = sorted(p.name for p in busy.iterdir())
    for call in (check_root, Store.for_writing):
        with pytest.raises(StoreError, match=r"holds other files \(figures, thesis.tex\) but no results store"):
            call(busy)
    with pytest.raises(BadInput, match="holds other files"):
        validate(["system=smd", f"store.root={busy}"])
    assert sorted(p.name for p in busy.iterdir()) == listing

    # Accepted: absent, empty (hidden entries do not count), a store being made (its own
    # folders only), a store with foreign files in it.
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / ".keep").write_text("")
    (tmp_path / "starting" / "recordings").mkdir(parents=True)
    store = _copy(made, tmp_path / "store")
    (Path(store.root) / "README.txt").write_text("a note beside the tables")
    for ok in (tmp_path / "absent" / "deeper", tmp_path / "empty", tmp_path / "starting", Path(store.root)):
        assert check_root(ok) == str(ok)


def test_catalog_argument_errors_are_one_line_and_exit_2(made, tmp_path, capsys):
    from pipeline.cli.catalog import main

    cases = {("list", "--limit", "abc"): "argument --limit: expected a whole number",
             ("list", "--limit", "-1"): "argument --limit: must be at least 1",
             ("list", "--limit", "0"): "argument --limit: must be at least 1",
             ("vacuum", "--retention-hours", "soon"): "argument --retention-hours: invalid int value",
             ("list", "--no-such-flag"): "unrecognized arguments: --no-such-flag",
             ("frobnicate",): "invalid choice: 'frobnicate'",
             (): "the following arguments are required: command"}
    for args, expected in cases.items():
        capsys.readouterr()
        with pytest.raises(SystemExit) as caught:
            main([*args, *(["--store", made.root] if args else [])])
        out, err = capsys.readouterr()
        assert caught.value.code == 2 and out == "", args
        assert len(err.strip().splitlines()) == 1 and expected in err and err.startswith("error: "), (args, err)
    newest = sorted(_run_ids(made.root))
    for limit in (1, 3, 100):
        listed = _ok(capsys, "list", "--store", made.root, "--limit", str(limit)).strip().splitlines()
        total = f"{len(newest)} run" + ("s" if len(newest) != 1 else "")
        assert listed[-1] == (total if limit >= len(newest) else f"{limit} of {total}")
    # A real process: the exit status and the one line.
    proc = subprocess.run([PY, "-m", "pipeline.store", "list", "--store", made.root, "--limit", "abc"], cwd=REPO,
                          env=cli_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.strip() == ("error: python -m pipeline.store list: argument --limit: expected a whole number "
                                   "of runs (at least 1), got 'abc'")


# --------------------------------------------------------------------- on object storage
@pytest.mark.slow
def test_on_s3_named_recordings_survive_and_path_like_ids_escape_nothing(s3, capsys, caplog):  # noqa: F811
    import pyarrow.fs as pafs

    from pipeline.io.store import Store

    root = f"s3://{s3.bucket}/safety/store"
    options = s3.options()
    flags = [arg for k, v in options.items() for arg in ("--storage-option", f"{k}={v}")]
    made = _make_store(root, options=options)
    store = Store(root, storage_options=options)
    bucket = store.filesystem.base_fs
    # Canaries outside the store's prefix, where a run id with '..' would lead (pyarrow's
    # S3 paths resolve '..'), and orphans in the store's recordings.
    canaries = {f"{s3.bucket}/safety/outside/canary.rrd": b"canary", f"{s3.bucket}/outside/canary.rrd": b"canary"}
    for key, data in canaries.items():
        with bucket.open_output_stream(key) as out:
            out.write(data)
    orphans = {"20000101T000000-000000000000.rrd", "notes.txt"}
    for path in [*(f"recordings/{name}" for name in orphans), "ledger/stray.parquet"]:
        with store.filesystem.open_output_stream(path) as out:
            out.write(b"orphan")

    def recordings() -> set[str]:
        infos = store.filesystem.get_file_info(pafs.FileSelector("recordings", allow_not_found=True))
        return {i.base_name for i in infos if i.type == pafs.FileType.File}

    def canaries_intact(after: str) -> None:
        for key, data in canaries.items():
            with bucket.open_input_stream(key) as stream:
                assert stream.read() == data, f"{after} changed {key}"

    named = {f"{made.single}.rrd", f"{made.batch_id}.rrd", f"{made.sweep_id}.rrd"}
    assert recordings() == named | orphans
    _forge(root, ["../../outside/canary", "../outside/canary", "a/b"], like=made.single, options=options,
           recording_path=f"{root}/recordings/../../outside/canary.rrd")
    time.sleep(1.1)  # S3 times are whole seconds: the orphans older than the vacuum's start

    _ok(capsys, "vacuum", root, "--retention-hours", "0", *flags)
    assert recordings() == named
    assert store.filesystem.get_file_info("ledger/stray.parquet").type == pafs.FileType.NotFound
    canaries_intact("vacuum")
    status, out, err = _catalog(capsys, "delete", "../../outside/canary", "../outside/canary", "a/b",
                                made.sweep_runs[0], made.batch_runs[0], "--store", root, "--retention-hours", "0",
                                *flags)
    assert status == 0, err
    assert any("not ids of this store" in r.getMessage() for r in caplog.records)
    canaries_intact("delete")
    assert recordings() == named
    # The sweep's last run takes its recording along (delete_runs alone: the vacuum of
    # object storage, a listing and a read of every file, was shown above).
    assert store.delete_runs([made.sweep_runs[1]]) == 1
    assert recordings() == named - {f"{made.sweep_id}.rrd"}
    canaries_intact("the last delete")
    assert _run_ids(root, options) == made.all_runs - set(made.sweep_runs) - {made.batch_runs[0]}
    assert completeness_problems(root, storage_options=options) == []
