"""Schema growth of every store table (issue 25, item 5).

A store written before a column was added to a table's pinned schema
(:mod:`pipeline.io.schema`) keeps the old Delta schema. Made to look so here: for each
table, one pinned column is taken out of its Delta schema and out of its files (the
table created again, through deltalake's API, with the reduced schema and the reduced
files). A run written then must grow every table's Delta schema, its values must read
back, and the old rows must read as nulls. A column of a conflicting type is refused.

In-process and synthetic rows (one of every table, from the pinned schemas), so that
every table is covered in about a second.
"""

from __future__ import annotations

import json
import shutil
from datetime import datetime, timezone
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from pipeline.io.schema import StoreError, delta_schema, table_names, table_schema
from pipeline.io.store import Store

OLD, NEW = "20261201T000000-0000000000aa", "20261202T000000-0000000000bb"


def _value(typ: pa.DataType, k: int):
    """A value of type ``typ`` that tells run ``k``'s rows from the others'."""
    if pa.types.is_dictionary(typ):
        typ = typ.value_type
    if pa.types.is_list(typ):
        return [_value(typ.value_type, k), _value(typ.value_type, k + 10)]
    if pa.types.is_string(typ):
        return f"text-{k}"
    if pa.types.is_boolean(typ):
        return k % 2 == 0
    if pa.types.is_integer(typ):
        return 100 + k
    if pa.types.is_floating(typ):
        return 0.5 + k
    if pa.types.is_timestamp(typ):
        return datetime(2026, 12, 1 + k, tzinfo=timezone.utc)
    raise AssertionError(f"no test value for {typ}")


def _rows(table: str, run_id: str, k: int) -> pa.Table:
    """One row of ``table`` in its pinned schema, every column set (run ``k``'s values)."""
    schema = table_schema(table)
    columns = []
    for field in schema:
        value = run_id if field.name == "run_id" else _value(field.type, k)
        typ = field.type.value_type if pa.types.is_dictionary(field.type) else field.type
        array = pa.array([value], typ)
        columns.append(array.dictionary_encode().cast(field.type) if pa.types.is_dictionary(field.type) else array)
    return pa.Table.from_arrays(columns, schema=schema)


def _write(root: Path, run_id: str, k: int) -> None:
    Store(root).write_run(run_id=run_id, tables={name: _rows(name, run_id, k) for name in table_names()})


