"""The Delta Lake store under load: writers, multiruns, compaction, vacuum and readers
all at once, and writers killed at random moments (split from test_store_delta.py so
that ``make test`` can run the two modules on different cores)."""

from __future__ import annotations

import json
import os
import random
import textwrap
import threading
import time
from pathlib import Path

import pytest

from tests.conftest_store import (
    BATCH_LINE,
    JOB_LINE,
    RUN_LINE,
    SWEEP_LINE,
    completeness_problems,
    orphan_rows,
    run_all,
    start,
    start_script,
    stray_recordings,
    unreferenced_files,
)

SMD = ["system=smd", "sim.samples=101", "recording=off"]


def _runs(root, **kw):
    from analysis.loaders import load_runs

    return load_runs(root, **kw)


# --------------------------------------------------------------------- 1. concurrency
READER = textwrap.dedent('''
    """Read the store in a loop until the stop file appears; write what was seen to OUT."""
    import json, os, sys, time, traceback
    from analysis.loaders import StoreMissingError, load_ledger, load_runs

    root, stop, out = sys.argv[1:4]
    stats = {"reads": 0, "errors": [], "violations": [], "max_runs": 0}
    while True:
        last = os.path.exists(stop)
        try:
            runs = load_runs(root)
            ledger = load_ledger(root, columns=["run_id", "sample", "primitive"])
            after = load_runs(root, columns=["run_id", "samples"])
        except StoreMissingError:
            if stats["reads"]:
                stats["errors"].append("the store went missing: " + traceback.format_exc())
        except Exception:
            stats["errors"].append(traceback.format_exc())
        else:
            stats["reads"] += 1
            stats["max_runs"] = max(stats["max_runs"], len(runs))
            if runs["run_id"].duplicated().any():
                stats["violations"].append(f"runs listed twice: {runs.loc[runs['run_id'].duplicated(), 'run_id'].tolist()}")
            ledger["run_id"] = ledger["run_id"].astype(str)
            samples = dict(zip(after["run_id"], after["samples"]))
            seen = set(ledger["run_id"])
            missing = set(runs["run_id"]) - seen
            if missing:
                stats["violations"].append(f"runs without ledger rows: {sorted(missing)}")
            unknown = seen - set(samples)
            if unknown:
                stats["violations"].append(f"ledger rows of runs the runs table lacks: {sorted(unknown)}")
            if ledger.duplicated(["run_id", "sample", "primitive"]).any():
                stats["violations"].append("ledger rows repeated")
            rows = ledger.groupby("run_id").size()
            prims = ledger.groupby("run_id")["primitive"].nunique()
            for run_id, n in rows.items():
                if run_id in samples and n != samples[run_id] * prims[run_id]:
                    stats["violations"].append(f"run {run_id}: {n} ledger rows, expected {samples[run_id]} x {prims[run_id]}")
        if last:
            break
        time.sleep(0.1)
    with open(out, "w") as f:
        json.dump(stats, f)
    sys.exit(1 if stats["errors"] or stats["violations"] else 0)
''')

MAINTAINER = textwrap.dedent('''
    """Run `python -m pipeline.store VERB ROOT` (its main, in this process) in a loop until
    the stop file appears; write the exit statuses and errors to OUT."""
    import contextlib, io, json, os, sys, time, traceback
    from pipeline.cli.catalog import main

    verb, root, stop, out = sys.argv[1:5]
    stats = {"ok": 0, "not_yet": 0, "failures": []}
    while True:
        last = os.path.exists(stop)
        err = io.StringIO()
        try:
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
                status = main([verb, root])
        except BaseException:
            stats["failures"].append(traceback.format_exc())
        else:
            if status == 0:
                stats["ok"] += 1
            elif status == 2 and not stats["ok"] and "not a results store" in err.getvalue():
                stats["not_yet"] += 1  # before the first writer made the tables
            else:
                stats["failures"].append(f"exit {status}: {err.getvalue()}")
        if last:
            break
        time.sleep(0.3)
    with open(out, "w") as f:
        json.dump(stats, f)
    sys.exit(1 if stats["failures"] else 0)
''')


