"""Helpers of the Delta store tests (tests/store/test_store_delta.py, tests/store/test_store_s3.py):
CLI processes with their output in files, parsing of what the CLI prints, and the
store-wide checks (every run complete and once, no file or row the log does not need)."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
import urllib.parse
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
PY = sys.executable

#: What a single run prints first (pipeline.cli.app.format_summary).
RUN_LINE = re.compile(r"^run (\S+)  system=", re.M)
#: What each job of a multirun prints.
JOB_LINE = re.compile(r"^job (\d+)\b[^\n]*?: run (\S+) status=(\S+)", re.M)
#: The summary line at the end of a multirun.
SWEEP_LINE = re.compile(r"^sweep (\S+): (\d+) runs in ", re.M)
#: The summary line of a batch.
BATCH_LINE = re.compile(r"^batch (\S+): (\d+) points of ", re.M)

#: What stderr shows when a process aborts at exit after reading through delta-rs's
#: pyarrow engine (``terminate called without an active exception``, exit status 134,
#: after its results are printed; delta-rs #2184). The store reads the data files the
#: log lists with pyarrow directly to avoid it; the store tests check no CLI does.
ABORT_TEXT = "terminate called"


def cli_env(extra: dict | None = None, *, drop: tuple[str, ...] = ()) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
           "HYDRA_FULL_ERROR": "0", "PYTHONUNBUFFERED": "1"}
    for name in drop:
        env.pop(name, None)
    env.update(extra or {})
    return env


@dataclass
class Proc:
    """A CLI process whose stdout and stderr go to files (no pipe can fill up)."""

    args: list[str]
    popen: subprocess.Popen
    out_path: Path
    err_path: Path
    started: float = field(default_factory=time.monotonic)
    _rc: int | None = None

    def wait(self, timeout: float = 300) -> int:
        if self._rc is None:
            try:
                self._rc = self.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.kill()
                raise AssertionError(
                    f"timed out after {timeout} s: {' '.join(self.args)}\n{self.stderr[-3000:]}") from None
        return self._rc

    def kill(self) -> None:
        """SIGKILL the process and everything it started (its own session)."""
        try:
            os.killpg(self.popen.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self._rc = self.popen.wait()

    @property
    def stdout(self) -> str:
        return self.out_path.read_text(errors="replace")

    @property
    def stderr(self) -> str:
        return self.err_path.read_text(errors="replace")

    def describe(self) -> str:
        return (f"$ {' '.join(self.args)}\nexit {self._rc}\n--- stdout ---\n{self.stdout[-3000:]}"
                f"\n--- stderr ---\n{self.stderr[-3000:]}")


_COUNTER = [0]


def start(module: str, args: list[str], *, cwd: Path, logs: Path, env: dict | None = None) -> Proc:
    """Start ``python -m module args`` in its own session (so a kill takes its children)."""
    logs.mkdir(parents=True, exist_ok=True)
    _COUNTER[0] += 1
    stem = f"{_COUNTER[0]:04d}-{module.replace('.', '_')}"
    out_path, err_path = logs / f"{stem}.out", logs / f"{stem}.err"
    full = [PY, "-m", module, *args]
    with open(out_path, "w") as out, open(err_path, "w") as err:
        popen = subprocess.Popen(full, cwd=cwd, env=env or cli_env(), stdout=out, stderr=err,
                                 stdin=subprocess.DEVNULL, start_new_session=True)
    return Proc(args=[module, *args], popen=popen, out_path=out_path, err_path=err_path)


def start_script(script: Path, args: list[str], *, cwd: Path, logs: Path, env: dict | None = None) -> Proc:
    """Start ``python SCRIPT ARGS`` (the repository on its path) in its own session."""
    logs.mkdir(parents=True, exist_ok=True)
    _COUNTER[0] += 1
    stem = f"{_COUNTER[0]:04d}-{script.stem}"
    out_path, err_path = logs / f"{stem}.out", logs / f"{stem}.err"
    with open(out_path, "w") as out, open(err_path, "w") as err:
        popen = subprocess.Popen([PY, str(script), *args], cwd=cwd, env=env or cli_env({"PYTHONPATH": str(REPO)}),
                                 stdout=out, stderr=err, stdin=subprocess.DEVNULL, start_new_session=True)
    return Proc(args=[str(script), *args], popen=popen, out_path=out_path, err_path=err_path)


def run(module: str, args: list[str], *, cwd: Path, logs: Path, env: dict | None = None,
        timeout: float = 300) -> Proc:
    proc = start(module, args, cwd=cwd, logs=logs, env=env)
    proc.wait(timeout)
    return proc


def run_all(commands: list[tuple[str, list[str]]], *, cwd: Path, logs: Path, env: dict | None = None,
            parallel: int = 2, timeout: float = 300) -> list[Proc]:
    """Run commands, ``parallel`` at a time; the finished processes in the given order."""
    pending = list(enumerate(commands))
    running: list[tuple[int, Proc]] = []
    done: dict[int, Proc] = {}
    while pending or running:
        while pending and len(running) < parallel:
            i, (module, args) = pending.pop(0)
            running.append((i, start(module, args, cwd=cwd, logs=logs, env=env)))
        time.sleep(0.05)
        for item in list(running):
            i, proc = item
            if proc.popen.poll() is not None:
                proc.wait()
                done[i] = proc
                running.remove(item)
            elif time.monotonic() - proc.started > timeout:
                proc.kill()
                raise AssertionError(f"timed out: {proc.describe()}")
    return [done[i] for i in range(len(commands))]


# --------------------------------------------------------------------- store checks
def _frame(root, table: str, columns: list[str], storage_options=None):
    from pipeline.io.store import Store

    return Store(root, storage_options=storage_options).scan(table, columns=columns).to_pandas()


def completeness_problems(root, *, storage_options=None) -> list[str]:
    """What is wrong with the runs the store shows: a run twice, or a run whose ledger,
    totals or states rows are missing, incomplete or repeated.

    A run's primitives are its totals rows (one each); its ledger has ``samples`` rows per
    primitive, its states ``samples`` rows per channel, each (sample, primitive/channel)
    once.
    """
    problems: list[str] = []
    runs = _frame(root, "runs", ["run_id", "samples"], storage_options)
    if runs["run_id"].duplicated().any():
        problems.append(f"runs twice: {sorted(runs.loc[runs['run_id'].duplicated(), 'run_id'])}")
    samples = dict(zip(runs["run_id"], runs["samples"]))
    totals = _frame(root, "totals", ["run_id", "primitive"], storage_options)
    ledger = _frame(root, "ledger", ["run_id", "sample", "primitive"], storage_options)
    states = _frame(root, "states", ["run_id", "sample", "channel"], storage_options)
    for frame, name in ((totals, "totals"), (ledger, "ledger"), (states, "states")):
        frame["run_id"] = frame["run_id"].astype(str)
    n_prim = totals.groupby("run_id").size().to_dict()
    prim_dup = totals.duplicated(["run_id", "primitive"])
    if prim_dup.any():
        problems.append(f"totals rows repeated for runs {sorted(set(totals.loc[prim_dup, 'run_id']))}")
    led_rows = ledger.groupby("run_id").size().to_dict()
    led_prims = ledger.groupby("run_id")["primitive"].nunique().to_dict()
    led_dup = ledger.duplicated(["run_id", "sample", "primitive"])
    if led_dup.any():
        problems.append(f"ledger rows repeated for runs {sorted(set(ledger.loc[led_dup, 'run_id']))}")
    st_rows = states.groupby("run_id").size().to_dict()
    st_chan = states.groupby("run_id")["channel"].nunique().to_dict()
    st_dup = states.duplicated(["run_id", "sample", "channel"])
    if st_dup.any():
        problems.append(f"states rows repeated for runs {sorted(set(states.loc[st_dup, 'run_id']))}")
    for run_id, n in samples.items():
        p = n_prim.get(run_id, 0)
        if p == 0:
            problems.append(f"run {run_id}: no totals rows")
            continue
        if led_prims.get(run_id, 0) != p or led_rows.get(run_id, 0) != n * p:
            problems.append(f"run {run_id}: ledger has {led_rows.get(run_id, 0)} rows of "
                            f"{led_prims.get(run_id, 0)} primitives, expected {n} x {p}")
        c = st_chan.get(run_id, 0)
        if c == 0 or st_rows.get(run_id, 0) != n * c:
            problems.append(f"run {run_id}: states has {st_rows.get(run_id, 0)} rows of {c} channels, "
                            f"expected {n} per channel")
    return problems


def table_folders(root: Path) -> list[str]:
    """The table folders under a local root (every folder with a Delta log)."""
    return sorted(p.name for p in Path(root).iterdir() if (p / "_delta_log").is_dir())


def referenced_files(root: Path, table: str) -> set[str]:
    """Base names of the data files the table's current version references."""
    import deltalake

    dt = deltalake.DeltaTable(str(Path(root) / table))
    return {os.path.basename(urllib.parse.unquote(uri)) for uri in dt.file_uris()}


