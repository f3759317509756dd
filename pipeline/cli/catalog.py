"""The run catalog and store maintenance: ``python -m pipeline.store COMMAND``.

Commands (each takes ``--store ROOT``, default ``outputs/store``, a folder or a URI, and
``--storage-option KEY=VALUE`` for object storage)::

    list      runs, newest first; filters --system, --controller, --status, --sweep,
              --experiment, --where EXPR (any runs column, config keys included:
              KEY=V, KEY!=V, KEY>V, KEY<V, KEY>=V, KEY<=V, KEY=A,B,C or
              'KEY in (A,B)', 'KEY not in (A,B)'; V null is a missing value);
              --columns A,B,... chooses the columns; under --sweep the swept keys
              are columns; --limit N says "N of M runs"
    show      one run: status, headline figures, per-primitive totals, config, where
              its rows and recording are
    diff      two runs: the config keys and headline figures that differ, side by
              side; --sweep ID: which keys vary across the sweep's runs and which
              figures change most (relative spread)
    delete    runs (by id, or --sweep): one transaction on the runs table, then their
              rows in the other tables, then a vacuum
    compact   merge every table's small files (one rewrite commit per table)
    vacuum    remove files no table version needs and rows of runs that do not exist,
              older than --retention-hours (default 1)
    migrate   turn a version-1 store (a folder of parquet files) into Delta tables
    check     every data file each table's log names: there, of its logged size and
              rows, readable parquet (exit status 1 when one is not); --repair removes
              the damaged ones from their tables and says which runs lost which rows

A terminal gets tables; ``--json`` gives JSON for scripts. Bad input (no such store,
run or column) is one line on stderr and exit status 2; nothing is changed.
"""

from __future__ import annotations

import argparse
import difflib
import json
import math
import os
import re
import sys
from dataclasses import dataclass
from datetime import datetime, timezone
from typing import Any, Sequence

from pipeline.io.schema import DEFAULT_STORE_ROOT, StoreError

EXIT_BAD_INPUT = 2

#: ``check`` found damage it did not repair, or a command met a damaged file.
EXIT_DAMAGED = 1

#: The columns ``list`` shows (``--json`` gives every pinned column).
LIST_COLUMNS = ("run_id", "created_utc", "system", "controller", "experiment", "status", "sweep_id",
                "initial_energy_J", "source_energy_J", "settling_time_1pct_s")

#: A run's headline figures (``show``, ``diff``).
HEADLINE = ("status", "status_detail", "stable", "initial_energy_J", "dissipated_energy_J", "source_energy_J",
            "source_energy_total_J", "residual_max_rel", "settling_time_1pct_s", "peak_input",
            "saturated_samples", "horizon_s", "samples", "period_s", "integrator")


class CatalogError(Exception):
    """Bad input to a catalog command; its message is one line."""


class _Parser(argparse.ArgumentParser):
    """argparse with its errors as one line naming what is wrong (``error: python -m
    pipeline.store list: argument --limit: ...``) and exit status 2, not its usage text.
    Subcommands' parsers are made of the same class."""

    def error(self, message: str):
        print(f"error: {self.prog}: {message}", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)


