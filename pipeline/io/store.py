"""The parquet results store: writing runs, reading them back, maintenance.

The layout and the tables' pinned schemas are :mod:`pipeline.io.schema`'s (and the
README's "Conventions" section).

Every file belongs to exactly one run and is written to a hidden temporary name
(``.<name>.tmp``, which pyarrow's dataset discovery skips) and renamed into place, so
parallel writers never touch the same file and a reader never sees half a file. The
``runs`` file is written after the run's other tables: a reader that starts from
``runs`` never sees a partial run.
"""

from __future__ import annotations

import json
import os
import uuid
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.io.schema import DEFAULT_STORE_ROOT, SCHEMA_VERSION, StoreError, runs_schema, table_names, table_schema


def new_run_id(*, now: datetime | None = None) -> str:
    """A run id unique across processes and machines: UTC time plus random bits."""
    now = now or datetime.now(timezone.utc)
    return f"{now:%Y%m%dT%H%M%S}-{uuid.uuid4().hex[:12]}"


def check_root(root: str | os.PathLike) -> Path:
    """Where a store can be written, or StoreError naming why not (before any work).

    The root must be a non-empty path; it, or else its nearest existing ancestor (the
    store's folders are created below that), must be a writable directory, and any of
    the store's own folders already there must be directories too.
    """
    text = os.fspath(root)
    if not text.strip():
        raise StoreError(f"store.root is empty; give the store's folder (the default is {DEFAULT_STORE_ROOT})")
    path = Path(text)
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
    return path


def _atomic_write(path: Path, write) -> None:
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def main(argv: list[str] | None = None) -> int:
    """``python -m pipeline.store compact ROOT``: merge a store's runs files into one."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m pipeline.store")
    parser.add_argument("command", choices=["compact"])
    parser.add_argument("root", nargs="?", default=DEFAULT_STORE_ROOT)
    args = parser.parse_args(argv)
    merged = Store(Path(args.root)).compact_runs()
    print(f"merged {merged} runs files in {args.root}")
    return 0


def _parquet_options(schema: pa.Schema) -> dict:
    """Writer settings for a table of ``schema``.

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


def _write_parquet(path: Path, data, schema: pa.Schema) -> None:
    """One table, or an iterable of tables written as consecutive row groups."""
    options = _parquet_options(schema)
    if isinstance(data, pa.Table):
        pq.write_table(data.cast(schema), path, **options)
        return
    with pq.ParquetWriter(path, schema, **options) as writer:
        for piece in data:
            writer.write_table(piece.cast(schema))


