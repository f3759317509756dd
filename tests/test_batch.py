"""In-process batch sweeps: same rows as single runs, one file per table per batch."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pipeline.cli.app import BadInput, main, validate
from pipeline.cli.batch import batch_values, set_dotted
from pipeline.dynamics.simulate import SimulationError
from pipeline.study.build import build_study
from pipeline.study.result import execute_study
from tests.conftest import smd_config


def test_batch_writes_one_file_per_table_with_the_rows_of_single_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    store = tmp_path / "store"
    main(["system=smd", "batch.parameter=system.zeta", "batch.linspace=[0,1.5,7]", "batch.progress=false",
          f"store.root={store}"])
    out = capsys.readouterr().out
    assert "7 points of system.zeta (7 ok)" in out
    for table in ("runs", "ledger", "totals", "states", "allocation"):
        assert len(list((store / table).glob("*.parquet"))) == 1
    runs = pd.read_parquet(store / "runs")
    assert len(runs) == 7 and runs["run_id"].is_unique and runs["sweep_id"].nunique() == 1
    assert np.allclose(sorted(runs["zeta"]), np.linspace(0, 1.5, 7))
    assert sorted(runs["job_num"]) == list(range(7))
    # Each point equals the single run with the same configuration.
    row = runs.sort_values("zeta").iloc[3]
    single = execute_study(build_study(smd_config(system__zeta=0.75)))
    totals = pd.read_parquet(store / "totals").query("run_id == @row.run_id").set_index("primitive")
    for i, name in enumerate(single.ledger.names):
        assert totals.loc[name, "energy_end_J"] == single.ledger.energy_J[-1, i]
    ledger = pd.read_parquet(store / "ledger").query("run_id == @row.run_id")
    assert len(ledger) == 501 * 4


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
    from analysis import load_energy_allocation, load_ledger, load_runs, load_totals

    monkeypatch.chdir(tmp_path)
    store = tmp_path / "store"
    main(["system=smd", "batch.parameter=system.zeta", "batch.values=[0.1,0.7]", "batch.progress=false",
          f"store.root={store}"])
    main(["system=smd", "system.zeta=0.3", "recording=off", f"store.root={store}"])
    runs = load_runs(store)
    assert len(runs) == 3 and runs["file_id"].nunique() == 2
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

    from pipeline.cli import batch

    monkeypatch.chdir(tmp_path)  # Hydra's run folder, outputs/hydra, lands here
    monkeypatch.setattr(batch, "CHUNK_POINTS", 8)
    store = tmp_path / "store"
    main(["system=smd", "batch.parameter=system.zeta", "batch.linspace=[0,1.5,30]", "batch.progress=false",
          f"store.root={store}"])
    (ledger_file,) = (store / "ledger").glob("*.parquet")
    assert pq.ParquetFile(ledger_file).metadata.num_row_groups == 4  # 8 + 8 + 8 + 6 points
    ledger = pd.read_parquet(store / "ledger")
    runs = pd.read_parquet(store / "runs")
    assert len(runs) == 30 and set(ledger["run_id"]) == set(runs["run_id"])
    assert ledger.groupby("run_id", observed=True).size().eq(501 * 4).all()


def test_batch_that_fails_midway_leaves_nothing(tmp_path, monkeypatch):
    from pipeline.cli import batch
    from pipeline.study import result as study

    monkeypatch.setattr(batch, "CHUNK_POINTS", 4)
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
        batch.run_batch(plain, meta={})
    assert calls["n"] == 11
    # Only the store's own metadata file: no table file, no temporary file.
    assert sorted(p.name for p in store.rglob("*") if p.is_file()) == ["store.json"]