def _positive_int(text: str) -> int:
    """A count that must be at least 1 (``--limit``)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number of runs (at least 1), got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1 (the number of runs shown), got {value}")
    return value


def _parse_value(text: str) -> Any:
    """A ``--where`` value: JSON (numbers, true/false, null) if it parses, else text."""
    try:
        return json.loads(text)
    except ValueError:
        return text


#: ``--where`` operators, longest first (so ``>=`` is not read as ``>`` then ``=5``).
_OPERATORS = (">=", "<=", "!=", "==", "=", ">", "<")
_COMPARISON = re.compile(r"^\s*(?P<key>[^\s=<>!]+)\s*(?P<op>>=|<=|!=|==|=|>|<)\s*(?P<value>.*?)\s*$")
_MEMBERSHIP = re.compile(r"^\s*(?P<key>[^\s=<>!(]+)\s+(?P<op>not\s+in|in)\s*\((?P<values>.*)\)\s*$", re.I)


@dataclass(frozen=True)
class WhereTerm:
    """One parsed ``--where`` expression: a runs column, an operator and its value(s).

    ``op`` is one of ``= != > < >= <= in not in``; ``values`` holds one text for a
    comparison and one or more for ``in`` / ``not in`` (``KEY=a,b`` is ``KEY in (a,b)``,
    ``KEY!=a,b`` is ``KEY not in (a,b)``).
    """

    key: str
    op: str
    values: tuple[str, ...]


def parse_where(item: str) -> WhereTerm:
    """Read one ``--where`` expression (see the module's docstring for the syntax).

    Raises
    ------
    CatalogError
        The expression has no operator, no column or no value.
    """
    match = _MEMBERSHIP.match(item)
    if match:
        op = "not in" if match["op"].lower().startswith("not") else "in"
        values = tuple(v.strip().strip("'\"") for v in match["values"].split(","))
        if not any(values) or not all(values):
            raise CatalogError(f"--where {item!r}: {op} wants a list of values, e.g. system.zeta in (0.1,0.2)")
        return WhereTerm(key=match["key"], op=op, values=values)
    match = _COMPARISON.match(item)
    if not match:
        raise CatalogError(f"--where {item!r}: expected KEY OP VALUE with OP one of {' '.join(_OPERATORS)}, "
                           f"or KEY in (A,B,...), e.g. --where 'settling_time_1pct_s<3'")
    key, op, value = match["key"], match["op"], match["value"]
    op = "=" if op == "==" else op
    if value == "":
        raise CatalogError(f"--where {item!r}: no value after {op!r} (use null for a missing value)")
    if op in ("=", "!=") and "," in value:
        values = tuple(v.strip() for v in value.split(","))
        if not all(values):
            raise CatalogError(f"--where {item!r}: an empty value in the list")
        return WhereTerm(key=key, op="in" if op == "=" else "not in", values=values)
    return WhereTerm(key=key, op=op, values=(value,))


def _did_you_mean(name: str, choices: Sequence[str]) -> str:
    """`` (did you mean a, b?)`` with the closest names, or nothing when none is close."""
    close = difflib.get_close_matches(name, list(choices), n=3, cutoff=0.6)
    if not close:
        # A config key given by its leaf (``r`` for ``controller.r``), or a part of a name
        # (``settling`` for ``settling_time_1pct_s``).
        close = sorted(c for c in choices if c.rsplit(".", 1)[-1] == name)[:3]
        close = close or sorted(c for c in choices if len(name) >= 3 and name.lower() in c.lower())[:3]
    return f" (did you mean {', '.join(close)}?)" if close else ""


def _unknown_column(what: str, name: str, schema) -> CatalogError:
    return CatalogError(f"{what}: the runs table has no column {name!r}{_did_you_mean(name, schema.names)}")


def _typed(key: str, text: str, typ, *, item: str):
    """One ``--where`` value as a scalar of the column's type."""
    import pyarrow as pa

    if pa.types.is_string(typ) or pa.types.is_large_string(typ):
        return pa.scalar(text, type=typ)
    if pa.types.is_timestamp(typ):
        try:
            moment = datetime.fromisoformat(text)
        except ValueError:
            raise CatalogError(f"--where {item!r}: {key} holds times, and {text!r} is not one "
                               f"(give an ISO date or time, e.g. 2026-12-25 or 2026-12-25T06:00)") from None
        if moment.tzinfo is None and typ.tz is not None:
            moment = moment.replace(tzinfo=timezone.utc)
        return pa.scalar(moment).cast(typ)
    value = _parse_value(text)
    kind = "true or false" if pa.types.is_boolean(typ) else "a number" if (
        pa.types.is_integer(typ) or pa.types.is_floating(typ)) else str(typ)
    try:
        if isinstance(value, (dict, list)) or (pa.types.is_boolean(typ) != isinstance(value, bool)):
            raise ValueError
        if pa.types.is_integer(typ) and isinstance(value, float) and not value.is_integer():
            raise ValueError
        return pa.scalar(value).cast(typ)
    except (ValueError, TypeError, pa.ArrowInvalid, pa.ArrowNotImplementedError):
        raise CatalogError(f"--where {item!r}: {key} holds {typ} values ({kind}), and {text!r} is not one") from None


def _condition(term: WhereTerm, typ, *, item: str):
    """A pyarrow expression for one ``--where`` term, its values in the column's type
    (text columns take the text as it is; ``null`` matches missing values)."""
    import pyarrow as pa
    import pyarrow.compute as pc

    key, field = term.key, pc.field(term.key)
    if pa.types.is_dictionary(typ):
        typ = typ.value_type
    if pa.types.is_list(typ) or pa.types.is_large_list(typ):
        raise CatalogError(f"--where {item!r}: {key} holds lists, which --where does not compare; "
                           f"filter the frame of analysis.load_runs instead")
    if term.values == ("null",):
        if term.op not in ("=", "!="):
            raise CatalogError(f"--where {item!r}: null (a missing value) is only compared with = or !=")
        return field.is_null() if term.op == "=" else field.is_valid()
    if term.op in ("in", "not in"):
        if "null" in term.values:
            raise CatalogError(f"--where {item!r}: null cannot be one of a list; use {key}=null")
        scalars = [_typed(key, v, typ, item=item) for v in term.values]
        member = field.isin(pa.array([s.as_py() for s in scalars], type=typ))
        # ``not in`` keeps the missing values out, as ``!=`` does.
        return member if term.op == "in" else (~member & field.is_valid())
    if pa.types.is_boolean(typ) and term.op not in ("=", "!="):
        raise CatalogError(f"--where {item!r}: {key} holds true/false, which only = and != compare")
    value = _typed(key, term.values[0], typ, item=item)
    return {"=": field == value, "!=": field != value, ">": field > value, "<": field < value,
            ">=": field >= value, "<=": field <= value}[term.op]


def _store(args):
    from pipeline.io.store import Store

    options = {}
    for item in args.storage_option or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise CatalogError(f"--storage-option {item!r}: expected KEY=VALUE")
        options[key] = value
    store = Store(args.store, storage_options=options)
    try:
        version = store.schema_version()
    except StoreError as exc:
        raise CatalogError(str(exc)) from None
    if args.command != "migrate":
        if version is None:
            stray = store.stray_text()
            raise CatalogError(f"{store.root} is not a results store (no runs table{'; ' + stray if stray else ''})")
        try:
            store.check_version()
        except StoreError as exc:
            raise CatalogError(str(exc)) from None
    return store


def _runs(store, *, filter=None) -> list[dict]:
    table = store.scan("runs", filter=filter)
    rows = table.to_pylist()
    rows.sort(key=lambda r: (r.get("created_utc") or datetime.min, r.get("run_id") or ""), reverse=True)
    return rows


def _one_run(store, run_id: str) -> dict:
    import pyarrow.dataset as ds

    rows = store.scan("runs", filter=ds.field("run_id") == run_id, run_ids=[run_id]).to_pylist()
    if not rows:
        raise CatalogError(f"no run {run_id!r} in {store.root}")
    return rows[0]


def _plain(value: Any) -> Any:
    if isinstance(value, datetime):
        return value.isoformat()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _text(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, datetime):
        return f"{value:%Y-%m-%d %H:%M:%S}"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def format_table(rows: Sequence[dict], columns: Sequence[str]) -> str:
    """Rows as a fixed-width text table (one header line, one line per row)."""
    cells = [[_text(row.get(c)) for c in columns] for row in rows]
    widths = [max([len(c)] + [len(r[i]) for r in cells]) for i, c in enumerate(columns)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths)).rstrip()]
    lines += ["  ".join(v.ljust(w) for v, w in zip(r, widths)).rstrip() for r in cells]
    return "\n".join(lines)


