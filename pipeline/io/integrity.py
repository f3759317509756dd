"""The store's fsck: every data file each table's log names is checked, and, on request,
the damaged ones are removed from their tables (``python -m pipeline.store check``).

A file is sound when it is inside its table's folder (the log's path is relative, has
no ``..`` and, locally, passes through no symbolic link), is there, has the size the log
gives it, opens as parquet with the logged row count, and reads whole
(:meth:`pipeline.io.store.Store.probe_file`). A damaged file's rows cannot be read by
anyone; the log's statistics still say how many rows it held and the bounds of its run
ids, which is what the report gives.

Repair is one Delta transaction per table, removing the damaged files from the table's
current version (remove actions, as compaction and deletes make). The files themselves
are not deleted: :meth:`~pipeline.io.store.Store.vacuum` removes them with every other
file no version needs, once they are older than its retention; a path that points
outside the table's folder is never opened or deleted, only dropped from the log.
Nothing outside the store's root is touched.
"""

from __future__ import annotations

import logging
import random
import time
from dataclasses import dataclass, field

import pyarrow as pa

from pipeline.io.store import COMMIT_ATTEMPTS, FileProblem, Store, commit_options, deltalake_module

log = logging.getLogger(__name__)


@dataclass
class Loss:
    """What a repair took from a table: one damaged file's rows.

    Attributes
    ----------
    problem : FileProblem
        The file, what was wrong with it, its logged rows and run id bounds.
    runs : list of str
        The runs it held, as far as the store can tell: the runs-table run ids within
        the file's run id bounds (for a file of the runs table itself: the run ids
        within them that have rows in the other tables but no runs row any more).
    """

    problem: FileProblem
    runs: list[str] = field(default_factory=list)

    def describe(self) -> str:
        p = self.problem
        rows = "its rows" if p.rows is None else f"{p.rows} row(s)"
        if p.table == "runs":
            who = (f"run(s) {', '.join(self.runs)} lost their runs row" if self.runs
                   else f"{p.runs} lost their runs row(s)")
            return (f"removed {p.table}/{p.path} from table runs ({p.problem}): {who} ({rows}); their rows in "
                    f"the other tables go at the next vacuum")
        who = f"run(s) {', '.join(self.runs)}" if self.runs else p.runs
        return f"removed {p.table}/{p.path} from table {p.table} ({p.problem}): {who} lost {rows} of {p.table}"

    def as_dict(self) -> dict:
        return {**self.problem.as_dict(), "runs": self.runs}


@dataclass
class CheckReport:
    """What :func:`check_store` found (and, with ``repair``, did)."""

    root: str
    tables: int = 0
    files: int = 0
    problems: list[FileProblem] = field(default_factory=list)
    losses: list[Loss] = field(default_factory=list)
    #: Problems a repair cannot mend (a table whose log cannot be read, a remove that did not take).
    unrepaired: list[str] = field(default_factory=list)

    @property
    def clean(self) -> bool:
        return not self.problems and not self.unrepaired

    @property
    def repaired(self) -> bool:
        """Every problem found was removed from its table."""
        return not self.unrepaired and len(self.losses) == len(self.problems)


def check_store(store: Store, *, repair: bool = False) -> CheckReport:
    """Check every data file each table of ``store`` names (see the module's text);
    with ``repair``, remove the damaged ones from their tables.

    Returns
    -------
    CheckReport
    """
    deltalake = deltalake_module()
    report = CheckReport(root=store.root)
    for table in store.existing_tables():
        try:
            dt = store.delta_table(table)
        except (OSError, deltalake.exceptions.DeltaError) as exc:
            report.unrepaired.append(f"table {table}: its log cannot be read ({_first_line(exc)})")
            continue
        if dt is None:
            continue
        report.tables += 1
        entries = store.logged_files(table, dt)
        report.files += len(entries)
        report.problems += [p for p in (store.probe_file(table, e) for e in entries) if p is not None]
    if repair and report.problems:
        by_table: dict[str, list[FileProblem]] = {}
        for problem in report.problems:
            by_table.setdefault(problem.table, []).append(problem)
        removed = {table: _remove(store, table, problems, report) for table, problems in by_table.items()}
        known = _run_ids(store)
        rowed = _rowed_run_ids(store) if removed.get("runs") else set()
        for table, problems in removed.items():
            for problem in problems:
                candidates = rowed - known if table == "runs" else known
                report.losses.append(Loss(problem=problem, runs=_within(candidates, problem)))
    return report


