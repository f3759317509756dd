"""In-process batch sweeps: same rows as single runs, one data file per table per batch
(committed in one transaction per table, runs last)."""

from __future__ import annotations

import numpy as np
import pytest

from analysis import load_ledger, load_runs, load_totals

from pipeline.cli.app import BadInput, main, validate
from pipeline.cli.batch import batch_values, set_dotted
from pipeline.dynamics.simulate import SimulationError
from pipeline.io.store import Store
from pipeline.study.build import build_study
from pipeline.study.result import execute_study
from tests.conftest import run_cli, smd_config


def referenced_files(root, table: str) -> set[str]:
    """The data files a table's transaction log holds now."""
    import pyarrow as pa

    return {a["path"] for a in pa.table(Store(root).delta_table(table).get_add_actions(flatten=True)).to_pylist()}


def test_batch_writes_one_file_per_table_with_the_rows_of_single_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    store = tmp_path / "store"
    main(["system=smd", "batch.parameter=system.zeta", "batch.linspace=[0,1.5,7]", "batch.progress=false",
          f"store.root={store}"])
    out = capsys.readouterr().out
    assert "7 points of system.zeta (7 ok)" in out
    for table in ("runs", "ledger", "totals", "states", "allocation"):
        assert len(referenced_files(store, table)) == 1, table
        operations = [h["operation"] for h in Store(store).delta_table(table).history()]
        assert operations.count("WRITE") == 1, (table, operations)  # the batch's one transaction
    runs = load_runs(store)
    assert len(runs) == 7 and runs["run_id"].is_unique and runs["sweep_id"].nunique() == 1
    # Outside a multirun the points' sweep is the batch itself.
    assert runs["batch_id"].nunique() == 1 and (runs["batch_id"] == runs["sweep_id"]).all()
    assert runs["batch_id"].iloc[0].startswith("batch-") and runs["batch_id"].iloc[0] in out
    assert np.allclose(sorted(runs["system.zeta"]), np.linspace(0, 1.5, 7))
    assert np.allclose(sorted(runs["zeta"]), np.linspace(0, 1.5, 7))
    assert sorted(runs["job_num"]) == list(range(7))
    # Each point equals the single run with the same configuration.
    row = runs.sort_values("zeta").iloc[3]
    single = execute_study(build_study(smd_config(system__zeta=0.75)))
    totals = load_totals(store, run_ids=[row.run_id]).set_index("primitive")
    for i, name in enumerate(single.ledger.names):
        assert totals.loc[name, "energy_end_J"] == single.ledger.energy_J[-1, i]
    ledger = load_ledger(store, run_ids=[row.run_id])
    assert len(ledger) == 501 * 4
    for i, name in enumerate(single.ledger.names):
        rows = ledger.loc[ledger["primitive"] == name].sort_values("sample")
        assert np.array_equal(rows["energy_J"].to_numpy(), single.ledger.energy_J[:, i]), name