def _config_items(row: dict) -> dict[str, Any]:
    return {k: v for k, v in row.items() if "." in k and v is not None}


def _runs_count(n: int) -> str:
    return f"{n} run" if n == 1 else f"{n} runs"


def swept_keys(rows: Sequence[dict]) -> list[str]:
    """The config keys (dotted columns) whose values differ between the rows, sorted."""
    keys = sorted({k for r in rows for k in r if "." in k})
    out = []
    for key in keys:
        seen = {json.dumps(_plain(r.get(key)), sort_keys=True, default=str) for r in rows}
        if len(seen) > 1:
            out.append(key)
    return out


def _columns_option(text: str, schema) -> list[str]:
    columns = [c.strip() for c in text.split(",") if c.strip()]
    if not columns:
        raise CatalogError("--columns: expected a comma-separated list of runs columns, e.g. run_id,status")
    for name in columns:
        if name not in schema.names:
            raise _unknown_column(f"--columns {name!r}", name, schema)
    return columns


# --------------------------------------------------------------------- commands
def cmd_list(args, store) -> str:
    import pyarrow.compute as pc

    parts = []
    for column, value in (("system", args.system), ("controller", args.controller), ("status", args.status),
                          ("sweep_id", args.sweep), ("experiment", args.experiment)):
        if value is not None:
            parts.append(pc.field(column) == value)
    schema = store.read_schema("runs")
    for item in args.where or []:
        term = parse_where(item)
        if term.key not in schema.names:
            raise _unknown_column(f"--where {item!r}", term.key, schema)
        parts.append(_condition(term, schema.field(term.key).type, item=item))
    columns = _columns_option(args.columns, schema) if args.columns else None
    expression = None
    for part in parts:
        expression = part if expression is None else expression & part
    rows = _runs(store, filter=expression)
    total = len(rows)
    swept: list[str] = []
    if args.sweep is not None and columns is None:
        # The keys that vary across the sweep's runs (all of them, not only those shown).
        sweep_rows = rows if not args.where else _runs(store, filter=pc.field("sweep_id") == args.sweep)
        swept = swept_keys(sweep_rows)
    if args.limit is not None:
        rows = rows[: args.limit]
    if columns is None:
        columns = [LIST_COLUMNS[0], *swept, *LIST_COLUMNS[1:]]
    if args.json:
        if args.columns:
            return json.dumps([{c: _plain(r.get(c)) for c in columns} for r in rows], indent=1)
        return json.dumps([{c: _plain(r.get(c)) for c in LIST_COLUMNS} | _config_items(r) for r in rows], indent=1)
    if not rows:
        return "no runs match"
    count = _runs_count(total) if len(rows) == total else f"{len(rows)} of {_runs_count(total)}"
    note = f" (swept: {', '.join(swept)})" if swept else ""
    return format_table(rows, columns) + f"\n{count}{note}"


