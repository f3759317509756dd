"""A batch in chunks (pipeline.cli.chunks): a sweep's points split over the jobs of a
multirun, each point written once, an interrupted sweep resumed computing only the
points its store does not hold. The Ray cluster of two nodes is tests/cli/test_ray_cluster.py."""

from __future__ import annotations

import re

import numpy as np
import pytest

from analysis import load_runs

from pipeline.cli.app import BadInput, main, validate
from pipeline.cli.batch import run_batch
from pipeline.cli.chunks import chunk_range
from pipeline.dynamics.simulate import SimulationError
from tests.conftest import run_cli, smd_config

#: What a chunk's job prints beside its batch line (pipeline.cli.chunks.chunk_text).
CHUNK_LINE = re.compile(r"^  chunk (\d+) of (\d+) \(points (\d+) to (\d+)\) of sweep (\S+): (\d+) of its points "
                        r"were written already, (\d+) computed$", re.M)


def test_chunks_split_any_batch_into_contiguous_parts_each_point_once():
    for points in (1, 2, 7, 100, 101, 10_000):
        for chunks in sorted({1, 2, 3, 7, points}):
            if chunks > points:
                continue
            parts = [chunk_range({"chunks": chunks, "chunk": i}, points=points) for i in range(chunks)]
            assert [i for part in parts for i in part] == list(range(points)), (points, chunks)
            sizes = {len(part) for part in parts}
            assert max(sizes) - min(sizes) <= 1 and min(sizes) >= 1, (points, chunks, sizes)
    assert chunk_range({}, points=5) == range(5)
    assert chunk_range({"chunks": 1, "chunk": None}, points=5) == range(5)


@pytest.mark.parametrize(("batch", "message"), [
    ({"chunks": 3}, "batch.chunks=3 splits the batch: give each job its part, batch.chunk=0 to 2"),
    ({"chunks": 3, "chunk": 3}, "batch.chunk must be a whole number from 0 to 2 (batch.chunks=3), got 3"),
    ({"chunks": 3, "chunk": -1}, "batch.chunk must be a whole number from 0 to 2"),
    ({"chunks": 0, "chunk": 0}, "batch.chunks must be a whole number >= 1, got 0"),
    ({"chunks": 11, "chunk": 0}, "batch.chunks=11 is more than the batch's 10 points"),
])
def test_bad_chunks_are_refused_before_any_work(tmp_path, batch, message):
    with pytest.raises(SimulationError, match=re.escape(message)):
        chunk_range(batch, points=10)
    store = tmp_path / "store"
    args = ["system=smd", "batch.parameter=system.zeta", "batch.linspace=[0.1,1,10]", f"store.root={store}",
            *[f"batch.{key}={value}" for key, value in batch.items()]]
    with pytest.raises(BadInput, match=re.escape(message)):
        validate(args)
    assert not store.exists()


def sweep(store, *, chunks: str, count: int, sweep_id: str, linspace: str = "0.05,1.5") -> list[str]:
    """A multirun on the basic launcher, in this process: one job per chunk."""
    return ["-m", "system=smd", "sim.samples=21", "recording=off", "batch.parameter=system.zeta",
            f"batch.linspace=[{linspace},{count}]", "batch.progress=false", chunks, f"sweep_id={sweep_id}",
            f"store.root={store}", f"hydra.sweep.dir={store.parent}/hydra"]


def test_an_interrupted_chunked_sweep_resumes_computing_only_its_missing_points(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    store = tmp_path / "store"
    points = 120
    # The sweep "interrupted": of four chunks, only 0 and 2 were written.
    main(sweep(store, chunks="batch.chunks=4", count=points, sweep_id="resumed") + ["batch.chunk=0,2"])
    first = load_runs(store, sweep_id="resumed")
    assert sorted(first["job_num"]) == [*range(0, 30), *range(60, 90)]
    capsys.readouterr()

    # Resumed with another split (three chunks of 40): a point is its sweep and index,
    # not its chunk, so chunk 0 (points 0 to 39) computes only 30 to 39.
    main(sweep(store, chunks="batch.chunks=3", count=points, sweep_id="resumed") + ["batch.chunk=range(3)"])
    out = capsys.readouterr().out
    lines = {int(m[0]): (int(m[5]), int(m[6])) for m in CHUNK_LINE.findall(out)}
    assert lines == {0: (30, 10), 1: (20, 20), 2: (10, 30)}, out
    assert "sweep resumed: 120 runs in" in out
    runs = load_runs(store, sweep_id="resumed")
    assert len(runs) == points and runs["run_id"].is_unique
    assert sorted(runs["job_num"]) == list(range(points))  # each point once
    expected = np.linspace(0.05, 1.5, points)
    assert np.array_equal(runs.sort_values("job_num")["system.zeta"].to_numpy(), expected)
    # Only the missing points ran again: the runs written by the resume are exactly them.
    new = runs[~runs["run_id"].isin(first["run_id"])]
    assert sorted(new["job_num"]) == [*range(30, 60), *range(90, 120)]
    assert set(runs.loc[runs["run_id"].isin(first["run_id"]), "batch_id"]) == set(first["batch_id"])

    # A chunk run again after it finished (a launcher's retry) computes and writes nothing.
    main(sweep(store, chunks="batch.chunks=3", count=points, sweep_id="resumed") + ["batch.chunk=1"])
    assert [m[6] for m in CHUNK_LINE.findall(capsys.readouterr().out)] == ["0"]
    assert len(load_runs(store, sweep_id="resumed")) == points


def test_a_sweep_id_of_another_batch_is_refused_naming_the_point(tmp_path):
    store = tmp_path / "store"

    def chunk(linspace: list, chunk: int) -> dict:
        cfg = smd_config(sim__samples=11)
        cfg["store"]["root"] = str(store)
        cfg["sweep_id"] = "zeta-sweep"
        cfg["batch"] = {"parameter": "system.zeta", "linspace": linspace, "values": None, "progress": False,
                        "chunks": 2, "chunk": chunk}
        return cfg

    out = run_batch(chunk([0.1, 1.0, 6], 0), overrides=[])
    assert (out["points"], out["skipped"], out["first"], out["last"]) == (3, 0, 0, 3)
    # Another batch under the same sweep id: its points 1 to 3 are not the stored ones.
    with pytest.raises(SimulationError, match=r"sweep zeta-sweep already holds point 1 with system.zeta=0.1, "
                                              r"where this batch's is 0.2: resume a sweep with the same batch"):
        run_batch(chunk([0.2, 1.0, 6], 0), overrides=[])
    # The same batch's other chunk is not affected; the sweep then holds every point once.
    assert run_batch(chunk([0.1, 1.0, 6], 1), overrides=[])["points"] == 3
    runs = load_runs(store, sweep_id="zeta-sweep")
    assert sorted(runs["job_num"]) == list(range(6)) and runs["batch_id"].nunique() == 2


@pytest.mark.slow
def test_chunks_on_the_joblib_launcher(tmp_path):
    store = tmp_path / "store"
    args = sweep(store, chunks="batch.chunks=2", count=40, sweep_id="joblib-chunks") + [
        "batch.chunk=0,1", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2"]
    proc = run_cli(args, cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert sorted(int(m[6]) for m in CHUNK_LINE.findall(proc.stdout)) == [20, 20], proc.stdout
    runs = load_runs(store, sweep_id="joblib-chunks")
    assert sorted(runs["job_num"]) == list(range(40)) and runs["batch_id"].nunique() == 2