def unreferenced_files(root: Path) -> dict[str, list[str]]:
    """Per table folder: entries on disk (outside ``_delta_log``) that the log does not
    reference, and referenced files that are missing on disk (``<table> missing``)."""
    out: dict[str, list[str]] = {}
    for table in table_folders(root):
        on_disk = {name for name in os.listdir(Path(root) / table) if name != "_delta_log"}
        referenced = referenced_files(root, table)
        if on_disk - referenced:
            out[table] = sorted(on_disk - referenced)
        if referenced - on_disk:
            out[f"{table} missing"] = sorted(referenced - on_disk)
    return out


def orphan_rows(root, *, storage_options=None) -> dict[str, list[str]]:
    """Per table: run ids with rows there but no runs row."""
    import pyarrow.compute as pc

    from pipeline.io.store import Store

    store = Store(root, storage_options=storage_options)
    known = set(store.scan("runs", columns=["run_id"]).column("run_id").to_pylist())
    out = {}
    for table in store.existing_tables():
        if table == "runs":
            continue
        ids = pc.unique(store.scan(table, columns=["run_id"]).column("run_id").cast("string")).to_pylist()
        stray = sorted(set(ids) - known)
        if stray:
            out[table] = stray
    return out


def stray_recordings(root: Path) -> list[str]:
    """Files under recordings/ that are not the recording of a run the store has."""
    from pipeline.io.store import Store

    folder = Path(root) / "recordings"
    if not folder.is_dir():
        return []
    known = set(Store(root).scan("runs", columns=["run_id"]).column("run_id").to_pylist())
    return sorted(p.name for p in folder.iterdir() if p.name.removesuffix(".rrd") not in known
                  or not p.name.endswith(".rrd"))


def snapshot(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` with its bytes (empty when root is missing)."""
    root = Path(root)
    if not root.exists():
        return {}
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def one_error_line(proc: Proc) -> str:
    """The single line a refused command prints on stderr (asserts there is exactly one)."""
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, f"expected one line on stderr:\n{proc.describe()}"
    return lines[0]