def _files(store, row: dict) -> dict[str, int]:
    """Rows per table of one run."""
    import pyarrow.compute as pc

    out = {}
    for name in store.existing_tables():
        if name == "runs":
            continue
        table = store.scan(name, columns=["run_id"], run_ids=[row["run_id"]],
                           filter=pc.field("run_id").cast("string") == row["run_id"])
        if table.num_rows:
            out[name] = table.num_rows
    return out


#: The columns of a run's per-primitive totals (``show``), from the totals table.
TOTALS_COLUMNS = ("primitive", "kind", "energy_total_J", "gross_supplied_J", "gross_absorbed_J", "peak_power_W",
                  "share_total_of_initial")


def _totals(store, run_id: str) -> list[dict]:
    """A run's rows of the totals table (one per primitive), in the stored order."""
    import pyarrow.compute as pc

    if "totals" not in store.existing_tables():
        return []
    table = store.scan("totals", columns=list(TOTALS_COLUMNS), run_ids=[run_id],
                       filter=pc.field("run_id").cast("string") == run_id)
    return table.to_pylist()


def cmd_show(args, store) -> str:
    row = _one_run(store, args.run_id)
    headline = {k: _plain(row.get(k)) for k in HEADLINE}
    ids = {k: _plain(row.get(k)) for k in ("run_id", "created_utc", "system", "controller", "experiment", "ic",
                                           "sweep_id", "batch_id", "job_num", "rerun_of", "code_version")}
    rows = _files(store, row)
    where = {"store": store.root, "tables": rows, "recording": row.get("recording_path")}
    config = {k: _plain(v) for k, v in _config_items(row).items()}
    totals = _totals(store, row["run_id"])
    if args.json:
        return json.dumps({"run": ids, "headline": headline, "where": where, "config": config,
                           "totals": [{k: _plain(v) for k, v in t.items()} for t in totals],
                           "overrides": row.get("overrides")}, indent=1)
    lines = [f"run {row['run_id']}"]
    lines += [f"  {k:<22}{_text(v)}" for k, v in ids.items() if k != "run_id"]
    lines.append(f"  {'overrides':<22}{' '.join(row.get('overrides') or []) or '-'}")
    lines.append("headline")
    lines += [f"  {k:<22}{_text(row.get(k))}" for k in HEADLINE]
    lines.append("totals per primitive (energy_total_J: net energy out of the structure over the horizon; "
                 "share_total_of_initial: that over the initial energy)")
    if totals:
        lines += ["  " + line for line in format_table(totals, TOTALS_COLUMNS).splitlines()]
    else:
        lines.append("  - (no totals rows)")
    lines.append("where")
    lines.append(f"  {'store':<22}{store.root}")
    lines += [f"  {name:<22}{n} rows" for name, n in rows.items()]
    lines.append(f"  {'recording':<22}{row.get('recording_path') or '-'}")
    lines.append("config")
    lines += [f"  {k:<40}{_text(v)}" for k, v in config.items()]
    return "\n".join(lines)


