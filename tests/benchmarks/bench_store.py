"""Reading the runs table of a store with 10,000 runs, with and without filters
(make bench). The benchmark generates the store: one small SMD run copied under 10,000
run ids, in 10 sweeps with zeta varied. Each run's runs row and ledger are data files of
their own, as a run writes them (with the store's writer: its encodings and the file
statistics readers skip files by); to keep the set-up short, the files of 100 runs are
committed to each table's log in one transaction instead of one each. Printed: times
(absolute) of reading the whole runs table, one sweep, a parameter filter and 100 runs
by id, before and after compaction (``Store.compact``, Delta optimize).

``BENCH_STORE_RUNS`` sets another number of runs (a quick check of the benchmark itself)."""

from __future__ import annotations

import os
import time

import numpy as np
import pyarrow as pa

from analysis import load_runs
from pipeline.io import store as store_module
from pipeline.io.schema import SCHEMA_VERSION, table_schema
from pipeline.io.store import Store
from pipeline.io.tables import result_tables
from pipeline.study.build import build_study
from pipeline.study.result import execute_study
from tests.benchmarks.timing import best_of
from tests.conftest import smd_config

N_RUNS = int(os.environ.get("BENCH_STORE_RUNS", "10000"))

#: Runs whose files are committed in one transaction per table while the store is made.
RUNS_PER_COMMIT = 100


def _run_rows(runs: pa.Table, *, run_id: str, sweep_id: str, zeta: float) -> pa.Table:
    for name, value in (("run_id", run_id), ("sweep_id", sweep_id), ("zeta", zeta), ("system.zeta", zeta)):
        index = runs.schema.get_field_index(name)
        runs = runs.set_column(index, name, pa.array([value], runs.schema.field(name).type))
    return runs


def _ledger_rows(ledger: pa.Table, *, run_id: str) -> pa.Table:
    ids = pa.DictionaryArray.from_arrays(np.zeros(ledger.num_rows, np.int32), pa.array([run_id]))
    return ledger.set_column(0, "run_id", ids)


def _make_store(root) -> None:
    result = execute_study(build_study(smd_config(sim__samples=51)))
    store = Store(root)
    base = result_tables(result, run_id="template", meta={"schema_version": SCHEMA_VERSION})
    runs, ledger = base["runs"], base["ledger"]
    rng = np.random.default_rng(0)
    zetas = rng.uniform(0, 1.5, N_RUNS)
    # The first run as any run writes it: it creates the tables and the config columns.
    store.write_run(run_id="r00000", tables={
        "runs": _run_rows(runs, run_id="r00000", sweep_id="s0", zeta=float(zetas[0])),
        "ledger": _ledger_rows(ledger, run_id="r00000")})
    runs_schema = store.read_schema("runs")  # the pinned columns and the config columns
    pending: dict[str, list] = {"ledger": [], "runs": []}
    for k in range(1, N_RUNS):
        run_id = f"r{k:05d}"
        row = _run_rows(runs, run_id=run_id, sweep_id=f"s{k % 10}", zeta=float(zetas[k]))
        for table, data, schema in (("ledger", _ledger_rows(ledger, run_id=run_id), table_schema("ledger")),
                                    ("runs", row, runs_schema)):
            file = store_module._DataFile(store=store, table=table, schema=schema)
            file.write(data)
            pending[table].append(file.close())
        if len(pending["runs"]) == RUNS_PER_COMMIT or k == N_RUNS - 1:
            # The ledger first, the runs rows last, as a run commits them.
            for table in ("ledger", "runs"):
                store.commit(table, pending[table])
                pending[table] = []


def test_read_runs_table_of_10000_runs(tmp_path):
    root = tmp_path / "store"
    t0 = time.perf_counter()
    _make_store(root)
    t_make = time.perf_counter() - t0
    store = Store(root)
    assert pa.table(store.delta_table("runs").get_add_actions()).num_rows == N_RUNS  # a file per run
    t_all, runs = best_of(lambda: load_runs(root))
    t_sweep, sweep = best_of(lambda: load_runs(root, sweep_id="s3"))
    t_param, high = best_of(lambda: load_runs(root, filters=[("zeta", ">", 1.0)], columns=["run_id", "zeta"]))
    some_ids = [f"r{k:05d}" for k in range(0, N_RUNS, 100)]
    t_ids, some = best_of(lambda: load_runs(root, run_ids=some_ids))
    assert len(runs) == N_RUNS and runs["run_id"].is_unique and len(sweep) == N_RUNS // 10
    assert len(some) == len(some_ids)
    assert (high["zeta"] > 1.0).all() and 0 < len(high) < N_RUNS
    assert np.array_equal(runs["zeta"].to_numpy(), runs["system.zeta"].to_numpy())
    t0 = time.perf_counter()
    removed = store.compact()
    t_compact = time.perf_counter() - t0
    c_all, runs_c = best_of(lambda: load_runs(root))
    c_sweep, sweep_c = best_of(lambda: load_runs(root, sweep_id="s3"))
    c_param, _ = best_of(lambda: load_runs(root, filters=[("zeta", ">", 1.0)], columns=["run_id", "zeta"]))
    c_ids, some_c = best_of(lambda: load_runs(root, run_ids=some_ids))
    assert removed["runs"] == N_RUNS and removed["ledger"] == N_RUNS
    assert pa.table(store.delta_table("runs").get_add_actions()).num_rows < N_RUNS // 100 + 2
    assert len(runs_c) == N_RUNS and runs_c["run_id"].is_unique and len(sweep_c) == N_RUNS // 10
    assert len(some_c) == len(some_ids)
    print(f"\n[store of {N_RUNS} runs, {os.cpu_count()} cores] (absolute times; store made in {t_make:.0f} s)"
          f"\n  one file per run: whole runs table {t_all:.2f} s; one sweep (sweep_id filter) {t_sweep:.2f} s; "
          f"parameter filter zeta > 1 with 2 columns {t_param:.2f} s; 100 runs by id {t_ids:.3f} s"
          f"\n  after compaction ({t_compact:.1f} s, python -m pipeline.store compact): whole {c_all:.3f} s; "
          f"one sweep {c_sweep:.3f} s; parameter filter {c_param:.3f} s; 100 runs by id {c_ids:.3f} s; "
          f"ratio whole-table read {t_all / c_all:.0f}x faster")