@pytest.mark.slow
def test_concurrent_writers_multiruns_maintenance_and_readers(tmp_path):
    from analysis.loaders import load_runs

    root = tmp_path / "store"
    s = str(root)
    logs = tmp_path / "logs"
    stop = tmp_path / "stop"
    (tmp_path / "reader.py").write_text(READER)
    (tmp_path / "maintainer.py").write_text(MAINTAINER)
    helpers = {
        "reader": start_script(tmp_path / "reader.py", [s, str(stop), str(tmp_path / "reader.json")],
                               cwd=tmp_path, logs=logs),
        "compact": start_script(tmp_path / "maintainer.py", ["compact", s, str(stop), str(tmp_path / "compact.json")],
                                cwd=tmp_path, logs=logs),
        "vacuum": start_script(tmp_path / "maintainer.py", ["vacuum", s, str(stop), str(tmp_path / "vacuum.json")],
                               cwd=tmp_path, logs=logs),
    }
    h = tmp_path / "h"
    singles = [start("pipeline", [*SMD, f"controller.r={r}", f"store.root={s}", f"hydra.run.dir={h}/s{r}"],
                     cwd=tmp_path, logs=logs) for r in (0.5, 2, 3, 4, 5)]
    # A system with other config keys: its first commit adds columns while the others append.
    singles.append(start("pipeline", ["system=chain", "sim.samples=101", "recording=off", f"store.root={s}",
                                      f"hydra.run.dir={h}/chain"], cwd=tmp_path, logs=logs))
    batches = {zetas: start("pipeline", [*SMD, "batch.parameter=system.zeta", f"batch.values=[{zetas}]",
                                         f"store.root={s}", f"hydra.run.dir={h}/b{i}"], cwd=tmp_path, logs=logs)
               for i, zetas in enumerate(("0.05,0.25,0.45,0.65", "0.1,0.2,0.3,0.4"))}
    multiruns = {}
    for k, zeta in enumerate((0.2, 0.4, 0.6, 0.8)):
        extra = ["sweep_id=given-sweep-id"] if k == 3 else []
        multiruns[zeta] = start("pipeline", ["-m", *SMD, "controller.r=0.1,1,10", f"system.zeta={zeta}", *extra,
                                             f"store.root={s}", f"hydra.sweep.dir={h}/m{k}"], cwd=tmp_path, logs=logs)
    writers = [*singles, *batches.values(), *multiruns.values()]
    try:
        failed = [p for p in writers if p.wait(timeout=420) != 0]
    finally:
        stop.write_text("")
    for proc in helpers.values():
        proc.wait(timeout=120)
    assert not failed, "\n\n".join(p.describe() for p in failed)
    assert not [p for p in writers if "Traceback" in p.stderr]
    reader = json.loads((tmp_path / "reader.json").read_text())
    assert reader["errors"] == [] and reader["violations"] == [], reader
    assert reader["reads"] >= 3, reader
    for verb in ("compact", "vacuum"):
        stats = json.loads((tmp_path / f"{verb}.json").read_text())
        assert stats["failures"] == [] and stats["ok"] >= 1, (verb, stats)
    for name, proc in helpers.items():
        assert proc.wait() == 0, proc.describe()

    runs = load_runs(root)
    assert not runs["run_id"].duplicated().any(), runs["run_id"][runs["run_id"].duplicated()]
    expected: set[str] = set()
    for proc in singles:
        (run_id,) = RUN_LINE.findall(proc.stdout)
        expected.add(run_id)
    for zetas, proc in batches.items():
        ((batch_id, points),) = BATCH_LINE.findall(proc.stdout)
        points_rows = runs[runs["batch_id"] == batch_id]
        assert int(points) == len(points_rows) == 4
        assert sorted(points_rows["system.zeta"]) == sorted(float(z) for z in zetas.split(","))
        expected |= set(points_rows["run_id"])
    for zeta, proc in multiruns.items():
        jobs = {run_id for _, run_id, _ in JOB_LINE.findall(proc.stdout)}
        ((sweep_id, count),) = SWEEP_LINE.findall(proc.stdout)
        assert int(count) == len(jobs) == 3, proc.describe()
        if zeta == 0.8:
            assert sweep_id == "given-sweep-id"
        swept = load_runs(root, sweep_id=sweep_id)
        assert set(swept["run_id"]) == jobs
        assert sorted(swept["controller.r"]) == [0.1, 1.0, 10.0] and (swept["system.zeta"] == zeta).all()
        expected |= jobs
    assert set(runs["run_id"]) == expected and len(runs) == 6 + 8 + 12
    # Config columns survived the concurrent schema changes.
    smd, chain = runs[runs["system"] == "smd"], runs[runs["system"] == "chain"]
    assert len(chain) == 1 and chain["system.end_damping"].notna().all() and chain["system.masses"].notna().all()
    assert smd["system.mass"].notna().all() and smd["controller.r"].notna().all()
    assert smd["system.mass"].notna().sum() == 25
    assert completeness_problems(root) == []
    assert orphan_rows(root) == {}



# --------------------------------------------------------------------- 3. killed runs
def _new_files(root: Path, seen: set[str], *, tables_only: bool = False) -> set[str]:
    found = set()
    if root.is_dir():
        for folder in root.iterdir():
            if folder.is_dir() and not (tables_only and folder.name == "recordings"):
                found |= {f"{folder.name}/{name}" for name in os.listdir(folder) if name != "_delta_log"}
    return found - seen