#: Runs columns that are bookkeeping, not figures (left out of a sweep's spread).
_NOT_FIGURES = {"job_num", "schema_version"}


def figure_spread(rows: Sequence[dict], *, schema) -> list[dict]:
    """The numeric headline figures of some runs, by relative spread, largest first.

    Parameters
    ----------
    rows : sequence of dict
        Runs rows.
    schema : pyarrow.Schema
        The runs table's schema (which columns are numeric).

    Returns
    -------
    list of dict
        ``figure``, ``min``, ``max``, ``spread`` [-] (``(max - min) / max(|min|, |max|)``;
        0 when every value is equal), ``runs`` (how many have a finite value), and the run
        ids at the minimum and maximum. Config keys (dotted names), bookkeeping columns and
        the ledger's residuals (round-off diagnostics, whose spread says nothing about the
        sweep; ``diff --sweep`` gives their largest value apart) are left out; so are
        figures no run has.
    """
    import pyarrow as pa

    out = []
    for field in schema:
        typ = field.type
        if ("." in field.name or field.name in _NOT_FIGURES or "residual" in field.name
                or pa.types.is_boolean(typ)):
            continue
        if not (pa.types.is_integer(typ) or pa.types.is_floating(typ)):
            continue
        values = [(float(r[field.name]), r["run_id"]) for r in rows
                  if r.get(field.name) is not None and math.isfinite(float(r[field.name]))]
        if not values:
            continue
        low, high = min(values), max(values)
        scale = max(abs(low[0]), abs(high[0]))
        spread = (high[0] - low[0]) / scale if scale > 0 else 0.0
        out.append({"figure": field.name, "min": low[0], "max": high[0], "spread": spread, "runs": len(values),
                    "min_run": low[1], "max_run": high[1]})
    out.sort(key=lambda d: (-d["spread"], d["figure"]))
    return out


