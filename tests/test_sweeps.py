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
import pyarrow.dataset as ds

from tests.conftest import ROOT, run_cli


def check_store_whole(root: Path) -> pd.DataFrame:
    """Every run in the runs table has all of its tables, whole, exactly once."""
    runs = ds.dataset(root / "runs", format="parquet").to_table().to_pandas()
    assert runs["run_id"].is_unique
    for table in ("ledger", "totals", "states"):
        frame = ds.dataset(root / table, format="parquet").to_table(columns=["run_id"]).to_pandas()
        counts = frame["run_id"].astype(str).value_counts()
        for _, run in runs.iterrows():
            assert (root / table / f"{run.run_id}.parquet").is_file()
            if table == "ledger":
                assert counts[run.run_id] == run.samples * 4  # SMD: four primitives
            if table == "totals":
                assert counts[run.run_id] == 4
    return runs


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
    assert f"16 runs in {store}" in proc.stdout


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


def test_runs_killed_at_random_points_leave_no_partial_run(tmp_path):
    """SIGKILL runs at random moments (start-up, simulation, each table's write): the
    store always reads, and every run in it is whole."""
    store = tmp_path / "store"
    rng = random.Random(1994)
    args = [sys.executable, "-m", "pipeline", "system=smd", "sim.samples=400001", "recording=off",
            f"store.root={store}"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    # Time one complete run to aim the kills inside it.
    t0 = time.perf_counter()
    subprocess.run(args, cwd=tmp_path, env=env, check=True, capture_output=True, timeout=300)
    full = time.perf_counter() - t0
    killed = 0
    deadline = time.monotonic() + 60
    for _ in range(8):
        if time.monotonic() > deadline:
            break
        proc = subprocess.Popen(args, cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(rng.uniform(0.3 * full, 1.0 * full))
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            killed += 1
        proc.wait(timeout=60)
        check_store_whole(store)
        visible = [p for p in store.rglob("*.parquet") if not p.name.startswith(".")]
        run_ids = set(pd.read_parquet(store / "runs")["run_id"])
        # Orphan table files (a run killed before its runs row) are invisible to loaders
        # that start from the runs table; no visible file is half-written.
        for path in visible:
            ds.dataset(path, format="parquet").count_rows()
        assert run_ids
    assert killed >= 1