def _dropped(table: str) -> str:
    """The column taken out of ``table``: one from the middle of its pinned schema."""
    names = [n for n in table_schema(table).names if n != "run_id"]
    return names[len(names) // 2]


def _make_older(root: Path, table: str, *, drop: str | None = None, retype: tuple[str, pa.DataType] | None = None):
    """Make ``table`` look as an older code wrote it: created again with its Delta
    schema less the column ``drop`` (or with column ``retype[0]`` of type
    ``retype[1]``), holding its files rewritten likewise (same rows, same names)."""
    import deltalake
    from deltalake.transaction import AddAction

    folder = root / table
    dt = deltalake.DeltaTable(str(folder))
    metadata = dt.metadata()
    stored = pa.schema(dt.schema().to_arrow())
    if drop is not None:
        schema = pa.schema([f for f in stored if f.name != drop])
    else:
        name, typ = retype
        schema = pa.schema([pa.field(name, typ) if f.name == name else f for f in stored])
    staging = root / f".older-{table}"
    deltalake.DeltaTable.create(str(staging), schema=schema, description=metadata.description,
                                configuration=metadata.configuration)
    actions = []
    for name in dt.file_uris():
        path = Path(name.removeprefix("file://"))
        rows = pq.read_table(path)
        if drop is not None:
            rows = rows.drop_columns([drop])
        else:
            rows = rows.set_column(rows.schema.get_field_index(retype[0]), retype[0],
                                   rows.column(retype[0]).cast(retype[1]))
        pq.write_table(rows, staging / path.name)
        actions.append(AddAction(path.name, (staging / path.name).stat().st_size, {}, 0, True,
                                 json.dumps({"numRecords": rows.num_rows})))
    deltalake.DeltaTable(str(staging)).create_write_transaction(actions, mode="append", schema=schema)
    shutil.rmtree(folder)
    staging.rename(folder)


def _delta_names(root: Path, table: str) -> list[str]:
    import deltalake

    return pa.schema(deltalake.DeltaTable(str(root / table)).schema().to_arrow()).names


@pytest.fixture
def older_store(tmp_path) -> tuple[Path, dict[str, str]]:
    """A store holding run OLD, each table missing one pinned column (``dropped``)."""
    root = tmp_path / "store"
    _write(root, OLD, 0)
    dropped = {table: _dropped(table) for table in table_names()}
    for table, column in dropped.items():
        _make_older(root, table, drop=column)
        assert column not in _delta_names(root, table), table
    return root, dropped


def test_every_table_grows_the_pinned_columns_it_lacks_on_the_next_write(older_store):
    root, dropped = older_store
    # The older store is usable as it is: its old rows read with the missing column as nulls.
    store = Store(root)
    store.check_version()
    for table, column in dropped.items():
        old = store.scan(table)
        assert old.num_rows == 1 and old.column(column).null_count == 1, table

    _write(root, NEW, 1)

    import deltalake

    store = Store(root)
    for table, column in dropped.items():
        delta = pa.schema(deltalake.DeltaTable(str(root / table)).schema().to_arrow())
        assert column in delta.names, f"{table}: column {column} not added to the Delta schema"
        assert delta.field(column).type == delta_schema(table).field(column).type, table
        rows = store.scan(table)
        ids = rows.column("run_id").cast(pa.string()).to_pylist()
        assert sorted(ids) == [OLD, NEW], table
        got = dict(zip(ids, rows.column(column).to_pylist()))
        assert got[OLD] is None, f"{table}.{column}: the old row should read as null"
        expected = _rows(table, NEW, 1).column(column).to_pylist()[0]
        assert got[NEW] == expected, f"{table}.{column}: the new run's value was not written"
        # The columns the old row had are intact.
        other = next(n for n in table_schema(table).names if n not in ("run_id", column))
        old_row = rows.filter(pc.equal(rows.column("run_id").cast(pa.string()), OLD))
        assert old_row.column(other).to_pylist() == _rows(table, OLD, 0).column(other).to_pylist(), table


def test_the_loaders_read_a_grown_table(older_store):
    from analysis.loaders import load_runs, load_totals

    root, dropped = older_store
    _write(root, NEW, 1)
    runs = load_runs(root).set_index("run_id")
    column = dropped["runs"]
    assert runs[column].isna()[OLD] and not runs[column].isna()[NEW]
    totals = load_totals(root).set_index("run_id")
    column = dropped["totals"]
    assert totals[column].isna()[OLD] and totals[column][NEW] == _rows("totals", NEW, 1).column(column)[0].as_py()


def test_a_compaction_of_an_older_table_grows_it_too(tmp_path):
    root = tmp_path / "store"
    second = OLD.replace("aa", "ab")
    _write(root, OLD, 0)
    _write(root, second, 2)
    dropped = {table: _dropped(table) for table in ("totals", "ledger", "runs")}
    for table, column in dropped.items():
        _make_older(root, table, drop=column)
    merged = Store(root).compact()
    for table, column in dropped.items():
        assert merged[table] == 2, merged
        assert column in _delta_names(root, table), table
        rows = Store(root).scan(table)
        assert rows.num_rows == 2 and rows.column(column).null_count == 2, table


def test_a_column_of_a_conflicting_type_is_refused_with_one_line(tmp_path):
    root = tmp_path / "store"
    _write(root, OLD, 0)
    _make_older(root, "totals", retype=("peak_power_W", pa.string()))
    for action in (lambda: Store(root).check_version(), lambda: _write(root, NEW, 1),
                   lambda: Store(root).scan("totals")):
        with pytest.raises(StoreError) as caught:
            action()
        message = str(caught.value)
        assert "\n" not in message
        for word in ("totals", "peak_power_W", "string", "double"):
            assert word in message, message
    assert NEW not in Store(root).scan("runs").column("run_id").to_pylist(), "a refused write wrote its run"


def test_a_study_run_into_an_older_store_grows_the_tables_it_writes(tmp_path):
    """The same through a whole run (pipeline.cli.app.run, as ``python -m pipeline``
    does), into a store whose every table (those its first run created) lacks one pinned
    column."""
    from pipeline.cli.app import run
    from tests.conftest import smd_config

    root = tmp_path / "store"
    first = run(smd_config(store__root=str(root)))["run_id"]
    # A runs column an SMD run sets (the middle one is a BPE figure, null here).
    dropped = {table: _dropped(table) for table in Store(root).existing_tables()} | {"runs": "initial_energy_J"}
    for table, column in dropped.items():
        _make_older(root, table, drop=column)
    second = run(smd_config(store__root=str(root)))["run_id"]
    store = Store(root)
    written = []
    for table, column in dropped.items():
        rows = store.scan(table, columns=["run_id", column])  # the pinned column, whether grown or not
        ids = rows.column("run_id").cast(pa.string())
        new = rows.filter(pc.equal(ids, second)).column(column)
        old = rows.filter(pc.equal(ids, first)).column(column)
        assert old.null_count == len(old), f"{table}.{column}: old rows should read as null"
        if len(new):  # a table the run wrote has grown; one it did not write grows at its first write
            written.append(table)
            assert column in _delta_names(root, table), table
            assert len(old) == len(new), table
            assert new.null_count < len(new), f"{table}.{column}: the new run's values were not written"
    assert {"runs", "ledger", "totals", "states"} <= set(written), written
