"""Reading the runs table of a store with 10,000 runs, with and without filters
(make bench). The benchmark generates the store: one small SMD run copied under 10,000
run ids (runs and ledger files each), in 10 sweeps with zeta varied. Printed: times
(absolute) of reading the whole runs table, one sweep, and a parameter filter."""

from __future__ import annotations

import os
import time

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from analysis import load_runs
from pipeline.io.tables import result_tables
from pipeline.io.schema import SCHEMA_VERSION
from pipeline.io.store import Store
from pipeline.study.build import build_study
from pipeline.study.result import execute_study
from tests.conftest import smd_config
from tests.benchmarks.timing import best_of

N_RUNS = 10_000


def _make_store(root):
    result = execute_study(build_study(smd_config(sim__samples=51)))
    store = Store(root)
    store.ensure()
    base = result_tables(result, run_id="template", meta={"schema_version": SCHEMA_VERSION})
    runs, ledger = base["runs"], base["ledger"]
    for table in ("runs", "ledger"):
        (root / table).mkdir(exist_ok=True)
    rng = np.random.default_rng(0)
    for k in range(N_RUNS):
        run_id = f"r{k:05d}"
        row = runs.set_column(runs.schema.get_field_index("run_id"), "run_id", pa.array([run_id]))
        row = row.set_column(row.schema.get_field_index("sweep_id"), "sweep_id", pa.array([f"s{k % 10}"]))
        row = row.set_column(row.schema.get_field_index("zeta"), "zeta", pa.array([float(rng.uniform(0, 1.5))]))
        pq.write_table(row, root / "runs" / f"{run_id}.parquet")
        led = ledger.set_column(0, "run_id", pa.DictionaryArray.from_arrays(
            np.zeros(ledger.num_rows, np.int32), pa.array([run_id])))
        pq.write_table(led, root / "ledger" / f"{run_id}.parquet")




def test_read_runs_table_of_10000_runs(tmp_path):
    root = tmp_path / "store"
    t0 = time.perf_counter()
    _make_store(root)
    t_make = time.perf_counter() - t0
    t_all, runs = best_of(lambda: load_runs(root))
    t_sweep, sweep = best_of(lambda: load_runs(root, sweep_id="s3"))
    t_param, high = best_of(lambda: load_runs(root, filters=[("zeta", ">", 1.0)], columns=["run_id", "zeta"]))
    t_ids, some = best_of(lambda: load_runs(root, run_ids=[f"r{k:05d}" for k in range(0, N_RUNS, 100)]))
    assert len(runs) == N_RUNS and len(sweep) == N_RUNS // 10 and len(some) == 100
    assert (high["zeta"] > 1.0).all() and 0 < len(high) < N_RUNS
    t0 = time.perf_counter()
    merged = Store(root).compact_runs()
    t_compact = time.perf_counter() - t0
    c_all, runs_c = best_of(lambda: load_runs(root))
    c_sweep, sweep_c = best_of(lambda: load_runs(root, sweep_id="s3"))
    c_param, _ = best_of(lambda: load_runs(root, filters=[("zeta", ">", 1.0)], columns=["run_id", "zeta"]))
    assert merged == N_RUNS and len(runs_c) == N_RUNS and len(sweep_c) == N_RUNS // 10
    print(f"\n[store of {N_RUNS} runs, {os.cpu_count()} cores] (absolute times; store made in {t_make:.0f} s)"
          f"\n  one file per run: whole runs table {t_all:.2f} s; one sweep (sweep_id filter) {t_sweep:.2f} s; "
          f"parameter filter zeta > 1 with 2 columns {t_param:.2f} s; 100 runs by id {t_ids:.3f} s"
          f"\n  after compaction ({t_compact:.1f} s, python -m pipeline.store compact): whole {c_all:.3f} s; "
          f"one sweep {c_sweep:.3f} s; parameter filter {c_param:.3f} s; ratio whole-table read "
          f"{t_all / c_all:.0f}x faster")