def _diff_sweep(args, store) -> str:
    import pyarrow.compute as pc

    rows = _runs(store, filter=pc.field("sweep_id") == args.sweep)
    if not rows:
        raise CatalogError(f"no runs of sweep {args.sweep!r} in {store.root}")
    schema = store.read_schema("runs")
    keys = swept_keys(rows)
    varying = {}
    for key in keys:
        distinct = sorted({json.dumps(_plain(r.get(key)), default=str) for r in rows})
        values = [json.loads(v) for v in distinct]
        numbers = [v for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)]
        varying[key] = {"distinct": len(values),
                        "min": min(numbers) if len(numbers) == len(values) else None,
                        "max": max(numbers) if len(numbers) == len(values) else None,
                        "values": values}
    for key in ("system", "controller", "ic", "experiment"):
        if len({r.get(key) for r in rows}) > 1:
            varying[key] = {"distinct": len({r.get(key) for r in rows}), "min": None, "max": None,
                            "values": sorted({str(r.get(key)) for r in rows})}
    spread = figure_spread(rows, schema=schema)
    statuses: dict[str, int] = {}
    for r in rows:
        statuses[str(r.get("status"))] = statuses.get(str(r.get("status")), 0) + 1
    if args.json:
        return json.dumps({"sweep_id": args.sweep, "runs": len(rows), "statuses": statuses, "varying": varying,
                           "figures": spread}, indent=1)
    tally = ", ".join(f"{n} {s}" for s, n in sorted(statuses.items()))
    out = [f"sweep {args.sweep}: {_runs_count(len(rows))} ({tally})", ""]
    if varying:
        out.append("keys that vary")
        shown = [{"key": k, "distinct": v["distinct"],
                  "values": (f"{_text(v['min'])} .. {_text(v['max'])}" if v["min"] is not None and v["distinct"] > 4
                             else ", ".join(_text(x) for x in v["values"]))} for k, v in varying.items()]
        out.append(format_table(shown, ("key", "distinct", "values")))
    else:
        out.append("keys that vary: none (every run has the same config)")
    out.append("")
    top = [d for d in spread if d["spread"] > 0][: args.top]
    if top:
        out.append(f"figures that change most (relative spread = (max - min) / max(|min|, |max|); "
                   f"{len(top)} of {len(spread)} figures)")
        out.append(format_table(top, ("figure", "min", "max", "spread", "min_run", "max_run")))
        same = sum(1 for d in spread if d["spread"] == 0)
        if same:
            out.append(f"{same} figure(s) equal in every run")
    else:
        out.append("figures: equal in every run")
    residual = [float(r["residual_max_rel"]) for r in rows if r.get("residual_max_rel") is not None]
    if residual:
        out.append(f"ledger residual_max_rel at most {max(residual):.3g} over the sweep")
    return "\n".join(out)


def cmd_diff(args, store) -> str:
    if args.sweep is not None:
        if args.run_a is not None:
            raise CatalogError("diff: give two run ids or --sweep ID, not both")
        return _diff_sweep(args, store)
    if args.run_a is None or args.run_b is None:
        raise CatalogError("diff: give two run ids (diff RUN_A RUN_B) or --sweep ID")
    a, b = _one_run(store, args.run_a), _one_run(store, args.run_b)
    keys = sorted(set(_config_items(a)) | set(_config_items(b)))
    config = {k: (_plain(a.get(k)), _plain(b.get(k))) for k in keys if a.get(k) != b.get(k)}
    headline = {k: (_plain(a.get(k)), _plain(b.get(k))) for k in ("system", "controller", "ic", *HEADLINE)}
    if args.json:
        return json.dumps({"runs": [a["run_id"], b["run_id"]],
                           "config": {k: {"a": va, "b": vb} for k, (va, vb) in config.items()},
                           "headline": {k: {"a": va, "b": vb} for k, (va, vb) in headline.items()}}, indent=1)
    rows = [{"key": k, "a": va, "b": vb, "same": "" if va != vb else "="} for k, (va, vb) in headline.items()]
    out = [f"a = {a['run_id']}", f"b = {b['run_id']}", "", "headline figures",
           format_table(rows, ("key", "a", "b", "same")), ""]
    if config:
        out += ["config keys that differ",
                format_table([{"key": k, "a": va, "b": vb} for k, (va, vb) in config.items()], ("key", "a", "b"))]
    else:
        out.append("config: identical")
    return "\n".join(out)