@dataclass(frozen=True)
class Store:
    """A results store rooted at ``root`` (created on first write)."""

    root: Path

    def table_dir(self, table: str) -> Path:
        return self.root / table

    def table_path(self, table: str, run_id: str) -> Path:
        return self.root / table / f"{run_id}.parquet"

    def recording_path(self, run_id: str) -> Path:
        return self.root / "recordings" / f"{run_id}.rrd"

    @classmethod
    def for_writing(cls, root: str | os.PathLike) -> "Store":
        """The store at ``root`` as a writer checks it before any work: the root can be
        written (:func:`check_root`; an empty ``root`` is refused, not taken for the
        working directory) and the store is of this code's schema version.

        Raises
        ------
        StoreError
            One line naming what is wrong.
        """
        store = cls(check_root(root))
        store.check_version()
        return store

    def check_version(self) -> None:
        """Raise :class:`StoreError` if the store was written at another schema version."""
        meta = self.root / "store.json"
        if not meta.exists():
            return
        try:
            found = json.loads(meta.read_text())["schema_version"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise StoreError(f"{meta} is not a valid store description ({exc})") from None
        # 1.9, "1" and true are not version 1 (int() and == would take them for it).
        if isinstance(found, bool) or not isinstance(found, int):
            raise StoreError(f"{meta} is not a valid store description "
                             f"(schema_version must be an integer, got {found!r})")
        if found != SCHEMA_VERSION:
            raise StoreError(
                f"store {self.root} has schema version {found}; this code reads and writes "
                f"version {SCHEMA_VERSION}"
            )

    def ensure(self) -> None:
        """Create the store's directories and version file if missing."""
        self.check_version()
        self.root.mkdir(parents=True, exist_ok=True)
        meta = self.root / "store.json"
        if not meta.exists():
            text = json.dumps({"schema_version": SCHEMA_VERSION, "tables": list(table_names())}, indent=2)
            _atomic_write(meta, lambda p: p.write_text(text + "\n"))

    def compact_runs(self) -> int:
        """Merge the runs table's files into one (reads of a large store then open one file).

        Safe beside writers and readers: the merged file is written atomically before any
        original is removed, so a reader sees every run at least once (readers drop
        duplicate run ids), and a run written meanwhile keeps its own file until the next
        compaction.

        Returns
        -------
        int
            Number of files merged (0 when there was nothing to merge).
        """
        import pyarrow.dataset as ds

        self.check_version()
        folder = self.table_dir("runs")
        files = sorted(p for p in folder.glob("*.parquet")) if folder.is_dir() else []
        if len(files) < 2:
            return 0
        table = ds.dataset([str(f) for f in files], format="parquet", schema=runs_schema()).to_table()
        ids = table.column("run_id").to_pylist()
        first = sorted({run_id: i for i, run_id in reversed(list(enumerate(ids)))}.values())
        table = table.take(pa.array(first, pa.int64()))
        target = folder / f"compact-{new_run_id()}.parquet"
        _atomic_write(target, lambda p: pq.write_table(table, p, **_parquet_options(runs_schema())))
        for f in files:
            f.unlink(missing_ok=True)
        return len(files)

    def write_run(self, *, run_id: str, tables: dict[str, pa.Table]) -> dict[str, Path]:
        """Write one run's tables, ``runs`` last, each atomically.

        Parameters
        ----------
        run_id : str
        tables : dict of str to pyarrow.Table or iterable of pyarrow.Table
            ``runs`` (required) and any other table of :func:`~pipeline.io.schema.table_names`; each is cast to
            its pinned schema. An iterable is written piece by piece (row groups).

        Returns
        -------
        dict of str to Path
            Where each table was written.
        """
        self.ensure()
        written = {}
        order = [t for t in table_names() if t != "runs" and t in tables] + ["runs"]
        try:
            for name in order:
                path = self.table_path(name, run_id)
                path.parent.mkdir(exist_ok=True)
                _atomic_write(path, lambda p, data=tables[name], schema=table_schema(name): _write_parquet(p, data, schema))
                written[name] = path
        except BaseException:
            # A failed write (disk full, file-size limit) leaves the store as it was: the
            # run's tables already in place go too, not only the temporary file.
            _remove(written.values())
            raise
        return written

    def open_run(self, *, run_id: str) -> "RunWriter":
        """A writer for one run whose tables arrive piece by piece (see :class:`RunWriter`)."""
        self.ensure()
        return RunWriter(store=self, run_id=run_id)


class RunWriter:
    """One run's tables written as row groups while they are produced, committed together.

    Each table goes to a hidden temporary file; :meth:`commit` renames them into place and
    writes ``runs`` last, so a reader sees the run whole or not at all (as
    :meth:`Store.write_run`). :meth:`abort` removes the temporary files. Not thread-safe:
    one thread appends.

    Parameters
    ----------
    store : Store
    run_id : str
    """

    def __init__(self, *, store: "Store", run_id: str):
        self.store = store
        self.run_id = run_id
        self._writers: dict[str, tuple[pq.ParquetWriter, Path, Path]] = {}

    def append(self, name: str, table: pa.Table) -> None:
        """Write ``table`` as the next row group of table ``name`` (cast to its schema)."""
        if name == "runs" or name not in table_names():
            raise ValueError(f"{name!r} is not a table a run writer appends to")
        if name not in self._writers:
            path = self.store.table_path(name, self.run_id)
            path.parent.mkdir(exist_ok=True)
            tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
            schema = table_schema(name)
            self._writers[name] = (pq.ParquetWriter(tmp, schema, **_parquet_options(schema)), tmp, path)
        writer = self._writers[name][0]
        writer.write_table(table.cast(table_schema(name)))

    def commit(self, *, runs: pa.Table) -> dict[str, Path]:
        """Close every table, move them into place, then write ``runs``."""
        written = {}
        try:
            for name, (writer, tmp, path) in list(self._writers.items()):
                writer.close()
                os.replace(tmp, path)
                written[name] = path
                del self._writers[name]
            path = self.store.table_path("runs", self.run_id)
            path.parent.mkdir(exist_ok=True)
            _atomic_write(path, lambda p: _write_parquet(p, runs, runs_schema()))
        except BaseException:
            self.abort()
            _remove(written.values())
            raise
        written["runs"] = path
        return written

    def abort(self) -> None:
        """Close and delete every temporary file (nothing of the run stays)."""
        for writer, tmp, _ in self._writers.values():
            try:
                writer.close()
            except OSError:  # the write that failed fails again on close; the file goes anyway
                pass
            finally:
                tmp.unlink(missing_ok=True)
        self._writers.clear()


def _remove(paths) -> None:
    for path in paths:
        path.unlink(missing_ok=True)


if __name__ == "__main__":
    raise SystemExit(main())