def _kill_lane(kind: str, args: list[str], root: Path, *, tmp: Path, rng: random.Random,
               plan: list[tuple[str, float, float]]) -> list[str]:
    """Start the command once per ``plan`` entry ``(trigger, low, high)`` and SIGKILL it
    (its whole session) a random time in [low, high] s after the trigger: ``start`` (the
    process starts), ``file`` (a first new file appears, a recording's included) or
    ``table`` (a first new file appears in a table folder). Returns what happened."""
    notes = []
    for attempt, (trigger_kind, low, high) in enumerate(plan):
        seen = _new_files(root, set())
        delay = rng.uniform(low, high)
        proc = start("pipeline", [*args, f"hydra.run.dir={tmp}/h/{kind}{attempt}",
                                  f"hydra.sweep.dir={tmp}/h/{kind}{attempt}m"], cwd=tmp, logs=tmp / "logs" / kind)
        t0 = time.monotonic()
        trigger = t0 if trigger_kind == "start" else None
        while proc.popen.poll() is None:
            now = time.monotonic()
            if trigger is None and _new_files(root, seen, tables_only=trigger_kind == "table"):
                trigger = now
            if trigger is not None and now - trigger >= delay:
                proc.kill()
                break
            if now - t0 > 240:
                proc.kill()
                raise AssertionError(f"{kind} still running after 240 s: {proc.describe()}")
            time.sleep(0.005)
        status = proc.wait()
        notes.append(f"{kind} #{attempt} (kill {delay:.2f} s after {trigger_kind}): exit {status} "
                     f"after {time.monotonic() - t0:.1f} s")
        assert status in (0, -9), proc.describe()
    return notes


@pytest.mark.slow
def test_killed_runs_leave_no_partial_run_and_vacuum_leaves_no_orphan(tmp_path):
    from analysis.loaders import load_ledger, load_runs

    rng = random.Random(20261216)
    lanes = {
        # The default BPE run with its recording (the slowest single run): killed while
        # its recording is written, while its tables are, and at a random moment.
        "bpe": ([], [("file", 0.0, 1.0), ("table", 0.0, 1.0), ("start", 2.0, 12.0)]),
        "multirun": (["-m", "system=smd", "sim.samples=4001", "recording=off", "controller.r=0.1,1,10"],
                     [("table", 0.0, 4.0), ("table", 0.0, 4.0), ("start", 2.0, 14.0)]),
        "batch": (["system=smd", "sim.samples=2001", "recording=off", "batch.parameter=system.zeta",
                   "batch.linspace=[0,1,30]"], [("table", 0.0, 1.5), ("table", 0.0, 1.5), ("start", 2.0, 12.0)]),
    }
    roots = {kind: tmp_path / f"store-{kind}" for kind in lanes}
    notes: dict[str, list[str]] = {}
    errors: list[BaseException] = []
    seeds = {kind: rng.random() for kind in lanes}

    def lane(kind: str) -> None:
        try:
            args, plan = lanes[kind]
            notes[kind] = _kill_lane(kind, [*args, f"store.root={roots[kind]}"], roots[kind], tmp=tmp_path,
                                     rng=random.Random(seeds[kind]), plan=plan)
        except BaseException as exc:  # reported below
            errors.append(exc)

    threads = [threading.Thread(target=lane, args=(kind,)) for kind in lanes]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        raise errors[0]
    report = "\n".join(n for kind in lanes for n in notes[kind])

    before = {}
    for kind, root in roots.items():
        assert (root / "runs" / "_delta_log").is_dir(), f"{kind}: nothing was written\n{report}"
        # No partial run is visible: every run the runs table shows is whole.
        assert completeness_problems(root) == [], f"{kind}\n{report}"
        runs = load_runs(root)
        ledger = load_ledger(root)
        assert set(ledger["run_id"].astype(str)) == set(runs["run_id"]), kind
        before[kind] = (unreferenced_files(root), orphan_rows(root), stray_recordings(root), len(runs))

    vacuums = run_all([("pipeline.store", ["vacuum", str(root), "--retention-hours", "0", "--json"])
                       for root in roots.values()], cwd=tmp_path, logs=tmp_path / "logs", parallel=3)
    for (kind, root), proc in zip(roots.items(), vacuums):
        assert proc.wait() == 0, proc.describe()
        assert unreferenced_files(root) == {}, f"{kind}: files the log does not reference\n{report}\n{before[kind]}"
        assert orphan_rows(root) == {}, f"{kind}: rows of runs without a runs row\n{report}\n{before[kind]}"
        assert stray_recordings(root) == [], kind
        assert completeness_problems(root) == [], kind
        assert len(load_runs(root)) == before[kind][3], f"{kind}: vacuum removed runs"
    print(report)
    print({kind: before[kind][:3] for kind in lanes})