def cmd_delete(args, store) -> str:
    import pyarrow.dataset as ds

    ids = list(args.run_ids or [])
    if args.sweep:
        ids += [r["run_id"] for r in store.scan("runs", columns=["run_id"],
                                                 filter=ds.field("sweep_id") == args.sweep).to_pylist()]
    if not ids:
        if args.sweep:
            raise CatalogError(f"no runs of sweep {args.sweep!r} in {store.root} (nothing deleted)")
        raise CatalogError("delete: give run ids or --sweep ID")
    known = set(store.scan("runs", columns=["run_id"], filter=ds.field("run_id").isin(ids)).column("run_id")
                .to_pylist())
    unknown = sorted(set(ids) - known)
    if unknown:
        raise CatalogError(f"no run {unknown[0]!r} in {store.root} (nothing deleted)")
    gone = store.delete_runs(sorted(known))
    removed = store.vacuum(retention_hours=args.retention_hours)
    files = sum(len(v) for k, v in removed.items() if k != "orphan runs")
    if args.json:
        return json.dumps({"deleted": sorted(known), "runs_rows_deleted": gone, "files_removed": files})
    later = (f" (files younger than {args.retention_hours} h stay until a later vacuum)"
             if args.retention_hours else "")
    return f"deleted {len(known)} run(s) from {store.root}; vacuum removed {files} file(s){later}"


def cmd_compact(args, store) -> str:
    damaged: list = []
    merged = store.compact(damaged=damaged)
    if args.json:
        return json.dumps({"files_merged": merged, "damaged_files_skipped": [p.as_dict() for p in damaged]})
    skipped = (f"; skipped {len(damaged)} damaged file(s) (named above; python -m pipeline.store check "
               f"{store.root} --repair removes them)" if damaged else "")
    return f"compacted {store.root}: " + ", ".join(f"{k} {v} files merged" for k, v in merged.items()) + skipped


def cmd_check(args, store) -> tuple[str, int]:
    from pipeline.io.integrity import check_store, format_report

    report = check_store(store, repair=args.repair)
    code = 0 if report.clean or (args.repair and report.repaired) else EXIT_DAMAGED
    if args.json:
        return json.dumps({"root": report.root, "tables": report.tables, "files": report.files,
                           "damaged": [p.as_dict() for p in report.problems],
                           "removed": [loss.as_dict() for loss in report.losses],
                           "not_repaired": report.unrepaired}, indent=1), code
    return "\n".join(format_report(report, repair=args.repair)), code


def cmd_vacuum(args, store) -> str:
    removed = store.vacuum(retention_hours=args.retention_hours, dry_run=args.dry_run)
    if args.json:
        return json.dumps(removed, indent=1)
    verb = "would remove" if args.dry_run else "removed"
    files = {k: len(v) for k, v in removed.items() if k != "orphan runs" and v}
    return (f"vacuum of {store.root} {verb} {sum(files.values())} file(s)"
            + (f" ({', '.join(f'{k} {n}' for k, n in files.items())})" if files else "")
            + f" and the rows of {len(removed['orphan runs'])} run(s) that have no runs row")


def cmd_migrate(args, store) -> str:
    from pipeline.io.migrate import BACKUP, migrate_store

    try:
        count = migrate_store(store.root)
    except StoreError as exc:
        raise CatalogError(str(exc)) from None
    if args.json:
        return json.dumps({"runs": count, "backup": f"{store.root}/{BACKUP}"})
    return (f"migrated {count} run(s) of {store.root} to schema version 2 (Delta tables); the version-1 "
            f"files are in {store.root}/{BACKUP} (delete it once you have checked the store)")


