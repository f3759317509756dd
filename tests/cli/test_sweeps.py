"""Multirun sweeps: the joblib launcher, one store, many writers, killed writers."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pytest

from analysis.loaders import load_ledger, load_runs, load_states, load_totals
from pipeline.io.store import Store
from tests.conftest import run_cli


def check_store_whole(root: Path) -> pd.DataFrame:
    """Every run in the runs table has all of its tables, whole, exactly once (read
    through the loaders, which start from the runs table)."""
    runs = load_runs(root)
    assert runs["run_id"].is_unique
    for table, load in (("ledger", load_ledger), ("totals", load_totals), ("states", load_states)):
        frame = load(root, columns=["run_id"])
        counts = frame["run_id"].astype(str).value_counts()
        assert set(counts.index) == set(runs["run_id"]), table
        for _, run in runs.iterrows():
            if table == "ledger":
                assert counts[run.run_id] == run.samples * 4  # SMD: four primitives
            if table == "totals":
                assert counts[run.run_id] == 4
            if table == "states":
                assert counts[run.run_id] == run.samples * 3  # position, velocity, force
    return runs


def unreferenced_files(root: Path) -> list[str]:
    """Files in the table folders that no table's log references."""
    store = Store(root)
    extra = []
    for table in store.existing_tables():
        held = {a["path"] for a in pa.table(store.delta_table(table).get_add_actions(flatten=True)).to_pylist()}
        extra += [f"{table}/{p.name}" for p in (root / table).iterdir() if p.is_file() and p.name not in held]
    return extra


@pytest.mark.slow
def test_sixteen_job_joblib_multirun_into_one_store(tmp_path):
    store = tmp_path / "store"
    zetas = ",".join(f"{0.1 * i:.1f}" for i in range(16))
    proc = run_cli(["-m", "system=smd", f"system.zeta={zetas}", "sim.samples=51", "recording=off",
                    "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", f"store.root={store}"], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    runs = check_store_whole(store)
    assert len(runs) == 16 and runs["sweep_id"].nunique() == 1
    assert sorted(runs["zeta"].round(6)) == [round(0.1 * i, 6) for i in range(16)]
    assert sorted(runs["job_num"]) == list(range(16))
    assert sorted(runs["system.zeta"].round(6)) == [round(0.1 * i, 6) for i in range(16)]
    assert f"16 runs in {store}" in proc.stdout
    # The sixteen jobs' commits were compacted when the multirun ended.
    for table in ("runs", "ledger", "totals", "states"):
        assert pa.table(Store(store).delta_table(table).get_add_actions()).num_rows == 1, table


def test_experiment_sweep_params_are_validated_before_any_job(tmp_path):
    proc = run_cli(["-m", "+experiment=zeta_sweep", "system.mass=-1", f"store.root={tmp_path / 's'}"], cwd=tmp_path)
    assert proc.returncode == 2 and "system.mass must be positive" in proc.stderr
    assert not (tmp_path / "s").exists()


def test_two_identical_runs_at_once_are_both_kept(tmp_path):
    store = tmp_path / "store"
    args = [sys.executable, "-m", "pipeline", "system=smd", "recording=off", f"store.root={store}"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    procs = [subprocess.Popen(args, cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
             for _ in range(3)]
    assert all(p.wait(timeout=120) == 0 for p in procs)
    runs = check_store_whole(store)
    assert len(runs) == 3 and runs["config_json"].nunique() == 1


@pytest.mark.slow
def test_runs_killed_at_random_points_leave_no_partial_run(tmp_path):
    """SIGKILL runs at random moments (start-up, simulation, each table's write): the
    store always reads, and every run in it is whole."""
    store = tmp_path / "store"
    rng = random.Random(1994)
    args = [sys.executable, "-m", "pipeline", "system=smd", "sim.samples=400001", "recording=off",
            f"store.root={store}"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    # Time one complete run to aim the kills inside it. That first run may be slowed by the
    # store's creation or by a neighbouring test's load, so a run that ends before its kill
    # re-aims the next kills inside the time it took.
    t0 = time.perf_counter()
    subprocess.run(args, cwd=tmp_path, env=env, check=True, capture_output=True, timeout=300)
    full = time.perf_counter() - t0
    killed = 0
    deadline = time.monotonic() + 60
    for _ in range(8):
        if time.monotonic() > deadline:
            break
        t0 = time.perf_counter()
        proc = subprocess.Popen(args, cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            _, stderr = proc.communicate(timeout=rng.uniform(0.3 * full, 1.0 * full))
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGKILL)
            proc.communicate(timeout=60)
            killed += 1
        else:
            # A run after a killed one must succeed: what a kill leaves blocks nobody.
            assert proc.returncode == 0, stderr.decode()[-2000:]
            full = time.perf_counter() - t0
        whole = check_store_whole(store)
        run_ids = set(whole["run_id"])
        # Every table reads through its log (no file a log holds is half-written); a run
        # killed before its runs row leaves rows no loader reads, and files no log holds.
        for table in ("runs", "ledger", "totals", "states", "allocation"):
            Store(store).scan(table, columns=["run_id"])
        assert run_ids
    # A vacuum removes what the killed runs left: their committed rows and their files.
    Store(store).vacuum(retention_hours=0)
    assert unreferenced_files(store) == []
    for table in ("ledger", "totals", "states", "allocation"):
        ids = set(Store(store).scan(table, columns=["run_id"]).column("run_id").cast(pa.string()).to_pylist())
        assert ids == run_ids, table
    assert set(check_store_whole(store)["run_id"]) == run_ids
    assert killed >= 1
