"""Bad input of ``system=matrices`` (issue 27, items 1 and 6, the files' part): one line
naming what is wrong, exit status 2, nothing written. Through the command line's own
entry point, in-process (as tests/test_bad_input.py does)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io

from pipeline.cli.app import main
from pipeline.systems.matrices import DEFINITENESS_TOLERANCE, SYMMETRY_TOLERANCE
from tests.conftest import snapshot


def _refused(args, *, tmp_path, capsys) -> str:
    """Run the CLI in-process on a fresh store: it must refuse with one line, exit 2 and
    write nothing. Returns the line."""
    root = tmp_path / "store"
    with pytest.raises(SystemExit) as exit_info:
        main(["system=matrices", *args, "sim.horizon=1", "sim.samples=101", f"store.root={root}",
              f"hydra.run.dir={tmp_path / 'hydra'}"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: "), err
    assert snapshot(root) == {}
    return err


def _good() -> dict[str, np.ndarray]:
    """Two DOFs, one input: a valid model the cases below spoil one thing of."""
    return {"M": np.diag([1.0, 2.0]), "K": np.array([[3.0, -1.0], [-1.0, 1.0]]), "B": np.array([[1.0], [0.0]])}


def _file(tmp_path, **arrays) -> str:
    path = tmp_path / "model.npz"
    np.savez(path, **arrays)
    return f"system.file={path}"


def test_the_good_model_runs(tmp_path):
    """The cases below fail for the one thing they change."""
    main(["system=matrices", _file(tmp_path, **_good()), "system.zeta=0.1", "sim.horizon=1", "sim.samples=101",
          f"store.root={tmp_path / 'store'}", f"hydra.run.dir={tmp_path / 'hydra'}"])
    assert snapshot(tmp_path / "store")


@pytest.mark.parametrize("key", ["M", "K"])
def test_a_non_symmetric_matrix_is_refused_with_the_tolerance(key, tmp_path, capsys):
    mats = _good()
    mats[key] = mats[key] + np.array([[0.0, 1e-6], [0.0, 0.0]])
    err = _refused([_file(tmp_path, **mats), "system.zeta=0.1"], tmp_path=tmp_path, capsys=capsys)
    assert f"{key} is not symmetric" in err and f"tolerance {SYMMETRY_TOLERANCE:g}" in err, err


def test_an_asymmetry_within_the_tolerance_is_accepted(tmp_path):
    mats = _good()
    mats["K"] = mats["K"] + np.array([[0.0, 1e-14], [0.0, 0.0]])
    main(["system=matrices", _file(tmp_path, **mats), "system.zeta=0.1", "sim.horizon=1", "sim.samples=101",
          f"store.root={tmp_path / 'store'}", f"hydra.run.dir={tmp_path / 'hydra'}"])


def test_an_indefinite_mass_matrix_is_refused(tmp_path, capsys):
    mats = _good()
    mats["M"] = np.array([[1.0, 2.0], [2.0, 1.0]])  # eigenvalues 3 and -1
    err = _refused([_file(tmp_path, **mats), "system.zeta=0.1"], tmp_path=tmp_path, capsys=capsys)
    assert "M is not positive definite" in err and f"{DEFINITENESS_TOLERANCE:g}" in err, err


def test_an_indefinite_stiffness_matrix_is_refused(tmp_path, capsys):
    mats = _good()
    mats["K"] = np.array([[1.0, 0.0], [0.0, -1.0]])
    err = _refused([_file(tmp_path, **mats), "system.zeta=0.1"], tmp_path=tmp_path, capsys=capsys)
    assert "K is indefinite" in err and "-1" in err, err


def test_an_indefinite_damping_matrix_is_refused(tmp_path, capsys):
    err = _refused([_file(tmp_path, **_good(), C=np.diag([0.1, -0.1]))], tmp_path=tmp_path, capsys=capsys)
    assert "C (its symmetric part) is indefinite" in err, err


@pytest.mark.parametrize("key, shape, words", [
    ("K", (3, 3), "K has shape (3, 3), M has (2, 2)"),
    ("C", (2, 3), "C has shape (2, 3)"),
    ("B", (3, 1), "B must be n_dof x n_inputs (2 rows"),
    ("M", (2, 3), "M must be a square"),
])
def test_mismatched_shapes_are_refused(key, shape, words, tmp_path, capsys):
    mats = _good()
    mats[key] = np.ones(shape)
    damping = [] if key == "C" else ["system.zeta=0.1"]
    err = _refused([_file(tmp_path, **mats), *damping], tmp_path=tmp_path, capsys=capsys)
    assert words in err, err


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("key", ["K", "B"])
def test_nan_or_infinity_is_refused(key, value, tmp_path, capsys):
    mats = _good()
    mats[key] = mats[key].copy()
    mats[key][0, 0] = value
    err = _refused([_file(tmp_path, **mats), "system.zeta=0.1"], tmp_path=tmp_path, capsys=capsys)
    assert f"{key} holds 1 NaN or infinite entries" in err, err


def test_a_missing_file_is_named(tmp_path, capsys):
    err = _refused([f"system.file={tmp_path / 'nowhere.npz'}", "system.zeta=0.1"], tmp_path=tmp_path, capsys=capsys)
    assert "no file" in err and "nowhere.npz" in err, err


def test_a_missing_mtx_file_of_a_mapping_is_named(tmp_path, capsys):
    mats = _good()
    for key in ("M", "K"):
        scipy.io.mmwrite(tmp_path / f"{key}.mtx", mats[key])
    err = _refused([f"system.file={{M:{tmp_path / 'M.mtx'},K:{tmp_path / 'K.mtx'},B:{tmp_path / 'B.mtx'}}}",
                    "system.zeta=0.1"], tmp_path=tmp_path, capsys=capsys)
    assert "system.file.B: no file" in err, err


def test_missing_arrays_are_named_with_what_the_file_holds(tmp_path, capsys):
    mats = _good()
    del mats["B"]
    err = _refused([_file(tmp_path, **mats, F=np.ones(2)), "system.zeta=0.1"], tmp_path=tmp_path, capsys=capsys)
    assert "no array B (found: F, K, M)" in err, err


def test_missing_arrays_of_a_mat_file_and_a_folder_are_named(tmp_path, capsys):
    scipy.io.savemat(tmp_path / "model.mat", {"Mass": np.eye(2), "K": np.eye(2)})
    err = _refused([f"system.file={tmp_path / 'model.mat'}", "system.zeta=0.1"], tmp_path=tmp_path, capsys=capsys)
    assert "no array M or B (found: K, Mass)" in err, err
    folder = tmp_path / "mtx"
    folder.mkdir()
    scipy.io.mmwrite(folder / "M.mtx", np.eye(2))
    err = _refused([f"system.file={folder}", "system.zeta=0.1"], tmp_path=tmp_path, capsys=capsys)
    assert "no array K or B (found: M)" in err, err


@pytest.mark.parametrize("suffix", [".npz", ".mat"])
def test_an_unreadable_file_is_refused(suffix, tmp_path, capsys):
    path = tmp_path / f"model{suffix}"
    path.write_bytes(b"not a model file at all\n" * 4)
    err = _refused([f"system.file={path}", "system.zeta=0.1"], tmp_path=tmp_path, capsys=capsys)
    assert f"cannot read {path} as {suffix}" in err, err


def test_an_unsupported_file_form_is_refused(tmp_path, capsys):
    path = tmp_path / "model.csv"
    path.write_text("1,2\n")
    err = _refused([f"system.file={path}", "system.zeta=0.1"], tmp_path=tmp_path, capsys=capsys)
    assert "is not a model file" in err and ".npz, .mat" in err, err


def test_a_model_too_large_for_memory_is_refused_before_it_is_read(tmp_path, capsys):
    """MatrixMarket headers declare a 400000-DOF model in a few bytes: the size guard
    reads them (not the arrays) and refuses the run before anything is assembled."""
    n = 400_000
    folder = tmp_path / "big"
    folder.mkdir()
    for key, cols in (("M", n), ("K", n), ("B", 1)):
        (folder / f"{key}.mtx").write_text(
            f"%%MatrixMarket matrix coordinate real general\n{n} {cols} 1\n1 1 1.0\n")
    err = _refused([f"system.file={folder}", "system.zeta=0.1"], tmp_path=tmp_path, capsys=capsys)
    assert "memory" in err and "matrices model of 800000 states" in err, err


@pytest.mark.parametrize("extra, words", [
    (["system.zeta=0.1"], "got C in the file and system.zeta"),
    (["system.rayleigh=[0.1,0.01]"], "got C in the file and system.rayleigh"),
])
def test_two_damping_forms_are_refused(extra, words, tmp_path, capsys):
    err = _refused([_file(tmp_path, **_good(), C=0.1 * np.eye(2)), *extra], tmp_path=tmp_path, capsys=capsys)
    assert "exactly one damping form" in err and words in err, err


def test_no_damping_form_is_refused(tmp_path, capsys):
    err = _refused([_file(tmp_path, **_good())], tmp_path=tmp_path, capsys=capsys)
    assert "exactly one damping form" in err and "system.zeta=0 for an undamped model" in err, err


@pytest.mark.parametrize("extra, words", [
    (["system.zeta=[0.1,0.2,0.3]"], "one per mode (2), got 3"),
    (["system.zeta=-0.1"], "non-negative"),
    (["system.zeta=null", "system.rayleigh=[0.1]"], "[alpha, beta]"),
    (["system.zeta=0.1", "system.n_modes=3"], "system.n_modes must be between 1 and the model's 2 DOFs"),
    (["system.zeta=0.1", "system.dof_names=[a]"], "system.dof_names must hold 2 names"),
    (["system.zeta=0.1", "system.input_names=[a-b]"], "is not a name of letters"),
    (["system.zeta=0.1", "ic.mode=null", "ic.x0=[0.1,0.0]"], "ic.x0 must hold 4 values"),
    (["system.zeta=0.1", "ic.mode=3"], "ic.mode must be between 1 and 2"),
])
def test_bad_settings_are_named(extra, words, tmp_path, capsys):
    err = _refused([_file(tmp_path, **_good()), *extra], tmp_path=tmp_path, capsys=capsys)
    assert words in err, err


def test_no_file_is_refused(tmp_path, capsys):
    err = _refused(["system.zeta=0.1"], tmp_path=tmp_path, capsys=capsys)
    assert "system.file must name the model" in err, err


def _piezo(**over) -> dict[str, np.ndarray]:
    return {**_good(), "Theta": np.array([[0.5], [0.1]]), "Cp": np.array([0.2]), **over}


@pytest.mark.parametrize("arrays, extra, words", [
    ({"Theta": None}, [], "give both Theta"),
    ({"Cp": np.array([0.2, 0.3])}, [], "Cp must hold one capacitance per column of Theta (1), got 2"),
    ({"Cp": np.array([-0.2])}, [], "every capacitance Cp must be positive"),
    ({"Theta": np.ones((3, 1))}, [], "Theta must be n_dof x n_patches (2 rows)"),
    ({}, ["system.patches={9:{connection:open}}"], "no patch '9' (patches: 1)"),
    ({}, ["system.patches={1:{connection:closed}}"], "connection must be one of shorted, open, shunt, driven"),
    ({}, ["system.patches={1:{connection:shunt}}"], "system.patches.1.r must be a positive ohm value"),
    ({}, ["system.patches={1:{connection:shunt,r:1,l:-1}}"], "system.patches.1.l must be a positive H value"),
    ({}, ["system.patches={1:{connection:open,r:1}}"], "r and l belong to connection=shunt"),
    ({}, ["system.patches={1:{connection:open,c:1}}"], "unknown key 'c'"),
])
def test_bad_patches_are_named(arrays, extra, words, tmp_path, capsys):
    mats = {key: value for key, value in _piezo(**arrays).items() if value is not None}
    err = _refused([_file(tmp_path, **mats), "system.zeta=0.1", *extra], tmp_path=tmp_path, capsys=capsys)
    assert words in err, err


def test_patches_without_theta_in_the_file_are_refused(tmp_path, capsys):
    err = _refused([_file(tmp_path, **_good()), "system.zeta=0.1", "system.patches={1:{connection:open}}"],
                   tmp_path=tmp_path, capsys=capsys)
    assert "holds no Theta and Cp" in err, err


@pytest.mark.parametrize("key", ["M", "C", "Theta", "Cp"])
def test_nan_in_any_array_is_named(key, tmp_path, capsys):
    mats = {**_piezo(), "C": 0.1 * np.eye(2)}
    mats[key] = mats[key].astype(float).copy()
    mats[key].flat[0] = np.nan
    err = _refused([_file(tmp_path, **mats)], tmp_path=tmp_path, capsys=capsys)
    assert f"{key} holds 1 NaN or infinite entries" in err, err


def test_a_model_too_large_for_memory_in_an_npz_is_refused_before_it_is_read(tmp_path, capsys):
    """An .npz whose array headers declare a 300000-DOF model (and hold no data): the size
    guard reads the headers only."""
    import zipfile

    n = 300_000
    path = tmp_path / "big.npz"
    with zipfile.ZipFile(path, "w") as archive:
        for key, shape in (("M", (n, n)), ("K", (n, n)), ("B", (n, 1))):
            with archive.open(f"{key}.npy", "w") as fh:
                np.lib.format.write_array_header_1_0(fh, {"descr": "<f8", "fortran_order": False, "shape": shape})
    err = _refused([f"system.file={path}", "system.zeta=0.1"], tmp_path=tmp_path, capsys=capsys)
    assert "memory" in err and "matrices model of 600000 states" in err, err


@pytest.mark.parametrize("design", ["lqr", "dlqr", "energy_lqr"])
def test_an_uncontrollable_undamped_mode_is_refused_for_lqr_naming_it(design, tmp_path, capsys):
    """Two uncoupled DOFs (1 and 2 rad/s), undamped, the force on the first only: the
    second mode does not decay and no input reaches it."""
    mats = {"M": np.eye(2), "K": np.diag([1.0, 4.0]), "B": np.array([[1.0], [0.0]])}
    err = _refused([_file(tmp_path, **mats), "system.zeta=0", f"controller={design}"], tmp_path=tmp_path,
                   capsys=capsys)
    assert "not stabilisable" in err and "0.3183 Hz" in err and "uncontrollable" in err, err


def test_an_uncontrollable_but_damped_mode_runs_under_lqr(tmp_path):
    """Stabilisable: LQR is defined, the unreached mode decays on its own damping."""
    mats = {"M": np.eye(2), "K": np.diag([1.0, 4.0]), "B": np.array([[1.0], [0.0]])}
    main(["system=matrices", _file(tmp_path, **mats), "system.zeta=0.05", "controller=lqr", "sim.horizon=1",
          "sim.samples=101", f"store.root={tmp_path / 'store'}", f"hydra.run.dir={tmp_path / 'hydra'}"])
    assert snapshot(tmp_path / "store")