def _remove(store: Store, table: str, problems: list[FileProblem], report: CheckReport) -> list[FileProblem]:
    """Remove the problems' files from ``table`` in one transaction (again from the
    newer version when it loses a race); those that are no longer in the table after."""
    deltalake = deltalake_module()
    for attempt in range(COMMIT_ATTEMPTS):
        dt = store.delta_table(table)
        listed = {e["path"] for e in store.logged_files(table, dt)}
        pending = [p for p in problems if p.path in listed]
        if not pending:
            break
        now_ms = int(time.time() * 1000)
        actions = [deltalake.transaction.RemoveAction(p.path, True, now_ms) for p in pending]
        try:
            dt.create_write_transaction(actions, mode="append", schema=dt.schema(), **commit_options())
            break
        except deltalake.exceptions.CommitFailedError:
            time.sleep(random.uniform(0.01, 0.1) * min(attempt + 1, 8))
    listed = {e["path"] for e in store.logged_files(table)}
    for problem in problems:
        if problem.path in listed:
            report.unrepaired.append(f"{table}/{problem.path} ({problem.problem}) is still in table {table}: "
                                     f"the remove did not take")
    return [p for p in problems if p.path not in listed]


def _run_ids(store: Store) -> set[str]:
    """The runs table's run ids (empty when it cannot be read)."""
    try:
        return set(store.scan("runs", columns=["run_id"]).column("run_id").to_pylist())
    except Exception as exc:  # a report, not a reader: say what is known
        log.warning("the runs table of %s cannot be read to name the runs: %s", store.root, _first_line(exc))
        return set()


def _rowed_run_ids(store: Store) -> set[str]:
    """The run ids that have rows in the tables other than ``runs`` (read from their
    ``run_id`` columns; a table that cannot be read is left out, with a warning)."""
    out: set[str] = set()
    for table in store.existing_tables():
        if table == "runs":
            continue
        try:
            ids = store.scan(table, columns=["run_id"]).column("run_id")
        except Exception as exc:  # a report, not a reader: say what is known
            log.warning("table %s of %s cannot be read to name the runs: %s", table, store.root, _first_line(exc))
            continue
        out.update(i for i in ids.cast(pa.string()).unique().to_pylist() if i is not None)
    return out


def _within(ids: set[str], problem: FileProblem) -> list[str]:
    if problem.first_run is None or problem.last_run is None:
        return []
    return sorted(i for i in ids if problem.first_run <= i <= problem.last_run)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def format_report(report: CheckReport, *, repair: bool) -> list[str]:
    """The report as lines: one per problem (or per repair), then a summary."""
    lines = []
    if repair:
        lines += [loss.describe() for loss in report.losses]
    else:
        lines += [f"damaged: {p.describe()}" for p in report.problems]
    lines += [f"not repaired: {text}" if repair else f"damaged: {text}" for text in report.unrepaired]
    summary = f"check of {report.root}: {report.files} file(s) in {report.tables} table(s)"
    if report.clean:
        lines.append(f"{summary}: clean")
    elif repair and report.repaired:
        lines.append(f"{summary}: {len(report.problems)} damaged, removed from their tables (the files stay "
                     f"until a vacuum removes them)")
    elif repair:
        lines.append(f"{summary}: {len(report.unrepaired)} problem(s) not repaired")
    else:
        lines.append(f"{summary}: {len(report.problems) + len(report.unrepaired)} damaged; "
                     f"python -m pipeline.store check {report.root} --repair removes them from their tables")
    return lines


__all__ = ["check_store", "CheckReport", "Loss", "format_report"]
