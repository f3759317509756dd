"""Migrate a version-1 store (a folder of parquet files per table) to Delta tables.

Version 1 kept one parquet file per run (or batch) and table, ``<table>/<id>.parquet``,
and a ``store.json``. :func:`migrate_store` writes every readable file's rows into a new
version-2 store beside the old one, then swaps the folders: the old files end up in
``<root>/v1-backup/`` (deleted by hand once the migrated store has been checked). Runs
rows get what version 2 adds: ``batch_id`` (from version 1's ``file_id``) and a column
per config key (from ``config_json``). An unreadable file is skipped with a warning, as
version 1's readers skipped it, and so is a row whose run id is not of the store's
form (:func:`pipeline.io.store.check_store_id`: ids name files, so none that could be a
path is carried over). The migration follows no symbolic link out of the store: it
refuses a staging or backup folder that is one.
"""

from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from pipeline.io.schema import SCHEMA_VERSION, StoreError, table_names, table_schema
from pipeline.io.store import ID_PATTERN, Store, is_store_id
from pipeline.io.tables import runs_table

log = logging.getLogger(__name__)

#: Where the version-1 files go, below the root.
BACKUP = "v1-backup"

_STAGING = ".migrating-v2"


def _readable(path: Path) -> pa.Table | None:
    try:
        return pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        log.warning("skipped %s: not a readable parquet file (%s)", path, exc)
        return None


def _v1_files(folder: Path) -> list[Path]:
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.glob("*.parquet") if not p.name.startswith((".", "_")))


def _with_store_ids(table: pa.Table, *, path: Path) -> pa.Table:
    """The rows of a version-1 file whose run id is of the store's form (the others,
    with a warning: their runs rows are skipped too)."""
    ids = table.column("run_id").cast(pa.string())
    keep = pc.fill_null(pc.match_substring_regex(ids, f"^(?:{ID_PATTERN})$"), False)
    dropped = table.num_rows - pc.sum(keep.cast(pa.int64())).as_py()
    if dropped:
        log.warning("skipped %d row(s) of %s: their run ids are not of this store's form", dropped, path)
        table = table.filter(keep)
    return table


def _v1_runs(folder: Path) -> tuple[list[dict], list[dict]]:
    """Version 1's runs rows (each run once) as version-2 rows, and their configs."""
    rows, configs, seen = [], [], set()
    for path in _v1_files(folder):
        table = _readable(path)
        if table is None:
            continue
        for row in table.to_pylist():
            run_id = row.get("run_id")
            if run_id is None or run_id in seen:
                continue  # version 1's compaction could leave a run in two files
            if not is_store_id(run_id):
                log.warning("skipped the runs row of %r in %s: not a run id of this store (never a path)", run_id, path)
                continue
            seen.add(run_id)
            file_id = row.pop("file_id", None)
            row["batch_id"] = file_id if file_id not in (None, run_id) else None
            row["schema_version"] = SCHEMA_VERSION
            rows.append(row)
            try:
                configs.append(json.loads(row.get("config_json") or "{}"))
            except ValueError:
                configs.append({})
    return rows, configs


def migrate_store(root: str | Path) -> int:
    """Migrate the version-1 store at ``root`` in place.

    Returns
    -------
    int
        Runs migrated.

    Raises
    ------
    StoreError
        If ``root`` is not a local version-1 store.
    """
    old = Store(root)
    if old.remote:
        raise StoreError(f"{root}: only a local folder can hold a version-1 store")
    version = old.schema_version()
    if version != 1:
        raise StoreError(f"store {old.root} is not a version-1 store "
                         f"({'nothing there' if version is None else f'schema version {version}'})")
    base = Path(old.root)
    staging = base / _STAGING
    for folder in (staging, base / BACKUP):
        if folder.is_symlink() or (folder.exists() and not folder.is_dir()):
            raise StoreError(f"{folder} is {'a symbolic link' if folder.is_symlink() else 'not a folder'}; the "
                             f"migration writes there and follows no link out of the store: move it away first")
    if staging.exists():
        shutil.rmtree(staging)  # an earlier attempt that stopped half way
    new = Store(staging)
    writer = new.open_run(run_id="migration")
    try:
        for name in table_names():
            if name == "runs":
                continue
            for path in _v1_files(base / name):
                table = _readable(path)
                if table is not None:
                    writer.append(name, _with_store_ids(table.select(table_schema(name).names), path=path))
        rows, configs = _v1_runs(base / "runs")
        writer.commit(runs=runs_table(rows, configs=configs))
    except BaseException:
        writer.abort()
        shutil.rmtree(staging, ignore_errors=True)
        raise
    backup = base / BACKUP
    backup.mkdir(exist_ok=True)
    for name in table_names():
        if (base / name).exists():
            (base / name).rename(backup / name)
        if (staging / name).exists():
            (staging / name).rename(base / name)
    if (base / "store.json").exists():
        (base / "store.json").rename(backup / "store.json")
    shutil.rmtree(staging, ignore_errors=True)
    log.info("migrated %d runs of %s; version-1 files in %s", len(rows), base, backup)
    return len(rows)


__all__ = ["migrate_store", "BACKUP"]