COMMANDS = {"list": cmd_list, "show": cmd_show, "diff": cmd_diff, "delete": cmd_delete,
            "compact": cmd_compact, "vacuum": cmd_vacuum, "migrate": cmd_migrate, "check": cmd_check}


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="python -m pipeline.store", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    def command(name: str, help: str, *, positional_root: bool = False) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help)
        p.add_argument("--store", default=None, help=f"store root (default {DEFAULT_STORE_ROOT})")
        if positional_root:
            p.add_argument("root", nargs="?", default=None, help="store root (as --store)")
        p.add_argument("--storage-option", action="append", metavar="KEY=VALUE",
                       help="delta-rs storage option for object storage (repeatable)")
        p.add_argument("--json", action="store_true", help="JSON instead of a table")
        return p

    p = command("list", "runs, newest first")
    for flag in ("system", "controller", "status", "sweep", "experiment"):
        p.add_argument(f"--{flag}")
    p.add_argument("--where", action="append", metavar="EXPR",
                   help="KEY=V, KEY!=V, KEY>V, KEY<V, KEY>=V, KEY<=V, KEY=A,B,C or 'KEY in (A,B)' on any runs "
                        "column (repeatable; all must hold)")
    p.add_argument("--columns", metavar="A,B,...", help="the runs columns to show, in this order")
    p.add_argument("--limit", type=_positive_int, help="show the newest LIMIT runs (at least 1)")
    p = command("show", "one run")
    p.add_argument("run_id")
    p = command("diff", "two runs side by side, or a whole sweep (--sweep)")
    p.add_argument("run_a", nargs="?")
    p.add_argument("run_b", nargs="?")
    p.add_argument("--sweep", help="compare every run of this sweep: the keys that vary, the figures that change")
    p.add_argument("--top", type=_positive_int, default=12, help="with --sweep: how many figures (default 12)")
    p = command("delete", "delete runs, then vacuum")
    p.add_argument("run_ids", nargs="*")
    p.add_argument("--sweep")
    p.add_argument("--retention-hours", type=int, default=1)
    command("compact", "merge small files of every table", positional_root=True)
    p = command("vacuum", "remove unreferenced files and orphaned rows", positional_root=True)
    p.add_argument("--retention-hours", type=int, default=1,
                   help="leave what is younger (default 1; 0 only when nothing writes to the store)")
    p.add_argument("--dry-run", action="store_true")
    command("migrate", "version-1 store to Delta tables", positional_root=True)
    p = command("check", "check every data file the tables' logs name", positional_root=True)
    p.add_argument("--repair", action="store_true",
                   help="remove damaged files from their tables (the files stay until a vacuum)")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "root", None) and args.store and args.root != args.store:
        print("error: give the store once (ROOT or --store)", file=sys.stderr)
        return EXIT_BAD_INPUT
    args.store = getattr(args, "root", None) or args.store or DEFAULT_STORE_ROOT
    if getattr(args, "retention_hours", 0) < 0:
        print(f"error: --retention-hours must be >= 0, got {args.retention_hours}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        store = _store(args)
        out = COMMANDS[args.command](args, store)
    except CatalogError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except StoreError as exc:
        # A damaged file met on the way (pipeline.io.store.DamagedFileError): one line.
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_DAMAGED
    out, code = out if isinstance(out, tuple) else (out, 0)
    try:
        print(out, flush=True)
    except BrokenPipeError:
        # The reader stopped early (``list | head``): what it took was what it wanted. Point
        # stdout at devnull so the interpreter's final flush does not raise again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return code


__all__ = ["main", "build_parser", "format_table", "CatalogError", "WhereTerm", "parse_where", "swept_keys",
           "figure_spread"]