def test_batches_as_jobs_of_a_multirun_share_its_sweep_id(tmp_path):
    store = tmp_path / "store"
    proc = run_cli(["-m", "system=smd", "controller.r=1,2", "batch.parameter=system.zeta", "batch.values=[0.1,0.7]",
                    "batch.progress=false", "recording=off", f"store.root={store}"], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    runs = load_runs(store)
    assert len(runs) == 4 and runs["run_id"].is_unique
    # One sweep (the multirun's), two batches (one per job), each of both points.
    assert runs["sweep_id"].nunique() == 1 and runs["batch_id"].nunique() == 2
    assert not runs["batch_id"].isin(runs["sweep_id"]).any()
    for _, points in runs.groupby("batch_id"):
        assert sorted(points["system.zeta"]) == [0.1, 0.7] and points["controller.r"].nunique() == 1
    assert sorted(runs["controller.r"].unique()) == [1.0, 2.0]
    assert f"4 runs in {store}" in proc.stdout
    assert len(load_ledger(store, run_ids=list(runs["run_id"]))) == 4 * 501 * 4


def test_batch_values_and_parameter_checks():
    assert np.allclose(batch_values({"values": [1, 2], "linspace": None}), [1, 2])
    assert batch_values({"values": None, "linspace": [0, 1, 5]}).size == 5
    with pytest.raises(SimulationError, match="exactly one of"):
        batch_values({"values": [1], "linspace": [0, 1, 2]})
    with pytest.raises(SimulationError, match="not a key"):
        set_dotted(smd_config(), "system.zetaa", 1.0)


def test_bad_batch_is_refused_before_any_work(tmp_path):
    with pytest.raises(BadInput, match="system.zeta must be a non-negative"):
        validate(["system=smd", "batch.parameter=system.zeta", "batch.linspace=[-1,1,5]",
                  f"store.root={tmp_path}"])
    with pytest.raises(BadInput, match="not a key"):
        validate(["system=smd", "batch.parameter=system.nope", "batch.values=[1]"])
    assert not any(tmp_path.iterdir())


def test_analysis_loaders_find_batch_points_in_the_batch_files(tmp_path, monkeypatch):
    from analysis import load_energy_allocation

    monkeypatch.chdir(tmp_path)
    store = tmp_path / "store"
    main(["system=smd", "batch.parameter=system.zeta", "batch.values=[0.1,0.7]", "batch.progress=false",
          f"store.root={store}"])
    main(["system=smd", "system.zeta=0.3", "recording=off", f"store.root={store}"])
    runs = load_runs(store)
    # Two points of one batch, and a single run of no batch.
    assert len(runs) == 3 and runs["batch_id"].nunique() == 1 and runs["batch_id"].isna().sum() == 1
    assert runs.loc[runs["zeta"] == 0.3, "batch_id"].isna().all()
    point = runs.loc[runs["zeta"] == 0.7, "run_id"].iloc[0]
    ledger = load_ledger(store, run_ids=[point], primitives=["force"])
    assert set(ledger["run_id"].astype(str)) == {point} and len(ledger) == 501
    assert len(load_totals(store)) == 3 * 4
    alloc = load_energy_allocation(store, run_id=point)
    x0 = np.array([[0.1, 0.0]])
    totals = load_totals(store, run_ids=[point]).set_index("primitive")
    assert alloc.split(x0)[0][alloc.index("force")] == pytest.approx(totals.loc["force", "energy_total_J"], rel=1e-12)


def test_long_batch_is_written_in_row_groups_by_chunks(tmp_path, monkeypatch):
    import pyarrow.parquet as pq

    from pipeline.io import writer

    monkeypatch.chdir(tmp_path)  # Hydra's run folder, outputs/hydra, lands here
    monkeypatch.setattr(writer, "CHUNK_POINTS", 8)
    store = tmp_path / "store"
    main(["system=smd", "batch.parameter=system.zeta", "batch.linspace=[0,1.5,30]", "batch.progress=false",
          f"store.root={store}"])
    (ledger_file,) = referenced_files(store, "ledger")
    assert pq.ParquetFile(store / "ledger" / ledger_file).metadata.num_row_groups == 4  # 8 + 8 + 8 + 6 points
    ledger = load_ledger(store)
    runs = load_runs(store)
    assert len(runs) == 30 and set(ledger["run_id"]) == set(runs["run_id"])
    assert ledger.groupby("run_id", observed=True).size().eq(501 * 4).all()


def test_batch_that_fails_midway_leaves_nothing(tmp_path, monkeypatch):
    from pipeline.cli import batch
    from pipeline.io import writer
    from pipeline.study import result as study

    monkeypatch.setattr(writer, "CHUNK_POINTS", 4)
    real = study.execute_study
    calls = {"n": 0}

    def failing(s):
        calls["n"] += 1
        if calls["n"] == 11:  # after two chunks were handed to the writer
            raise RuntimeError("simulated failure")
        return real(s)

    monkeypatch.setattr(study, "execute_study", failing)
    store = tmp_path / "store"
    plain = smd_config()
    plain["batch"] = {"parameter": "system.zeta", "values": None, "linspace": [0, 1.5, 20], "progress": False}
    plain["store"] = {**plain.get("store", {}), "root": str(store)}
    with pytest.raises(RuntimeError, match="simulated failure"):
        batch.run_batch(plain, overrides=[])
    assert calls["n"] == 11
    # Nothing committed, and no data file or temporary file left: only the tables' logs.
    for table in Store(store).existing_tables():
        assert Store(store).scan(table).num_rows == 0, table
    assert load_runs(store).empty
    assert [p for p in store.rglob("*") if p.is_file() and "_delta_log" not in p.parts] == []
