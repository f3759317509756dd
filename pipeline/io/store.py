"""The results store: one Delta Lake table per store table under one root.

The tables and their pinned schemas are :mod:`pipeline.io.schema`'s (and "The store's schema"
in docs/concepts.md). A table's transaction log (``<table>/_delta_log``) defines what
the table holds: a file the log does not reference (a killed writer's, a stray or broken
file) is never read, and :meth:`Store.vacuum` removes it.

Writing. A run's rows of each table are written as parquet files by pyarrow, piece by
piece (the store's own encodings, bounded memory for long runs), to new names in the
table's folder; each table's files are then committed to its log in one Delta
transaction, the ``runs`` table last. A run therefore exists once its runs row does, and
a reader that starts from ``runs`` never sees part of a run. Appends from any number of
processes (or machines, on shared or object storage) commit beside each other; a writer
that loses a commit race retries. The runs table gets a column for every key of the
resolved configuration (:func:`pipeline.io.tables.config_columns`); a key seen for the
first time is added to the table's schema. Every table's schema grows the same way: a
pinned column (:mod:`pipeline.io.schema`) the table's Delta schema lacks (a table
written before the column was added) is added at the table's next write, and readers
get it as nulls for the files written before. A column whose type in a table's Delta
schema conflicts with the pinned one is refused (:meth:`Store.check_columns`). These
are the only schema changes the store makes.

Reading goes through the log too (:meth:`Store.scan`): the files of the table's current
version, opened with pyarrow. A file that maintenance removes between listing and
reading makes the scan start again from the newer version. A file the current version
still names that cannot be read (missing, truncated, not parquet) or whose logged path
leaves its table's folder raises :class:`DamagedFileError`, one line naming the file and
the runs its log statistics give; compaction leaves such a file and compacts the rest,
and :mod:`pipeline.io.integrity` (``python -m pipeline.store check``) finds and removes
them.

``root`` is a local folder or a URI delta-rs takes (``s3://bucket/prefix``); credentials
and endpoints come from the environment or from ``storage_options`` (the names delta-rs
documents, e.g. ``AWS_ENDPOINT_URL``).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import os
import random
import re
import time
import urllib.parse
import uuid
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Iterable, Mapping

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from pipeline.io.schema import (
    DEFAULT_STORE_ROOT,
    SCHEMA_VERSION,
    StoreError,
    delta_schema,
    table_names,
    table_schema,
)

log = logging.getLogger(__name__)

#: The description every table of a store carries; its schema version is read from it.
DESCRIPTION = "energyflow results store: table {table}, schema version {version}"

_VERSION = re.compile(r"schema version (\S+)$")

#: How often a commit that lost a race is tried again (each after a short random pause).
COMMIT_ATTEMPTS = 30

#: Rows a rewritten file (compaction, deletes) gathers into one row group.
ROW_GROUP_ROWS = 1 << 17

#: How often a scan starts again when maintenance removed a file it was about to read.
SCAN_ATTEMPTS = 8

#: Files and orphaned rows younger than this are left alone by :meth:`Store.vacuum`: a
#: writer still running owns them (its data files are not committed yet, its runs row is
#: still to come).
DEFAULT_RETENTION_HOURS = 1

_RUN_ID_TIME = re.compile(r"^(?:batch-)?(\d{8}T\d{6})-")

#: The form of every id the store turns into a file name (run ids, and the batch, design
#: and sweep ids that name a shared recording, ``recordings/<id>.rrd``): one name of
#: letters, digits, ``.``, ``_`` and ``-`` that begins with a letter or a digit, so never
#: ``..``, a hidden name, a path or an absolute path. Every id this code makes has it
#: (:func:`new_run_id`, ``batch-<run id>``, ``design-<run id>``, a multirun's
#: ``<time>-<hex>``), and so do the ids users give (``sweep_id=noise-sweep``).
ID_PATTERN = r"[A-Za-z0-9][A-Za-z0-9._-]{0,127}"

_ID = re.compile(ID_PATTERN)


def is_store_id(value: object) -> bool:
    """Whether ``value`` is an id of the form :data:`ID_PATTERN` (a text, never a path)."""
    return isinstance(value, str) and _ID.fullmatch(value) is not None


def check_store_id(value: object, *, what: str = "run id") -> str:
    """``value`` if it is an id of the form :data:`ID_PATTERN`, else StoreError naming it.

    A run id is data, read back from tables other writers share, never a path: an id of
    another form is refused before it can name a file.
    """
    if not is_store_id(value):
        raise StoreError(f"{what} {value!r} is not an id of this store (1 to 128 letters, digits, '.', '_' or "
                         f"'-', beginning with a letter or digit; never a path)")
    return value


def recording_name(recording_path: object) -> str | None:
    """The file name (``<id>.rrd``) of the recording a runs row's ``recording_path``
    names, or None when it names none of the store's form (a foreign or malformed value
    then names no file of the store)."""
    if not isinstance(recording_path, str) or not recording_path.endswith(".rrd"):
        return None
    name = recording_path.replace("\\", "/").rsplit("/", 1)[-1]
    return name if is_store_id(name.removesuffix(".rrd")) else None


def new_run_id(*, now: datetime | None = None) -> str:
    """A run id unique across processes and machines: UTC time plus random bits."""
    now = now or datetime.now(timezone.utc)
    return f"{now:%Y%m%dT%H%M%S}-{uuid.uuid4().hex[:12]}"


def run_id_time(run_id: str) -> datetime | None:
    """When a run id was made (its UTC time prefix), None for an id of another form."""
    match = _RUN_ID_TIME.match(run_id)
    if match is None:
        return None
    return datetime.strptime(match.group(1), "%Y%m%dT%H%M%S").replace(tzinfo=timezone.utc)


def is_uri(root: str) -> bool:
    """Whether a store root names object storage (``s3://...``) rather than a folder."""
    scheme, sep, _ = root.partition("://")
    return bool(sep) and scheme != "file" and len(scheme) > 1


def check_root(root: str | os.PathLike) -> str:
    """Where a store can be written, or StoreError naming why not (before any work).

    A local root must be a non-empty path; it, or else its nearest existing ancestor
    (the store's folders are created below that), must be a writable directory, and any
    of the store's own folders already there must be directories too. A URI is taken as
    it is (the first commit says whether it can be written).

    Returns
    -------
    str
        The root as the store uses it.
    """
    text = os.fspath(root)
    if not text.strip():
        raise StoreError(f"store.root is empty; give the store's folder (the default is {DEFAULT_STORE_ROOT})")
    if is_uri(text):
        return text.rstrip("/")
    path = Path(text.removeprefix("file://"))
    existing = path
    while not os.path.lexists(existing) and existing.parent != existing:
        existing = existing.parent
    if not existing.is_dir():
        if existing == path:
            raise StoreError(f"store.root {path} is a file, not a directory")
        raise StoreError(f"store.root {path} is below {existing}, which is a file, not a directory")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise StoreError(f"store.root {path} cannot be written: {existing} is read-only")
    if existing == path:
        for name in (*table_names(), "recordings"):
            sub = path / name
            if os.path.lexists(sub) and not (sub.is_dir() and os.access(sub, os.W_OK | os.X_OK)):
                raise StoreError(f"store.root {path} cannot be written: {sub} is not a writable directory")
        foreign = _foreign_entries(path)
        if foreign:
            shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
            raise StoreError(f"store.root {path} holds other files ({shown}) but no results store; give an empty "
                             f"or new folder, or an existing store")
    return str(path)


#: Entries of a store's root besides its tables: the recordings, and what a migration
#: of a version-1 store leaves (its ``store.json``, the ``v1-backup`` folder).
_STORE_ENTRIES = ("recordings", "store.json", "v1-backup")


def _foreign_entries(path: Path) -> list[str]:
    """The entries of an existing folder that keep a store from being made in it: none
    when the folder is empty, or is a store already (a Delta table, or a version-1
    store, which the version check then names); else its entries that are not a
    store's own (hidden names do not count). A store's first writer creates its
    folders one by one, so a folder of only those is one being made."""
    try:
        entries = sorted(e.name for e in os.scandir(path) if not e.name.startswith("."))
    except OSError:
        return []  # what cannot be listed is reported by the write that needs it
    if not entries:
        return []
    own = {*table_names(), *_STORE_ENTRIES}
    if any(name in own and os.path.isdir(path / name / "_delta_log") for name in entries):
        return []
    if (path / "store.json").is_file() or any((path / "runs").glob("*.parquet")):
        return []
    return [name for name in entries if name not in own]


#: The stores this process has written to, by root and storage options (see
#: :func:`store_for_writing`).
_WRITERS: dict[tuple, "Store"] = {}


def store_for_writing(config: Mapping) -> "Store":
    """The store a study's ``store`` config names (``root``, ``storage_options``),
    checked as :meth:`Store.for_writing` does.

    One :class:`Store` per root and process: a worker of a multirun writes many runs to
    one store, and the store keeps the tables it has loaded (a load replays the table's
    log, 20 ms; bringing a loaded table up to date reads only the new commits). The
    root is checked at every call; the schema version until the process has seen the
    store at this code's version (a store changes version only by ``migrate``, which
    is not run beside writers).
    """
    options = {str(k): str(v) for k, v in (config.get("storage_options") or {}).items()}
    root = check_root(config["root"])
    key = (root, tuple(sorted(options.items())))
    store = _WRITERS.get(key)
    if store is None:
        store = _WRITERS[key] = Store(root, storage_options=options)
    store.check_version()
    return store


#: Versions between a table's checkpoints (``delta.checkpointInterval``, set when the
#: store creates a table; Delta's default is 100). Every commit and every reader brings
#: its table up to date by replaying the log since the last checkpoint, about 1 ms a
#: version for the runs table here: writing a run cost 140 ms 10 versions after a
#: checkpoint and 380 ms 90 after. A checkpoint costs in proportion to the table's
#: files; at every 10th version a single-run writer's mean cost over 400 runs was half
#: that at Delta's default.
CHECKPOINT_INTERVAL = 10


def commit_options() -> dict:
    """Commit settings of every transaction the store makes: delta-rs retries a commit
    that lost a race (rechecking it against the commits that won), and writes a
    checkpoint every :data:`CHECKPOINT_INTERVAL` versions (without it, opening a table
    replays its whole log; ``create_write_transaction`` makes none unless asked)."""
    deltalake = deltalake_module()
    return {"commit_properties": deltalake.CommitProperties(max_commit_retries=100),
            "post_commithook_properties": deltalake.PostCommitHookProperties(create_checkpoint=True)}


def _writer_options(schema: pa.Schema) -> dict:
    """pyarrow's parquet settings for a table of ``schema``.

    Dictionary encoding only where the schema has dictionary (categorical) columns:
    pyarrow's default tries it on every column, and on float columns, whose values are
    all distinct, that work is wasted (it was half of a batch's write time). Float
    columns use the byte-stream-split encoding, which zstd compresses about 20 %
    better.
    """
    return {
        "compression": "zstd",
        "use_dictionary": [f.name for f in schema if pa.types.is_dictionary(f.type)],
        "use_byte_stream_split": [f.name for f in schema if pa.types.is_floating(f.type)] or False,
    }


def deltalake_module():
    """The deltalake package, imported on first use (it is not needed to build a study)."""
    import deltalake

    return deltalake


class DamagedFileError(StoreError):
    """A data file that a table's log names is missing, damaged or not where the log may
    point (its message names the file and the runs it holds; ``problems`` lists them)."""

    def __init__(self, message: str, problems: list["FileProblem"]):
        super().__init__(message)
        self.problems = problems


@dataclasses.dataclass(frozen=True, kw_only=True)
class FileProblem:
    """A data file a table's log names that cannot be read as logged: what is wrong,
    and what the log says it holds (its row count and ``run_id`` bounds).

    Attributes
    ----------
    table, path : str
        The table, and the file's path in the log (relative to the table's folder).
    problem : str
        One phrase: missing, truncated, not parquet, ...
    rows : int or None
        Rows the log says the file holds.
    first_run, last_run : str or None
        The file's ``run_id`` bounds in the log (one run when equal).
    """

    table: str
    path: str
    problem: str
    rows: int | None = None
    first_run: str | None = None
    last_run: str | None = None

    @property
    def runs(self) -> str:
        """The runs the file holds, as the log's statistics tell them."""
        if self.first_run is None or self.last_run is None:
            return "runs the log does not name (no run_id statistics)"
        if self.first_run == self.last_run:
            return f"run {self.first_run}"
        return f"runs {self.first_run} to {self.last_run}"

    def describe(self) -> str:
        rows = "rows" if self.rows is None else f"{self.rows} row(s)"
        return f"{self.table}/{self.path} is {self.problem}; the log says it holds {rows} of {self.runs}"

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


class _Stats:
    """A data file's Delta statistics, gathered from its pieces as they are written:
    row count, null counts, and min/max of its text columns (a reader skips files by
    them, for example by ``run_id``)."""

    def __init__(self, schema: pa.Schema):
        self.rows = 0
        self._fields = [f for f in schema if not (pa.types.is_nested(f.type))]
        self.nulls = {f.name: 0 for f in self._fields}
        self.low: dict[str, object] = {}
        self.high: dict[str, object] = {}

    @staticmethod
    def _bounded(field: pa.Field) -> bool:
        # Text only: the columns readers select runs by (run_id, system, primitive).
        # Bounds of every float column of a long table cost a tenth of a run's write.
        typ = field.type.value_type if pa.types.is_dictionary(field.type) else field.type
        return pa.types.is_string(typ)

    def add(self, table: pa.Table) -> None:
        self.rows += table.num_rows
        for field in self._fields:
            column = table.column(field.name)
            self.nulls[field.name] += column.null_count
            if not self._bounded(field) or column.null_count == len(column):
                continue
            if pa.types.is_dictionary(field.type):
                # The dictionaries' values bound the column's (a level no row uses only
                # widens the bounds, which stay true).
                values = pa.chunked_array([chunk.dictionary for chunk in column.chunks], field.type.value_type)
            else:
                values = column
            bounds = pc.min_max(values).as_py()
            if bounds["min"] is None:
                continue
            name = field.name
            self.low[name] = bounds["min"] if name not in self.low else min(self.low[name], bounds["min"])
            self.high[name] = bounds["max"] if name not in self.high else max(self.high[name], bounds["max"])

    def to_json(self) -> str:
        return json.dumps({"numRecords": self.rows, "minValues": self.low, "maxValues": self.high,
                           "nullCount": self.nulls})


class _DataFile:
    """One parquet data file of a table, written piece by piece, not yet committed."""

    def __init__(self, *, store: "Store", table: str, schema: pa.Schema):
        self.table = table
        self.schema = schema
        self.name = f"part-{uuid.uuid4().hex}.zstd.parquet"
        self.path = f"{table}/{self.name}"
        self.stats = _Stats(schema)
        self._store = store
        if not store._exists(table):
            # A table is created when its first file is written, not before (a store's
            # first run creates the tables it writes), and not after: a file of a writer
            # killed before its commit is in a table, where vacuum finds it.
            store.create_table(table)
        self._stream = store.filesystem.open_output_stream(self.path)
        self._writer = pq.ParquetWriter(self._stream, schema, **_writer_options(schema))

    def write(self, table: pa.Table) -> None:
        table = table.cast(self.schema)
        self._writer.write_table(table)
        self.stats.add(table)

    def close(self, *, data_change: bool = True, modified_ms: int | None = None):
        """Finish the file; its Delta add action (``data_change=False`` for a file that
        only rearranges rows already in the table; ``modified_ms``: the time it stands
        for, now by default)."""
        self._writer.close()
        self._stream.close()
        size = self._store.filesystem.get_file_info(self.path).size
        when = int(time.time() * 1000) if modified_ms is None else modified_ms
        return deltalake_module().transaction.AddAction(self.name, size, {}, when, data_change, self.stats.to_json())

    def discard(self) -> None:
        try:
            self._writer.close()
        except (OSError, pa.ArrowException):  # the write that failed fails again on close
            pass
        try:
            self._stream.close()
        except (OSError, pa.ArrowException):
            pass
        self._store.remove_file(self.path)


#: This process' staging folder for recordings on their way to object storage, as
#: ``(pid, folder)`` (:func:`recording_staging_folder`).
_STAGING: tuple[int, Path] | None = None


def recording_staging_folder() -> Path:
    """This process' private folder for recordings bound for object storage: made on
    first use with :func:`tempfile.mkdtemp` (mode 0700, a name no other process has) and
    removed when the process exits. A fixed shared folder of the temporary directory
    would let other users read, replace or pre-empt a run's recording before it is
    uploaded. A forked child makes its own."""
    global _STAGING
    pid = os.getpid()
    if _STAGING is None or _STAGING[0] != pid:
        import atexit
        import tempfile

        folder = Path(tempfile.mkdtemp(prefix="energyflow-recordings-"))
        atexit.register(_remove_staging, pid=pid, folder=folder)
        _STAGING = (pid, folder)
    return _STAGING[1]


def _remove_staging(*, pid: int, folder: Path) -> None:
    # Only by the process that made it (a forked child inherits the exit handlers).
    if os.getpid() == pid:
        import shutil

        shutil.rmtree(folder, ignore_errors=True)


class Store:
    """The results store at ``root`` (tables created on first write).

    Parameters
    ----------
    root : str or path-like
        A folder, or a URI delta-rs takes (``s3://bucket/prefix``).
    storage_options : mapping of str to str, optional
        delta-rs's storage options (``AWS_ENDPOINT_URL``, ``AWS_ACCESS_KEY_ID``, ...);
        what is not given here is read from the environment.
    """

    def __init__(self, root: str | os.PathLike, *, storage_options: Mapping[str, str] | None = None):
        text = os.fspath(root)
        self.remote = is_uri(text)
        self.root = text.rstrip("/") if self.remote else str(Path(text.removeprefix("file://")))
        self.storage_options = {str(k): str(v) for k, v in (storage_options or {}).items()}
        self._version_checked = False
        # Tables loaded for writing, each with the identity of its first commit file
        # (see _current).
        self._loaded: dict[str, tuple[object, tuple[int, int] | None]] = {}

    def __repr__(self) -> str:
        return f"Store({self.root!r})"

    # ----------------------------------------------------------------- places
    @property
    def path(self) -> Path:
        """The local folder of the store (StoreError for an object-storage root)."""
        if self.remote:
            raise StoreError(f"store {self.root} is not a local folder")
        return Path(self.root)

    def table_uri(self, table: str) -> str:
        if self.remote:
            return f"{self.root}/{table}"
        return str(Path(self.root).resolve() / table)

    @functools.cached_property
    def filesystem(self):
        """A pyarrow filesystem whose paths are relative to the root (``ledger/part-...``):
        the local one, or delta-rs's object store for a URI (the same credentials)."""
        import pyarrow.fs as pafs

        if not self.remote:
            Path(self.root).mkdir(parents=True, exist_ok=True)
            return pafs.SubTreeFileSystem(str(Path(self.root).resolve()), pafs.LocalFileSystem())
        if self.root.startswith(("s3://", "s3a://")):
            # pyarrow's own S3 client, not delta-rs's object store through PyFileSystem:
            # reading through the latter aborted a process at exit now and then (the
            # C++ runtime's "terminate called without an active exception", exit status
            # 134, after the results were printed; delta-rs #2184), and it holds the GIL
            # while it waits for the network.
            bucket_and_prefix = self.root.split("://", 1)[1]
            return pafs.SubTreeFileSystem(bucket_and_prefix, _s3_filesystem(self.storage_options))
        from deltalake.fs import DeltaStorageHandler

        return pafs.PyFileSystem(DeltaStorageHandler(self.root, self.storage_options or None))

    def confine(self, path: str) -> str:
        """``path`` (relative to the root, ``/``-separated) if it names a place inside the
        store, else StoreError naming why.

        Only plain names: no ``..``, ``.``, empty or absolute part (pyarrow's
        SubTreeFileSystem does not confine them). Locally, no folder on the way from the
        root may be a symbolic link: the store never follows one (the root itself may
        be one). The last part may be a link; removing it removes the link itself.
        """
        parts = path.split("/")
        if not path or path.startswith("/") or "\\" in path or any(part in ("", ".", "..") for part in parts):
            raise StoreError(f"{path!r} is not a path inside store {self.root}")
        if not self.remote:
            here = self._resolved_root
            for part in parts[:-1]:
                here = here / part
                if here.is_symlink():
                    raise StoreError(f"{path} is reached through {here}, a symbolic link; the store never follows one")
        return path

    @functools.cached_property
    def _resolved_root(self) -> Path:
        return Path(self.root).resolve()

    def remove_file(self, path: str) -> None:
        """Delete ``path`` (relative to the root) if it is there: the file, or a symbolic
        link itself, never what it points to. A path that :meth:`confine` refuses is
        left alone, with a warning."""
        try:
            self.confine(path)
        except StoreError as exc:
            log.warning("not removed: %s", exc)
            return
        if not self.remote:
            try:
                os.unlink(self._resolved_root / path)
            except OSError:  # not there, or a folder (never removed)
                pass
            return
        try:
            self.filesystem.delete_file(path)
        except (FileNotFoundError, OSError):
            pass

    def recording_path(self, run_id: str) -> Path:
        """Where a run's recording is written: below the root for a local store, below a
        local staging folder for object storage (:meth:`publish_recording` uploads it).
        StoreError for an id that is not of the store's form (:func:`check_store_id`)."""
        check_store_id(run_id, what="recording id")
        if self.remote:
            return recording_staging_folder() / f"{run_id}.rrd"
        return Path(self.root) / self.confine(f"recordings/{run_id}.rrd")

    def recording_location(self, name: str) -> str:
        """Where the recording ``<name>.rrd`` is once published: a path, or a URI for
        object storage. StoreError for a name that is not an id of the store's form."""
        check_store_id(name, what="recording id")
        if self.remote:
            return f"{self.root}/{self.confine(f'recordings/{name}.rrd')}"
        return str(Path(self.root) / self.confine(f"recordings/{name}.rrd"))

    def publish_recording(self, local: Path) -> str:
        """The recording's place in the store (uploaded first for object storage)."""
        if not self.remote:
            return str(local)
        import pyarrow.fs as pafs

        target = f"recordings/{local.name}"
        # copy_files, not a Python write loop: delta-rs's output stream takes bytes, and
        # pyarrow's NativeFile.write hands it a Buffer.
        pafs.copy_files(str(local), target, source_filesystem=pafs.LocalFileSystem(),
                        destination_filesystem=self.filesystem)
        local.unlink(missing_ok=True)
        return f"{self.root}/{target}"

    # ----------------------------------------------------------------- tables
    def delta_table(self, table: str):
        """The table's current version (a ``deltalake.DeltaTable``), None before its first write."""
        deltalake = deltalake_module()
        try:
            return deltalake.DeltaTable(self.table_uri(table), storage_options=self.storage_options or None)
        except deltalake.exceptions.TableNotFoundError:
            return None

    def _first_commit(self, table: str) -> tuple[int, int] | None:
        """Inode and modification time of a local table's first commit file (None when
        it is not there): a table deleted and created again has another one."""
        try:
            info = (Path(self.root) / table / "_delta_log" / f"{0:020d}.json").stat()
        except OSError:
            return None
        return info.st_ino, info.st_mtime_ns

    def _current(self, table: str):
        """The table's current version for a commit, like :meth:`delta_table`, but kept
        from one call to the next and brought up to date (only the commits since are
        read). Object storage: loaded afresh every time. Do not hold the result across
        calls: the next call updates it in place."""
        if self.remote:
            return self.delta_table(table)
        kept, identity = self._loaded.get(table, (None, None))
        if kept is not None and identity is not None and identity == self._first_commit(table):
            try:
                kept.update_incremental()
                return kept
            except Exception:  # the table changed under us in a way an update cannot follow
                pass
        self._loaded.pop(table, None)
        identity = self._first_commit(table)
        dt = self.delta_table(table)
        if dt is not None and identity is not None:
            self._loaded[table] = (dt, identity)
        return dt

    def _exists(self, table: str) -> bool:
        """Whether ``table`` has been created (its first commit is there)."""
        if self.remote:
            return deltalake_module().DeltaTable.is_deltatable(self.table_uri(table), self.storage_options or None)
        return (Path(self.root) / table / "_delta_log" / f"{0:020d}.json").is_file()

    @classmethod
    def for_writing(cls, root: str | os.PathLike, *, storage_options: Mapping[str, str] | None = None) -> "Store":
        """The store at ``root`` as a writer checks it before any work: the root can be
        written (:func:`check_root`; an empty ``root`` is refused, not taken for the
        working directory) and the store is of this code's schema version.

        Raises
        ------
        StoreError
            One line naming what is wrong.
        """
        store = cls(check_root(root), storage_options=storage_options)
        store.check_version()
        return store

    def _version_one_layout(self) -> bool:
        """Whether the root holds a version-1 store: a ``store.json`` (whatever it says),
        or, in a ``runs/`` folder without a Delta log, one of version 1's runs files (a
        parquet file with a ``run_id`` column). Other files there are stray
        (:meth:`stray_files`), not a version-1 store; beside a Delta runs table every
        such file is stray (the log does not name it, so it is never read, and vacuum
        removes it)."""
        if self.remote:
            return False
        root = Path(self.root)
        if (root / "store.json").is_file():
            return True
        runs = root / "runs"
        if (runs / "_delta_log").is_dir():
            return False
        return any(_is_version_one_runs_file(path) for path in _version_one_candidates(runs))

    def stray_text(self) -> str:
        """The stray files of :meth:`stray_files` in words ('' when there are none)."""
        stray = self.stray_files()
        if not stray:
            return ""
        one = len(stray) == 1
        return (f"{', '.join(stray)} {'is a stray file' if one else 'are stray files'}, not a version-1 store's "
                f"runs {'file' if one else 'files'} and in no table's log: never read, and vacuum removes "
                f"{'it' if one else 'them'}")

    def stray_files(self) -> list[str]:
        """Files in a local root's ``runs/`` folder that has no Delta log which are not
        version 1's runs files (garbage, another tool's files): paths relative to the
        root, at most ten. Empty for a store with a runs table."""
        if self.remote or (Path(self.root) / "runs" / "_delta_log").is_dir():
            return []
        runs = Path(self.root) / "runs"
        if not runs.is_dir():
            return []
        stray = [f"runs/{path.name}" for path in sorted(runs.iterdir())
                 if not path.name.startswith((".", "_")) and not _is_version_one_runs_file(path)]
        return stray[:10]

    def schema_version(self) -> int | None:
        """The schema version the store was written at; None for a store not written yet.

        Raises
        ------
        StoreError
            For a version-1 store (a folder of parquet files), naming the command that
            migrates it, or a runs table that is not this project's.
        """
        if self._version_one_layout():
            return 1
        try:
            runs = self._current("runs")
        except OSError as exc:
            # An object store that cannot be reached or refuses the credentials.
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise StoreError(f"store {self.root} cannot be read: {first}") from None
        if runs is None:
            return None
        match = _VERSION.search(runs.metadata().description or "")
        if match is None:
            raise StoreError(f"{self.table_uri('runs')} is a Delta table, but not a results store's runs table")
        # "2.5", "2x" and "-2" are not version 2 (int() of a prefix would take them for it).
        if not match.group(1).isdigit():
            raise StoreError(f"{self.table_uri('runs')} names schema version {match.group(1)!r}, which is not "
                             f"a version number")
        return int(match.group(1))

    def check_version(self) -> None:
        """Raise :class:`StoreError` unless the store is new or at this code's schema version
        (once this object has seen it at this version, it does not look again)."""
        if self._version_checked:
            return
        found = self.schema_version()
        if found == 1 and self._version_one_layout():
            raise StoreError(f"store {self.root} is a version-1 store (a folder of parquet files); "
                             f"migrate it with: python -m pipeline.store migrate {self.root}")
        if found is not None and found != SCHEMA_VERSION:
            raise StoreError(f"store {self.root} has schema version {found}; this code reads and writes "
                             f"version {SCHEMA_VERSION}")
        if found is None and self.stray_files():
            log.warning("store %s: %s", self.root, self.stray_text())
        if found == SCHEMA_VERSION:
            # The tables' Delta schemas against the pinned ones: a table that lacks pinned
            # columns is grown at its next write; a conflicting column type is refused.
            for name in self.existing_tables():
                self.check_columns(name, self._current(name))
        self._version_checked = found == SCHEMA_VERSION

    def ensure(self) -> None:
        """Create every table that is not there yet (each with its pinned schema). A
        writer does not need it: each table is created when first written
        (:meth:`commit`)."""
        self.check_version()
        for name in table_names():
            if not self._exists(name):
                self.create_table(name)

    def create_table(self, name: str) -> None:
        """Create table ``name`` with its pinned schema, its description (the schema
        version) and its checkpoint interval; one another process created at the same
        moment is taken as it is."""
        deltalake = deltalake_module()
        description = DESCRIPTION.format(table=name, version=SCHEMA_VERSION)
        try:
            deltalake.DeltaTable.create(self.table_uri(name), schema=delta_schema(name), mode="ignore",
                                        description=description,
                                        configuration={"delta.checkpointInterval": str(CHECKPOINT_INTERVAL)},
                                        storage_options=self.storage_options or None)
        except deltalake.exceptions.DeltaError:
            # Another process created it at the same moment: take theirs.
            if self.delta_table(name) is None:
                raise

    def _created(self, table: str):
        """The table's current version (:meth:`_current`), the table created first when
        it has not been written yet."""
        dt = self._current(table)
        if dt is None:
            self.create_table(table)
            dt = self._current(table)
        return dt

    def _grow(self, table: str, dt, *, add_columns: Iterable[pa.Field] = ()) -> bool:
        """Add to a table's Delta schema the pinned columns it lacks (a table written
        before a column was added to :mod:`pipeline.io.schema`) and ``add_columns``
        (the runs table's new config columns), in one schema change; StoreError for a
        pinned column whose type there conflicts (:meth:`check_columns`). Whether the
        schema changed (``dt`` is then out of date)."""
        self.check_columns(table, dt)
        stored = pa.schema(dt.schema().to_arrow())
        missing: dict[str, pa.Field] = {}
        pinned = delta_schema(table) if table in table_names() else pa.schema([])
        for field in (*pinned, *add_columns):
            if field.name not in stored.names and field.name not in missing:
                missing[field.name] = field
        if not missing:
            return False
        deltalake = deltalake_module()
        try:
            dt.alter.add_columns([deltalake.schema.Field.from_arrow(f) for f in missing.values()])
        except deltalake.exceptions.DeltaError as exc:
            # Another writer added the same columns a moment ago: the caller reloads.
            if "already exists" not in str(exc).lower():
                raise
        # Debug, not info: the runs table gains a column for every configuration key the
        # first time the store sees it (some 30 at a new store's first run), routinely.
        log.debug("table %s of %s gained column(s) %s", table, self.root, ", ".join(missing))
        return True

    def check_columns(self, table: str, dt=None) -> None:
        """Raise StoreError (one line: table, column, both types) when a column of the
        table's Delta schema has another type than this code's pinned schema gives it.
        Pinned columns the table lacks are no conflict: the next write adds them, and
        readers get them as nulls for the files written before."""
        if table not in table_names():
            return
        dt = dt if dt is not None else self.delta_table(table)
        if dt is None:
            return
        stored = {f.name: f.type for f in pa.schema(dt.schema().to_arrow())}
        for field in delta_schema(table):
            if field.name in stored and not _same_type(stored[field.name], field.type):
                raise StoreError(f"store {self.root}: table {table} column {field.name} is {stored[field.name]} in "
                                 f"the store but {field.type} in this code's schema (version {SCHEMA_VERSION}); "
                                 f"the table cannot be read or written by this code")

    def commit(self, table: str, actions: list, *, add_columns: Iterable[pa.Field] = (), loaded=None) -> None:
        """Commit data files already written to ``table`` (Delta add actions) in one
        transaction, after adding to its schema the pinned columns it lacks and
        ``add_columns`` (:meth:`_grow`); a commit that loses a race with another writer
        or with maintenance is tried again. ``loaded``: the table as the caller has just
        loaded it (saves loading it again)."""
        deltalake = deltalake_module()
        add_columns = list(add_columns)
        for attempt in range(COMMIT_ATTEMPTS):
            try:
                # A table is created when first written (its first data file): a store's
                # first run creates the tables it writes, not every table (some 10 ms each).
                dt = loaded if attempt == 0 and loaded is not None else self._created(table)
                if dt is None:  # another process is creating it this moment
                    time.sleep(0.05)
                    continue
                if self._grow(table, dt, add_columns=add_columns):
                    dt = self._current(table)
                dt.create_write_transaction(actions, mode="append", schema=dt.schema(), **commit_options())
                return
            except deltalake.exceptions.CommitFailedError:
                if attempt == COMMIT_ATTEMPTS - 1:
                    raise
            except deltalake.exceptions.DeltaError as exc:
                # Two writers adding the same new column: the loser finds it there next time.
                if "already exists" not in str(exc).lower() or attempt == COMMIT_ATTEMPTS - 1:
                    raise
            time.sleep(random.uniform(0.005, 0.05) * min(attempt + 1, 8))

    def write_run(self, *, run_id: str, tables: Mapping[str, object]) -> None:
        """Write one run's tables, ``runs`` last (see :class:`RunWriter`).

        Parameters
        ----------
        run_id : str
        tables : dict of str to pyarrow.Table or iterable of pyarrow.Table
            ``runs`` (required) and any other table of
            :func:`~pipeline.io.schema.table_names`; each is cast to its pinned schema.
            An iterable is written piece by piece.
        """
        writer = self.open_run(run_id=run_id)
        try:
            for name in table_names():
                if name == "runs" or name not in tables:
                    continue
                data = tables[name]
                for piece in ([data] if isinstance(data, pa.Table) else data):
                    writer.append(name, piece)
            writer.commit(runs=tables["runs"])
        except BaseException:
            writer.abort()
            raise

    def open_run(self, *, run_id: str) -> "RunWriter":
        """A writer for one run (or batch) whose tables arrive piece by piece
        (StoreError for an id not of the store's form, :func:`check_store_id`)."""
        check_store_id(run_id)
        self.check_version()
        if not self._exists("runs"):
            # The runs table first: a store any writer has started on is a results store
            # (its maintenance commands take it), whatever happens to that writer.
            self.create_table("runs")
        return RunWriter(store=self, run_id=run_id)

    # ----------------------------------------------------------------- reading
    def read_schema(self, table: str, dt=None) -> pa.Schema:
        """The schema a scan of ``table`` returns: the pinned schema (categorical columns
        as dictionaries; a pinned column the table has not gained yet reads as nulls),
        then the columns the table gained (the runs table's config columns), typed as
        the table stores them. StoreError for a pinned column of a conflicting type."""
        pinned = table_schema(table)
        dt = dt if dt is not None else self.delta_table(table)
        if dt is None:
            return pinned
        self.check_columns(table, dt)
        stored = pa.schema(dt.schema().to_arrow())
        extra = [f for f in stored if f.name not in pinned.names]
        return pa.schema([*pinned, *extra])

    def scan(self, table: str, *, columns: list[str] | None = None, filter=None,
             run_ids: Iterable[str] | None = None) -> pa.Table:
        """The rows of ``table`` at its current version.

        Parameters
        ----------
        table : str
        columns : list of str, optional
            Columns to read (all by default); KeyError names unknown ones.
        filter : pyarrow.dataset.Expression, optional
            Evaluated while scanning.
        run_ids : iterable of str, optional
            Only files whose ``run_id`` statistics can hold one of these are opened
            (the filter must still select the rows).

        Returns
        -------
        pyarrow.Table
            Of :meth:`read_schema` (or ``columns``); empty for a table not written yet.
        """
        wanted = sorted(set(run_ids)) if run_ids is not None else None
        for attempt in range(SCAN_ATTEMPTS):
            dt = self.delta_table(table)
            schema = self.read_schema(table, dt)
            if columns is not None:
                unknown = [c for c in columns if c not in schema.names]
                if unknown:
                    raise KeyError(f"table {table!r} has no column(s) {unknown}; known: {', '.join(schema.names)}")
            if dt is None:
                empty = schema.empty_table()
                return empty.select(columns) if columns is not None else empty
            paths = _file_paths(dt, wanted)
            files = [f"{table}/{name}" for name in paths]
            try:
                self._refuse_escapes(table, paths)
                return _read_files(self.filesystem, files, schema=schema, columns=columns, filter=filter)
            except (FileNotFoundError, OSError, pa.ArrowInvalid):
                # Compaction and vacuum replaced a file after it was listed: the newer
                # version lists the files that hold those rows now. A file the current
                # version still names that cannot be read is damaged: named, not retried.
                damaged = self.damaged_files(table, paths)
                if damaged:
                    raise _damaged_error(self, damaged) from None
                if attempt == SCAN_ATTEMPTS - 1:
                    raise
                time.sleep(0.01 * (attempt + 1))
        raise AssertionError("unreachable")

    # ----------------------------------------------------------------- integrity
    def logged_files(self, table: str, dt=None) -> list[dict]:
        """The data files a table's current version names, as its log gives them: per
        file ``path`` (relative to the table's folder), ``size`` [bytes], ``rows``, and
        the ``run_id`` bounds ``first_run`` and ``last_run`` (None where not logged)."""
        dt = dt if dt is not None else self.delta_table(table)
        if dt is None:
            return []
        actions = pa.table(dt.get_add_actions(flatten=True))

        def column(name: str) -> list:
            return actions.column(name).to_pylist() if name in actions.column_names else [None] * actions.num_rows

        return [{"path": path, "size": size, "rows": rows, "first_run": low, "last_run": high}
                for path, size, rows, low, high in zip(column("path"), column("size_bytes"), column("num_records"),
                                                       column("min.run_id"), column("max.run_id"))]

    def _escape(self, table: str, path: str, *, links: bool = True) -> str | None:
        """Why a path the log names is not a file of the table's folder (None if it is):
        an absolute path, a URI, ``..``, or (``links``, a local store) a symbolic link on
        the way. The store reads, rewrites and checks only files inside its tables'
        folders."""
        parts = path.replace("\\", "/").split("/")
        if not path or path.startswith("/") or "://" in path or re.match(r"^[A-Za-z]:", path) \
                or any(p in ("", ".", "..") for p in parts):
            return "a path outside the table's folder"
        if self.remote or not links:
            return None
        place = Path(self.root) / table
        if place.is_symlink():
            return "in a table folder that is a symbolic link"
        for part in parts:
            place = place / part
            if place.is_symlink():
                return "a symbolic link, not a data file of the store"
        return None

    def _refuse_escapes(self, table: str, paths: Iterable[str]) -> None:
        """DamagedFileError when the log names a path outside the table's folder (an
        absolute one, a URI, ``..``: never opened). Text only, no file system call:
        every scan makes it."""
        bad = [path for path in paths if self._escape(table, path, links=False) is not None]
        if bad:
            listed = {f["path"]: f for f in self.logged_files(table)}
            raise _damaged_error(self, [_problem(table, listed.get(path, {"path": path}),
                                                 "a path outside the table's folder") for path in bad])

    def probe_file(self, table: str, entry: Mapping, *, full: bool = True) -> "FileProblem | None":
        """What is wrong with one data file the log names (an entry of
        :meth:`logged_files`), None when it is sound: inside the table's folder, there,
        of the logged size, a parquet file of the logged row count, and (``full``) every
        row group readable."""
        import pyarrow.fs as pafs

        path = entry["path"]
        why = self._escape(table, path)
        if why is not None:
            return _problem(table, entry, why)
        where = f"{table}/{path}"
        try:
            info = self.filesystem.get_file_info(where)
        except OSError as exc:
            return _problem(table, entry, f"not readable: {_first_line(exc)}")
        if info.type == pafs.FileType.NotFound:
            return _problem(table, entry, "missing")
        if info.type != pafs.FileType.File:
            return _problem(table, entry, "not a file")
        size = entry.get("size")
        if size is not None and info.size != size:
            what = "truncated" if info.size < size else "longer than logged"
            return _problem(table, entry, f"{what}: {info.size} bytes where the log says {size}")
        try:
            with self.filesystem.open_input_file(where) as stream:
                parquet = pq.ParquetFile(stream)
                rows = entry.get("rows")
                if rows is not None and parquet.metadata.num_rows != rows:
                    return _problem(table, entry, f"of another row count: {parquet.metadata.num_rows} rows where "
                                                  f"the log says {rows}")
                if full:
                    for group in range(parquet.num_row_groups):
                        parquet.read_row_group(group)
        except (OSError, pa.ArrowException) as exc:
            return _problem(table, entry, f"not a readable parquet file: {_first_line(exc)}")
        return None

    def damaged_files(self, table: str, paths: Iterable[str] | None = None) -> list["FileProblem"]:
        """The files of ``paths`` (all by default) that the table's current version names
        and that cannot be read (:meth:`probe_file`); a file a newer version no longer
        names (replaced by compaction meanwhile) is not damaged."""
        entries = self.logged_files(table)
        if paths is not None:
            wanted = set(paths)
            entries = [e for e in entries if e["path"] in wanted]
        problems = [p for p in (self.probe_file(table, e, full=False) for e in entries) if p is not None]
        if not problems:
            # Sound footers: a damaged page inside a file shows only when it is read.
            problems = [p for p in (self.probe_file(table, e) for e in entries) if p is not None]
        return problems

    def count_runs(self, *, sweep_id: str | None = None) -> dict[str, int]:
        """Runs per status, of one sweep or of the whole store."""
        import pyarrow.dataset as ds

        filter = ds.field("sweep_id") == sweep_id if sweep_id is not None else None
        statuses = self.scan("runs", columns=["status"], filter=filter).column("status").to_pylist()
        out: dict[str, int] = {}
        for status in statuses:
            out[status] = out.get(status, 0) + 1
        return out

    # ----------------------------------------------------------------- maintenance
    def existing_tables(self) -> list[str]:
        """The store's tables that have been written (known tables first, then others)."""
        names = [t for t in table_names() if self._exists(t)]
        if not self.remote and Path(self.root).is_dir():
            # A folder whose log has no first commit is a table whose creation was killed:
            # not a table (yet).
            # A symbolic link to a table elsewhere is not one of the store's.
            names += sorted(p.name for p in Path(self.root).iterdir()
                            if p.name not in names and not p.is_symlink()
                            and (p / "_delta_log" / f"{0:020d}.json").is_file())
        return names

    def compact(self, *, target_bytes: int = 64 << 20, damaged: list | None = None) -> dict[str, int]:
        """Merge every table's small files into files of up to ``target_bytes``, beside
        writers and readers: the merged files replace the small ones in one commit per
        table, which readers see whole, and a compaction that conflicts with a delete
        (both replacing one file) is done again from the newer version.

        The merged files are written as every other file of the store (pyarrow, the
        store's encodings), not by delta-rs's optimize, whose files hold text as string
        views, which pyarrow's scans cannot filter against.

        A damaged file (missing, truncated, not parquet: :meth:`probe_file`) is left as
        it is and the rest compacted; each is logged as a warning (one line naming the
        file and the runs it holds) and appended to ``damaged`` (:class:`FileProblem`)
        when a list is given. ``python -m pipeline.store check --repair`` removes them.

        Returns
        -------
        dict of str to int
            Files merged per table (they stay on disk until :meth:`vacuum`).
        """
        from concurrent.futures import ThreadPoolExecutor

        self.check_version()
        names = self.existing_tables()
        # The tables are independent, and their reads, writes and commits run outside the
        # GIL (pyarrow, delta-rs): one thread per core compacts them side by side (a
        # multirun's five tables, 1.7 s one after the other here).
        with ThreadPoolExecutor(max_workers=max(1, min(len(names), os.cpu_count() or 1)),
                                thread_name_prefix="compact") as pool:
            skipped: dict[str, list[FileProblem]] = {name: [] for name in names}
            merged = pool.map(lambda name: self._rewrite(name, plan=lambda dt: _compaction_plan(dt, target_bytes),
                                                         data_change=False, skipped=skipped[name]), names)
            out = dict(zip(names, merged))
        for name in names:
            for problem in skipped[name]:
                log.warning("compact skipped %s; see python -m pipeline.store check %s --repair", problem.describe(),
                            self.root)
            if damaged is not None:
                damaged.extend(skipped[name])
        return out

    def _rewrite(self, table: str, *, plan, data_change: bool, keep=None, skipped: list | None = None) -> int:
        """Replace groups of a table's files in one transaction.

        ``plan(dt)`` gives the groups of file paths to replace (each group becomes one
        new file); ``keep(table) -> mask``, if given, selects the rows that stay. Tried
        again from the newer version when the commit conflicts. A file of the plan that
        the table still names but that cannot be read (:meth:`damaged_files`) raises
        DamagedFileError, or, with a ``skipped`` list, is appended to it (a
        :class:`FileProblem`) and left out of the plan.

        Returns
        -------
        int
            Files replaced (or, with ``keep``, rows removed).
        """
        deltalake = deltalake_module()
        for attempt in range(COMMIT_ATTEMPTS):
            dt = self.delta_table(table)
            if dt is not None and self._grow(table, dt):
                dt = self.delta_table(table)  # a rewrite is a write: the table gains its missing pinned columns
            try:
                groups = plan(dt) if dt is not None else []
            except (FileNotFoundError, OSError, pa.ArrowInvalid):
                # A plan that reads files (a delete's) met one it cannot read: damaged, or
                # replaced meanwhile (plan again).
                damaged = self.damaged_files(table)
                if damaged:
                    raise _damaged_error(self, damaged) from None
                if attempt == COMMIT_ATTEMPTS - 1:
                    raise
                continue
            if skipped is not None:
                # A path the log names outside the table's folder (or through a symbolic
                # link) is never opened.
                entries = {e["path"]: e for e in self.logged_files(table, dt)}
                skip = {p.path for p in skipped}
                for path in [path for group in groups for path in group if path not in skip]:
                    why = self._escape(table, path)
                    if why is not None:
                        skipped.append(_problem(table, entries.get(path, {"path": path}), why))
                skip = {p.path for p in skipped}
                groups = [[path for path in group if path not in skip] for group in groups]
                groups = [group for group in groups if len(group) >= (1 if keep is not None else 2)]
            if not groups:
                return 0
            self._refuse_escapes(table, [path for group in groups for path in group])
            schema = self.read_schema(table, dt)
            listed = pa.table(dt.get_add_actions(flatten=True))
            made = dict(zip(listed.column("path").to_pylist(), listed.column("modification_time").to_pylist()))
            written: list[_DataFile] = []
            actions, replaced, removed_rows = [], 0, 0
            now_ms = int(time.time() * 1000)
            try:
                for group in groups:
                    target = None
                    # One scan of the group's files, in their order: opening a scan
                    # costs more than reading a small file (a multirun's 155 files took
                    # 1.1 s one scan each).
                    rows = _read_files(self.filesystem, [f"{table}/{path}" for path in group], schema=schema)
                    if keep is not None:
                        mask = keep(rows)
                        removed_rows += rows.num_rows - pc.sum(mask.cast(pa.int64())).as_py()
                        rows = rows.filter(mask)
                    # Small files become row groups of ROW_GROUP_ROWS together, not one
                    # each (a reader pays per row group: 300 one-row groups read 70 x slower).
                    for start in range(0, rows.num_rows, ROW_GROUP_ROWS):
                        if target is None:
                            target = _DataFile(store=self, table=table, schema=schema)
                            written.append(target)
                        target.write(rows.slice(start, ROW_GROUP_ROWS))
                    for path in group:
                        actions.append(deltalake.transaction.RemoveAction(path, data_change, now_ms))
                        replaced += 1
                    if target is not None:
                        # A merged file is as old as its youngest source: how old rows
                        # are is how vacuum tells a killed run's from a committing one's.
                        youngest = max((_epoch_ms(made[p]) for p in group if made.get(p) is not None), default=None)
                        actions.append(target.close(data_change=data_change,
                                                    modified_ms=None if youngest is None else int(youngest)))
                dt.create_write_transaction(actions, mode="append", schema=dt.schema(), **commit_options())
                return removed_rows if keep is not None else replaced
            except deltalake.exceptions.CommitFailedError:
                for data in written:
                    data.discard()
                if attempt == COMMIT_ATTEMPTS - 1:
                    raise
            except (FileNotFoundError, OSError, pa.ArrowInvalid):
                # A file of the plan was replaced and vacuumed meanwhile: plan again. One
                # the table still names is damaged: named, or skipped.
                for data in written:
                    data.discard()
                damaged = self.damaged_files(table, [path for group in groups for path in group])
                if damaged and skipped is None:
                    raise _damaged_error(self, damaged) from None
                if damaged:
                    skipped.extend(damaged)
                    continue
                if attempt == COMMIT_ATTEMPTS - 1:
                    raise
            except BaseException:
                for data in written:
                    data.discard()
                raise
            time.sleep(random.uniform(0.01, 0.1) * min(attempt + 1, 8))
        return 0

    def orphan_run_ids(self, table: str, *, older_than: datetime | None = None) -> list[str]:
        """Run ids with rows in ``table`` but no runs row (a killed or deleted run's).

        With ``older_than``, only ids whose rows were all committed before it: a file's
        Delta modification time is when it was finished, just before its commit, so the
        rows of a run (or a long batch) that is committing its tables now are younger
        however long ago its points were computed.
        """
        known = set(self.scan("runs", columns=["run_id"]).column("run_id").to_pylist())
        dt = self.delta_table(table)
        if dt is None:
            return []
        schema = self.read_schema(table, dt)
        actions = pa.table(dt.get_add_actions(flatten=True))
        cutoff_ms = None if older_than is None else older_than.timestamp() * 1000.0
        times = [None if t is None else _epoch_ms(t) for t in actions.column("modification_time").to_pylist()]
        old, young = set(), set()
        self._refuse_escapes(table, actions.column("path").to_pylist())
        for path, modified in zip(actions.column("path").to_pylist(), times):
            try:
                rows = _read_files(self.filesystem, [f"{table}/{path}"], schema=schema, columns=["run_id"])
            except (FileNotFoundError, OSError, pa.ArrowInvalid):
                damaged = self.damaged_files(table, [path])
                if damaged:  # one line naming it, not a traceback (check --repair removes it)
                    raise _damaged_error(self, damaged) from None
                raise
            ids = pc.unique(rows.column("run_id").cast(pa.string())).to_pylist()
            is_old = cutoff_ms is None or (modified is not None and modified < cutoff_ms)
            (old if is_old else young).update(i for i in ids if i is not None)
        return sorted(old - young - known)

    def delete_rows(self, table: str, run_ids: Iterable[str]) -> int:
        """Delete the rows of ``run_ids`` from ``table`` in one transaction (the files
        that hold them are rewritten without them); rows deleted."""
        ids = sorted(set(run_ids))
        if not ids:
            return 0
        id_set = pa.array(ids, pa.string())

        def plan(dt) -> list[list[str]]:
            groups = []
            for path in _file_paths(dt, ids):
                column = _read_files(self.filesystem, [f"{table}/{path}"], schema=self.read_schema(table, dt),
                                     columns=["run_id"]).column("run_id")
                if pc.any(pc.is_in(column.cast(pa.string()), value_set=id_set)).as_py():
                    groups.append([path])
            return groups

        def keep(piece: pa.Table) -> pa.ChunkedArray:
            return pc.invert(pc.is_in(piece.column("run_id").cast(pa.string()), value_set=id_set))

        return self._rewrite(table, plan=plan, data_change=True, keep=keep)

    def delete_runs(self, run_ids: Iterable[str]) -> int:
        """Delete runs: their runs rows first, in one transaction (the runs are gone for
        every reader from then on), then their rows in the other tables and their
        recordings. Their files leave the disk at the next :meth:`vacuum`.

        A recording is removed only when no runs row left names it: a multirun's or a
        batch's one recording (``recordings/<sweep or batch id>.rrd``, which every run of
        it names) stays until its last run is deleted. A run id that is not of the
        store's form (a foreign writer's row) has its rows deleted like any other, but
        names no file: no recording is looked for (a warning says so).

        Returns
        -------
        int
            Runs deleted.
        """
        import pyarrow.dataset as ds

        self.check_version()
        ids = sorted(set(run_ids))
        if not ids:
            return 0
        named = self.scan("runs", columns=["run_id", "recording_path"], filter=ds.field("run_id").isin(ids),
                          run_ids=ids).to_pylist()
        gone = self.delete_rows("runs", ids)
        for name in self.existing_tables():
            if name != "runs":
                self.delete_rows(name, ids)
        malformed = [run_id for run_id in ids if not is_store_id(run_id)]
        if malformed:
            log.warning("run id(s) %s are not ids of this store: their rows are deleted, no file is derived from "
                        "them", ", ".join(repr(i) for i in malformed))
        recordings = {f"{run_id}.rrd" for run_id in ids if is_store_id(run_id)}
        recordings.update(n for n in (recording_name(row["recording_path"]) for row in named) if n is not None)
        for name in sorted(recordings - self._named_recordings()):
            self.remove_file(f"recordings/{name}")
        return gone

    def _named_recordings(self) -> set[str]:
        """The recording file names (``<id>.rrd``) the runs rows name: every row's
        ``recording_path`` (a run's own, or the sweep's or batch's it belongs to), and
        ``<run_id>.rrd`` of every run (its own recording, however its path was recorded)."""
        rows = self.scan("runs", columns=["run_id", "recording_path"])
        names = {f"{run_id}.rrd" for run_id in rows.column("run_id").to_pylist() if is_store_id(run_id)}
        names.update(n for n in map(recording_name, rows.column("recording_path").to_pylist()) if n is not None)
        return names

    def vacuum(self, *, retention_hours: int = DEFAULT_RETENTION_HOURS, dry_run: bool = False) -> dict[str, list[str]]:
        """Remove what no transaction needs: rows of runs that have no runs row (killed
        or deleted runs), then every file no version of a table within the retention
        window references (files replaced by compaction or deletes, a killed writer's
        uncommitted files, stray and broken files), and recordings no runs row names.
        Only what is older than ``retention_hours`` goes: a running writer's files and
        rows are younger. ``retention_hours=0`` is for a store no one is writing to.

        Nothing outside the store goes: a symbolic link inside a table folder or
        ``recordings/`` is never followed (a linked file that no table references is
        unlinked, the link alone; what a linked folder holds is left alone, with a
        warning), and a path is never made from a run id of another form.

        Returns
        -------
        dict of str to list of str
            Per table the files removed (or, with ``dry_run``, that would be), and under
            ``"orphan runs"`` the run ids whose rows were deleted.
        """
        self.check_version()
        if retention_hours < 0:
            raise ValueError(f"retention_hours must be >= 0, got {retention_hours}")
        cutoff = datetime.now(timezone.utc) - timedelta(hours=retention_hours)
        out: dict[str, list[str]] = {"orphan runs": []}
        tables = self.existing_tables()
        if "runs" in tables:
            orphans: set[str] = set()
            for name in tables:
                if name == "runs":
                    continue
                ids = self.orphan_run_ids(name, older_than=cutoff)
                orphans.update(ids)
                if ids and not dry_run:
                    self.delete_rows(name, ids)
            out["orphan runs"] = sorted(orphans)
        for name in tables:
            dt = self.delta_table(name)
            if dt is None:
                continue
            out[name] = self._remove_unreferenced(name, dt, retention_hours=retention_hours, cutoff=cutoff,
                                                  dry_run=dry_run)
        out["recordings"] = self._vacuum_recordings(cutoff=cutoff, dry_run=dry_run)
        return out

    def _unreferenced(self, table: str, dt, *, retention_hours: int, cutoff: datetime) -> tuple[list[str], list[str]]:
        """The files of ``table`` that no version within the retention references and
        that are older than ``cutoff`` (paths relative to the table's folder), and the
        places left alone (symbolic links to folders, paths out of the store).

        Object storage: delta-rs's full vacuum lists them. A local folder is listed here,
        without following a symbolic link (delta-rs's listing follows links to folders:
        it would offer what they hold, and fails on a loop); what the log still needs is
        the current version's files and the files removed within the retention (delta-rs's
        lite vacuum, which lists no folder, names those removed before the retention).
        Hidden names (``_delta_log``, ``.`` or ``_`` at the start) are never candidates.
        """
        vacuum = functools.partial(dt.vacuum, dry_run=True, enforce_retention_duration=False)
        if self.remote:
            candidates = vacuum(retention_hours=retention_hours, full=True)
            found, kept = [], []
            for listed in candidates:
                relative = listed.split(f"/{table}/", 1)[-1] if "://" in listed or listed.startswith("/") else listed
                try:
                    self.confine(f"{table}/{relative}")
                    found.append(relative)
                except StoreError:
                    kept.append(relative)
            return found, kept
        tombstones = {urllib.parse.unquote(p) for p in vacuum(retention_hours=0, full=False)}
        expired = tombstones if retention_hours == 0 else {
            urllib.parse.unquote(p) for p in vacuum(retention_hours=retention_hours, full=False)}
        needed = {urllib.parse.unquote(p) for p in _file_paths(dt, None)} | (tombstones - expired)
        folder = self._resolved_root / table
        if folder.is_symlink():
            return [], ["its folder (a symbolic link)"]
        if not folder.is_dir():
            return [], []
        found, kept = [], []
        for here, dirs, files in os.walk(folder, followlinks=False):
            base = Path(here).relative_to(folder).as_posix()
            prefix = "" if base == "." else f"{base}/"
            for name in list(dirs):
                if name.startswith((".", "_")) or os.path.islink(os.path.join(here, name)):
                    dirs.remove(name)  # never entered (a link to a folder: left alone, said)
                    if not name.startswith((".", "_")):
                        kept.append(f"{prefix}{name}")
            for name in files:
                relative = f"{prefix}{name}"
                if name.startswith((".", "_")) or relative in needed:
                    continue
                try:
                    modified = os.lstat(os.path.join(here, name)).st_mtime
                except OSError:  # removed meanwhile
                    continue
                if modified < cutoff.timestamp():
                    found.append(relative)
        return sorted(found), kept

    def _remove_unreferenced(self, table: str, dt, *, retention_hours: int, cutoff: datetime,
                             dry_run: bool) -> list[str]:
        """Remove the files of ``table`` that :meth:`_unreferenced` finds; those removed
        (or, with ``dry_run``, that would be), relative to the table's folder. What is
        left alone is said in one warning per table."""
        import pyarrow.fs as pafs

        candidates, kept = self._unreferenced(table, dt, retention_hours=retention_hours, cutoff=cutoff)
        removed = []
        for relative in candidates:
            path = f"{table}/{relative}"
            if self.remote:
                # delta-rs lists files it removed before among the candidates again:
                # only those there are reported.
                try:
                    if self.filesystem.get_file_info(path).type != pafs.FileType.File:
                        continue
                except OSError:
                    continue
            removed.append(relative)
            if not dry_run:
                self.remove_file(path)
        if kept:
            shown = ", ".join(kept[:3]) + (f" and {len(kept) - 3} more" if len(kept) > 3 else "")
            log.warning("vacuum left %s of table %s alone: symbolic links to folders (never followed) or paths out of "
                        "the store", shown, table)
        return removed

    def _vacuum_recordings(self, *, cutoff: datetime, dry_run: bool) -> list[str]:
        """Remove the files in ``recordings/`` that no runs row names (see
        :meth:`_named_recordings`) and that are older than ``cutoff``; never a folder or
        a link to one, never through a symbolic link (a link to a file is judged, and
        removed, as itself)."""
        entries = self._recording_entries()
        if not entries:
            return []
        named = self._named_recordings()
        removed = []
        for name, mtime in entries:
            if name in named or not mtime < cutoff:
                continue
            removed.append(f"recordings/{name}")
            if not dry_run:
                self.remove_file(f"recordings/{name}")
        return removed

    def _recording_entries(self) -> list[tuple[str, datetime]]:
        """The files (and, locally, symbolic links to files or to nothing) directly in
        ``recordings/``, each with its modification time (a link's own); none when the
        folder is a symbolic link (a warning)."""
        import pyarrow.fs as pafs

        if self.remote:
            infos = self.filesystem.get_file_info(pafs.FileSelector("recordings", allow_not_found=True))
            out = []
            for info in infos:
                if info.type != pafs.FileType.File:
                    continue
                # No time given: taken as old (as a file from long ago).
                mtime = info.mtime or datetime.fromtimestamp(0, timezone.utc)
                out.append((info.base_name, mtime if mtime.tzinfo else mtime.replace(tzinfo=timezone.utc)))
            return out
        folder = self._resolved_root / "recordings"
        if folder.is_symlink():
            log.warning("vacuum left %s alone: it is a symbolic link, which the store never follows", folder)
            return []
        if not folder.is_dir():
            return []
        out = []
        for entry in os.scandir(folder):
            if entry.is_dir():  # a folder, or a link to one: never entered, never removed
                continue
            try:
                mtime = entry.stat(follow_symlinks=False).st_mtime
            except OSError:  # removed meanwhile
                continue
            out.append((entry.name, datetime.fromtimestamp(mtime, timezone.utc)))
        return out


def _version_one_candidates(folder: Path) -> list[Path]:
    """The files of a folder that can be version 1's parquet files (as its readers took
    them: ``*.parquet``, not hidden; symbolic links are not followed)."""
    if not folder.is_dir() or folder.is_symlink():
        return []
    return sorted(p for p in folder.glob("*.parquet") if not p.name.startswith((".", "_")) and not p.is_symlink())


def _is_version_one_runs_file(path: Path) -> bool:
    """Whether ``path`` is a parquet file with runs rows (its footer names ``run_id``)."""
    if path.is_symlink() or not path.is_file() or path.suffix != ".parquet":
        return False
    try:
        return "run_id" in pq.read_schema(path).names
    except (OSError, pa.ArrowException):
        return False


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _problem(table: str, entry: Mapping, problem: str) -> FileProblem:
    return FileProblem(table=table, path=entry["path"], problem=problem, rows=entry.get("rows"),
                       first_run=entry.get("first_run"), last_run=entry.get("last_run"))


def _damaged_error(store: "Store", problems: list[FileProblem]) -> DamagedFileError:
    """One line naming the (first) damaged file, the runs it holds, and the repair."""
    more = f" (and {len(problems) - 1} more damaged file(s))" if len(problems) > 1 else ""
    return DamagedFileError(f"store {store.root}: {problems[0].describe()}{more}; see "
                            f"python -m pipeline.store check {store.root} --repair", problems)


def _s3_filesystem(options: Mapping[str, str]):
    """pyarrow's S3 filesystem from delta-rs's storage options (the same names; what is
    not given is taken from the environment, as delta-rs does)."""
    import pyarrow.fs as pafs

    def option(*names: str) -> str | None:
        for name in names:
            for source in (options, os.environ):
                for key in (name, name.lower()):
                    if source.get(key):
                        return source[key]
        return None

    endpoint = option("AWS_ENDPOINT_URL", "AWS_ENDPOINT_URL_S3", "AWS_ENDPOINT")
    kwargs: dict[str, object] = {}
    if endpoint:
        scheme, _, rest = endpoint.partition("://")
        kwargs["endpoint_override"] = rest if rest else endpoint
        kwargs["scheme"] = scheme if rest else "https"
    region = option("AWS_REGION", "AWS_DEFAULT_REGION")
    if region:
        kwargs["region"] = region
    key, secret = option("AWS_ACCESS_KEY_ID"), option("AWS_SECRET_ACCESS_KEY")
    if key and secret:
        kwargs.update(access_key=key, secret_key=secret, session_token=option("AWS_SESSION_TOKEN"))
    return pafs.S3FileSystem(**kwargs)


def _epoch_ms(value) -> float:
    """Milliseconds since the epoch of a Delta add action's modification time."""
    if isinstance(value, datetime):
        return (value if value.tzinfo else value.replace(tzinfo=timezone.utc)).timestamp() * 1000.0
    return float(value)


def _read_files(filesystem, paths: list[str], *, schema: pa.Schema, columns: list[str] | None = None,
                filter=None) -> pa.Table:
    """Rows of data files (paths relative to the store's root) in ``schema``."""
    import pyarrow.dataset as ds

    try:
        dataset = ds.dataset(paths, schema=schema, format="parquet", filesystem=filesystem)
        return dataset.to_table(columns=columns, filter=filter)
    except pa.ArrowNotImplementedError:
        # A file another tool wrote, with text as string views (which cannot be cast to
        # dictionaries while scanning): scan the categorical columns as text, encode after.
        plain = pa.schema([pa.field(f.name, f.type.value_type) if pa.types.is_dictionary(f.type) else f
                           for f in schema])
        dataset = ds.dataset(paths, schema=plain, format="parquet", filesystem=filesystem)
        return _encode_categories(dataset.to_table(columns=columns, filter=filter), schema)


def _compaction_plan(dt, target_bytes: int) -> list[list[str]]:
    """Groups of a table's small files (under a quarter of ``target_bytes``: a file
    compacted before is not rewritten at every compaction), in log order, each group at
    most ``target_bytes`` in all; only groups of two files or more."""
    actions = pa.table(dt.get_add_actions(flatten=True))
    groups: list[list[str]] = [[]]
    size = 0
    for path, nbytes in zip(actions.column("path").to_pylist(), actions.column("size_bytes").to_pylist()):
        if nbytes >= target_bytes // 4:
            continue
        if size + nbytes > target_bytes and groups[-1]:
            groups.append([])
            size = 0
        groups[-1].append(path)
        size += nbytes
    return [g for g in groups if len(g) >= 2]


def _encode_categories(table: pa.Table, schema: pa.Schema) -> pa.Table:
    """``table`` with the columns that ``schema`` makes dictionaries dictionary-encoded."""
    for i, name in enumerate(table.column_names):
        typ = schema.field(name).type
        if pa.types.is_dictionary(typ):
            table = table.set_column(i, name, pc.dictionary_encode(table.column(i)).cast(typ))
    return table


def _file_paths(dt, run_ids: list[str] | None) -> list[str]:
    """The data files of a table version, only those whose ``run_id`` bounds can hold
    one of ``run_ids`` when given."""
    actions = pa.table(dt.get_add_actions(flatten=True))
    paths = actions.column("path").to_pylist()
    if run_ids is None or "min.run_id" not in actions.column_names:
        return paths
    low = actions.column("min.run_id").to_pylist()
    high = actions.column("max.run_id").to_pylist()
    import bisect

    keep = []
    for path, lo, hi in zip(paths, low, high):
        if lo is None or hi is None:
            keep.append(path)
            continue
        i = bisect.bisect_left(run_ids, lo)
        if i < len(run_ids) and run_ids[i] <= hi:
            keep.append(path)
    return keep


class RunWriter:
    """One run's (or batch's) tables written as they are produced, committed together.

    :meth:`append` writes each piece to the table's data file at once (bounded memory);
    :meth:`commit` commits every table's file, then the runs rows, so a reader sees the
    run whole or not at all; :meth:`abort` deletes the files. Not thread-safe: one
    thread appends.

    Parameters
    ----------
    store : Store
    run_id : str
        The run's (or batch's) id; only used in messages.
    """

    def __init__(self, *, store: Store, run_id: str):
        self.store = store
        self.run_id = run_id
        self._files: dict[str, _DataFile] = {}

    def append(self, name: str, table: pa.Table) -> None:
        """Write ``table`` as the next piece of table ``name`` (cast to its schema)."""
        if name == "runs" or name not in table_names():
            raise ValueError(f"{name!r} is not a table a run writer appends to")
        if name not in self._files:
            self._files[name] = _DataFile(store=self.store, table=name, schema=table_schema(name))
        self._files[name].write(table)

    def commit(self, *, runs: pa.Table) -> None:
        """Commit every table's file, then write and commit the runs rows.

        ``runs`` has the pinned runs columns and may have more (the config columns):
        those are cast to the type the table already gives them, or added to its schema.
        A column whose values cannot take the table's type is left out, with a warning
        (its values stay in ``config_json``).
        """
        from concurrent.futures import ThreadPoolExecutor

        runs_file = None
        committed: list[str] = []
        try:
            _check_ids(runs)
            actions = {name: data.close() for name, data in self._files.items()}
            # The tables' commits are independent and wait mostly on the file system and
            # on delta-rs, outside the GIL: side by side (the runs rows still come last),
            # and so is bringing the runs table up to date.
            with ThreadPoolExecutor(max_workers=len(actions) + 1, thread_name_prefix="commit") as pool:
                pending = {name: pool.submit(self.store.commit, name, [action]) for name, action in actions.items()}
                runs_table = pool.submit(self.store._created, "runs")
            failure = None
            for name, future in pending.items():
                if future.exception() is None:
                    committed.append(name)
                    del self._files[name]
                elif failure is None:
                    failure = future.exception()
            if failure is not None:
                raise failure
            loaded = runs_table.result()
            if loaded is None:  # another process is creating it this moment
                loaded = self.store._created("runs")
            runs, added = _reconcile_runs(loaded, runs)
            runs_file = _DataFile(store=self.store, table="runs", schema=runs.schema)
            runs_file.write(runs)
            action = runs_file.close()
            self.store.commit("runs", [action], add_columns=added, loaded=loaded)
        except BaseException:
            if runs_file is not None:
                runs_file.discard()
            self.abort()
            self._withdraw(committed, run_ids=runs.column("run_id").to_pylist())
            raise

    def _withdraw(self, tables: list[str], *, run_ids: list[str]) -> None:
        """Delete the rows already committed to ``tables`` of a run whose runs row never
        came; what cannot be deleted now (the disk is full) :meth:`Store.vacuum` removes."""
        for name in tables:
            try:
                self.store.delete_rows(name, run_ids)
            except Exception as exc:  # the original error is the one to report
                log.warning("rows of %s in %s stay until the next vacuum: %s", self.run_id, name, exc)

    def abort(self) -> None:
        """Delete every file not committed yet (nothing of the run stays but rows that
        :meth:`Store.vacuum` removes)."""
        for data in self._files.values():
            data.discard()
        self._files.clear()


def _check_ids(runs: pa.Table) -> None:
    """StoreError unless every runs row's ``run_id`` (and ``batch_id`` and ``sweep_id``,
    where given) is an id of the store's form: ids name files (recordings), so none that
    could be a path is ever written."""
    for column, what in (("run_id", "run id"), ("batch_id", "batch id"), ("sweep_id", "sweep id")):
        if column not in runs.column_names:
            continue
        for value in pc.unique(runs.column(column).cast(pa.string())).to_pylist():
            if value is not None or column == "run_id":
                check_store_id(value, what=what)


def _reconcile_runs(dt, runs: pa.Table) -> tuple[pa.Table, list[pa.Field]]:
    """``runs`` with its columns in the types the runs table (``dt``, loaded) gives
    them, and the fields the table does not have yet."""
    stored = {f.name: f.type for f in pa.schema(dt.schema().to_arrow())}
    pinned = table_schema("runs")
    columns, fields, added = [], [], []
    for field, column in zip(runs.schema, runs.columns):
        if field.name in pinned.names:
            columns.append(column)
            fields.append(pinned.field(field.name))
            if field.name not in stored:
                added.append(pinned.field(field.name))
            continue
        if field.name in stored:
            target = stored[field.name]
            if _same_type(target, field.type):
                columns.append(column)
                fields.append(field)
                continue
            try:
                column = column.cast(target, safe=True)
            except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
                log.warning("runs column %r is %s in the store; this run's %s values are left out "
                            "(they are in config_json)", field.name, target, field.type)
                continue
            columns.append(column)
            fields.append(pa.field(field.name, column.type))
            continue
        columns.append(column)
        fields.append(field)
        added.append(field)
    return pa.Table.from_arrays(columns, schema=pa.schema(fields)), added


def _same_type(stored: pa.DataType, given: pa.DataType) -> bool:
    """Types equal up to list item names and string views (Delta's and pyarrow's)."""
    def plain(t: pa.DataType) -> pa.DataType:
        if pa.types.is_list(t) or pa.types.is_large_list(t):
            return pa.list_(plain(t.value_type))
        if pa.types.is_string_view(t) or pa.types.is_large_string(t):
            return pa.string()
        return t
    return plain(stored) == plain(given)


__all__ = ["Store", "RunWriter", "new_run_id", "run_id_time", "check_root", "is_uri", "StoreError",
           "DamagedFileError", "FileProblem",
           "DESCRIPTION", "DEFAULT_RETENTION_HOURS", "store_for_writing", "ID_PATTERN", "is_store_id",
           "check_store_id", "recording_name"]
