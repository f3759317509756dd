"""``system=matrices`` with everything else (issue 27, item 5): sweeps over model files
(a batch in-process, a Hydra multirun), the file and its content hash as runs columns
(the same arrays give the same hash from every file form), and disturbances on named
DOFs. Models built by hand (a chain's M, K, C, B from its element lists)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io
import scipy.sparse

from analysis.loaders import load_runs, load_totals
from pipeline.api import run_study
from pipeline.cli.app import main
from pipeline.systems.matrices import MatricesSystemConfig, matrices_spec
from tests.conftest import run_cli
from tests.systems.test_matrices import CHAINS, GRID, _chain_matrices, _chain_overrides

SHORT = ["sim.horizon=2", "sim.samples=201"]


def _write_three(tmp_path):
    """The same chain as .npz and as .mat (B a MATLAB row, M sparse, K in Fortran
    order), and another chain: the files a sweep runs over."""
    mats = _chain_matrices(CHAINS["three_masses"])
    np.savez(tmp_path / "chain.npz", **mats)
    as_mat = {**mats, "M": scipy.sparse.csc_matrix(mats["M"]), "K": np.asfortranarray(mats["K"])}
    scipy.io.savemat(tmp_path / "chain.mat", as_mat)
    other = _chain_matrices(CHAINS["five_masses"])
    np.savez(tmp_path / "other.npz", **other)
    return [tmp_path / "chain.npz", tmp_path / "chain.mat", tmp_path / "other.npz"]


def test_a_batch_over_model_files_records_each_file_and_its_hash(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    files = _write_three(tmp_path)
    store = tmp_path / "store"
    main(["system=matrices", "batch.parameter=system.file", f"batch.values=[{','.join(map(str, files))}]",
          "batch.progress=false", *SHORT, f"store.root={store}"])
    runs = load_runs(store).set_index("system.file")
    assert sorted(runs.index) == sorted(map(str, files))
    assert [runs.loc[str(f), "model_file"] for f in files] == list(map(str, files))
    sha = [runs.loc[str(f), "model_sha256"] for f in files]
    assert sha[0] == sha[1] != sha[2] and all(len(h) == 64 for h in sha)
    assert list(runs["n_dof"].loc[list(map(str, files))]) == [3, 3, 5]
    assert runs["batch_id"].nunique() == 1 and (runs["status"] == "ok").all()
    # The same arrays from either form: the same totals.
    totals = load_totals(store)
    by_run = {run: frame.set_index("primitive")["energy_end_J"] for run, frame in totals.groupby("run_id")}
    a, b = (by_run[runs.loc[str(f), "run_id"]] for f in files[:2])
    assert np.abs(a - b).max() <= 1e-12 * runs["initial_energy_J"].iloc[0]


def test_a_batch_refuses_a_text_for_a_numeric_key_and_a_bad_file_before_any_work(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    files = _write_three(tmp_path)
    store = tmp_path / "store"
    for values, words in (([str(files[0]), str(tmp_path / "none.npz")], "batch point 2 of 2"),):
        with pytest.raises(SystemExit):
            main(["system=matrices", "batch.parameter=system.file", f"batch.values=[{','.join(values)}]",
                  "batch.progress=false", *SHORT, f"store.root={store}"])
        err = capsys.readouterr().err
        assert words in err and "no file" in err, err
    with pytest.raises(SystemExit):
        main(["system=matrices", f"system.file={files[0]}", "batch.parameter=sim.horizon", "batch.values=[1,abc]",
              "batch.progress=false", f"store.root={store}"])
    assert "'abc', not a number (sim.horizon takes numbers)" in capsys.readouterr().err
    assert not store.exists()


@pytest.mark.slow  # a Hydra multirun in a subprocess: about 13 s on 2 cores
def test_a_multirun_over_model_files(tmp_path):
    files = _write_three(tmp_path)[::2]
    store = tmp_path / "store"
    proc = run_cli(["-m", "system=matrices", f"system.file={','.join(map(str, files))}", *SHORT, "recording=off",
                    f"store.root={store}", f"hydra.sweep.dir={tmp_path / 'hydra'}"], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    runs = load_runs(store)
    assert sorted(runs["model_file"]) == sorted(map(str, files)) and runs["sweep_id"].nunique() == 1
    assert runs["model_sha256"].nunique() == 2


def test_the_hash_is_the_arrays_whatever_the_file_form(tmp_path):
    mats = _chain_matrices(CHAINS["five_masses"])
    mats["B"] = mats["B"][:, 0]  # one input, a vector
    forms = {}
    np.savez(tmp_path / "a.npz", **mats)
    forms["npz"] = tmp_path / "a.npz"
    np.savez_compressed(tmp_path / "b.npz", **{k: (v.astype(np.float32) if k == "M" else v) for k, v in mats.items()})
    forms["npz compressed, M float32"] = tmp_path / "b.npz"
    scipy.io.savemat(tmp_path / "c.mat", mats)  # B saved as a 1 x n row
    forms["mat"] = tmp_path / "c.mat"
    folder = tmp_path / "mtx"
    folder.mkdir()
    for key, value in mats.items():
        scipy.io.mmwrite(folder / f"{key}.mtx", scipy.sparse.coo_matrix(value) if value.ndim == 2
                         else value[:, None])
    forms["mtx"] = folder
    digests = {name: matrices_spec(MatricesSystemConfig(file=str(path))).digest for name, path in forms.items()}
    assert len(set(digests.values())) == 1, digests
    # One entry changed, or the same values in another shape: another hash.
    changed = {**mats, "K": mats["K"] + 1e-9 * np.eye(5)}
    np.savez(tmp_path / "d.npz", **changed)
    two_inputs = {**mats, "B": np.column_stack([mats["B"], np.zeros(5)])}
    np.savez(tmp_path / "e.npz", **two_inputs)
    assert matrices_spec(MatricesSystemConfig(file=str(tmp_path / "d.npz"))).digest != digests["npz"]
    assert matrices_spec(MatricesSystemConfig(file=str(tmp_path / "e.npz"))).digest != digests["npz"]


def test_white_noise_on_a_named_dof_gives_the_chains_mean_powers(tmp_path):
    chain = CHAINS["three_masses"]
    np.savez(tmp_path / "chain.npz", **_chain_matrices(chain), dof_names=np.array(["ground_floor", "mid", "top"]))
    noise = ["disturbance=white_noise", "disturbance.s0_N2_s_per_rad=0.002"]
    want = run_study([*_chain_overrides(chain), "controller=dlqr", *GRID, *noise, "disturbance.inputs=[mass_3]"])
    got = run_study(["system=matrices", f"system.file={tmp_path / 'chain.npz'}", "controller=dlqr", *GRID, *noise,
                     "disturbance.inputs=[dof_top]"])
    for column in ("injected_power_W", "dissipated_mean_power_W", "source_mean_power_W"):
        a, b = got.runs[column][0], want.runs[column][0]
        assert abs(a - b) <= 1e-10 * abs(want.runs["injected_power_W"][0]), (column, a, b)
    with pytest.raises(ValueError, match="dof_roof"):
        run_study(["system=matrices", f"system.file={tmp_path / 'chain.npz'}", *GRID, *noise,
                   "disturbance.inputs=[dof_roof]"])
