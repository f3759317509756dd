"""Bad input of ``controller=statespace`` and ``controller=lqg`` (issue 27, items 3 and 6):
one line naming what is wrong, exit status 2, nothing written; through the command
line's own entry point, in-process. A valid but unstable controller runs and says so."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io

from analysis.loaders import load_runs
from pipeline.cli.app import main
from tests.conftest import snapshot

#: The SMD's default grid: 4 s, 501 samples, T = 8 ms.
PERIOD = 0.008


def _main(args, tmp_path):
    main(["system=smd", *args, f"store.root={tmp_path / 'store'}", f"hydra.run.dir={tmp_path / 'hydra'}"])


def _refused(args, *, tmp_path, capsys) -> str:
    root = tmp_path / "store"
    with pytest.raises(SystemExit) as exit_info:
        _main(args, tmp_path)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: "), err
    assert snapshot(root) == {}
    return err


def _npz(tmp_path, name="ctl.npz", **arrays) -> str:
    path = tmp_path / name
    np.savez(path, **arrays)
    return str(path)


def _matrices_file(tmp_path, **arrays) -> str:
    path = tmp_path / "model.npz"
    np.savez(path, **arrays)
    return f"system.file={path}"


CASES = [
    # mismatched shapes
    (["controller=statespace", "controller.d=[[1.0,2.0,3.0]]"], "controller.D must be 1 x 2 (shape), got 1 x 3"),
    (["controller=statespace", "controller.a=[[0.0,1.0]]", "controller.b=[[1.0,0.0]]", "controller.c=[[1.0]]"],
     "controller.A must be square, got 1 x 2"),
    (["controller=statespace", "controller.a=[[-1.0]]", "controller.b=[[1.0]]", "controller.c=[[1.0]]"],
     "controller.B must be 1 x 2 (shape), got 1 x 1"),
    (["controller=statespace", "controller.a=[[-1.0]]", "controller.b=[[1.0,0.0]]"],
     "a dynamic controller needs A, B and C; C missing"),
    # NaN and infinity
    (["controller=statespace", "controller.d=[[nan,1.0]]"], "controller.D holds 1 NaN or infinite entries"),
    (["controller=statespace", "controller.d=[[-inf,1.0]]"], "controller.D holds 1 NaN or infinite entries"),
    # nothing given, both given, unknown outputs
    (["controller=statespace"], "controller=statespace needs controller.file, or the matrices controller.d"),
    (["controller=statespace", "controller.outputs=[position_m,height_m]", "controller.d=[[1.0,1.0]]"],
     "controller.outputs: no signal 'height_m' in system 'smd' (signals: position_m, velocity_m_per_s, force_N, "),
    (["controller=lqg", "controller.outputs=[speed]"], "controller.outputs: no signal 'speed' in system 'smd'"),
    (["controller=statespace", "controller.outputs=[position_m,position_m]", "controller.d=[[1.0,1.0]]"],
     "controller.outputs names a signal twice"),
    # a sampled controller at another period
    (["controller=statespace", "controller.d=[[-1.0,-1.0]]", "controller.dt=0.01"],
     "its sample period dt = 0.01 s is not the loop's 0.008 s"),
    (["controller=statespace", "controller.d=[[-1.0,-1.0]]", "controller.dt=-1"],
     "controller.dt must be a positive sample period"),
    # bad LQG settings
    (["controller=lqg", "controller.sensor_noise=0"], "controller.sensor_noise must be finite and positive"),
    (["controller=lqg", "controller.process_noise=[1,2]"], "controller.process_noise must hold one intensity or 1"),
    (["controller=lqg", "controller.sensor_noise=[1,2,3]", "controller.outputs=[position_m]"],
     "controller.sensor_noise must hold one intensity or 1 (one per measured signal), got 3"),
]


@pytest.mark.parametrize(("args", "message"), CASES, ids=[" ".join(a) for a, _ in CASES])
def test_bad_controller_input_one_line(args, message, tmp_path, capsys):
    err = _refused(args, tmp_path=tmp_path, capsys=capsys)
    assert message in err, err


def test_a_missing_file_is_named(tmp_path, capsys):
    err = _refused(["controller=statespace", f"controller.file={tmp_path / 'nope.npz'}"], tmp_path=tmp_path,
                   capsys=capsys)
    assert f"controller.file: no file {tmp_path / 'nope.npz'}" in err, err


def test_a_file_without_the_arrays_names_what_it_holds(tmp_path, capsys):
    path = _npz(tmp_path, K=np.eye(2), gain=np.ones(2))
    err = _refused(["controller=statespace", f"controller.file={path}"], tmp_path=tmp_path, capsys=capsys)
    assert "no array A, B, C or D (found: K, gain)" in err, err


def test_a_file_with_bad_arrays_names_the_file_and_the_array(tmp_path, capsys):
    path = tmp_path / "ctl.mat"
    scipy.io.savemat(path, {"A": -np.eye(2), "B": np.ones((2, 2)), "C": np.ones((1, 3)), "Ts": PERIOD})
    err = _refused(["controller=statespace", f"controller.file={path}"], tmp_path=tmp_path, capsys=capsys)
    assert f"controller.file {path}: C must be 1 x 2 (shape), got 1 x 3" in err, err
    path = _npz(tmp_path, D=np.array([[np.nan, 0.0]]))
    err = _refused(["controller=statespace", f"controller.file={path}"], tmp_path=tmp_path, capsys=capsys)
    assert "D holds 1 NaN or infinite entries" in err, err


def test_a_file_and_matrices_in_the_config_are_refused(tmp_path, capsys):
    path = _npz(tmp_path, D=np.array([[-1.0, -1.0]]))
    err = _refused(["controller=statespace", f"controller.file={path}", "controller.d=[[1.0,1.0]]"],
                   tmp_path=tmp_path, capsys=capsys)
    assert "controller.file and controller.d both given" in err, err


def test_an_unreadable_file_is_refused(tmp_path, capsys):
    path = tmp_path / "ctl.npz"
    path.write_text("not a zip")
    err = _refused(["controller=statespace", f"controller.file={path}"], tmp_path=tmp_path, capsys=capsys)
    assert f"controller.file: cannot read {path}" in err, err


def _two_undamped_dofs(tmp_path, *, b) -> str:
    """Two decoupled undamped DOFs (1 and 2 rad/s)."""
    return _matrices_file(tmp_path, M=np.eye(2), K=np.diag([1.0, 4.0]), B=np.asarray(b, float), C=np.zeros((2, 2)))


@pytest.mark.parametrize("design", ["lqr", "dlqr", "lqg"])
def test_an_uncontrollable_undamped_mode_is_refused_for_lqr(design, tmp_path, capsys):
    model = _two_undamped_dofs(tmp_path, b=[[1.0], [0.0]])
    err = _refused(["system=matrices", model, f"controller={design}", "sim.horizon=1", "sim.samples=101"],
                   tmp_path=tmp_path, capsys=capsys)
    assert "not stabilisable" in err and "from its inputs" in err and "2j 1/s" in err, err


@pytest.mark.parametrize("discrete", ["true", "false"])
def test_an_undetectable_undamped_mode_is_refused_for_lqg(discrete, tmp_path, capsys):
    model = _two_undamped_dofs(tmp_path, b=[[1.0], [1.0]])
    err = _refused(["system=matrices", model, "controller=lqg", f"controller.discrete={discrete}",
                    "controller.outputs=[position_1_m]", "sim.horizon=1", "sim.samples=101"],
                   tmp_path=tmp_path, capsys=capsys)
    assert "is not detectable from controller.outputs (position_1_m)" in err and "2j 1/s" in err, err


def test_the_same_plant_with_both_modes_seen_runs(tmp_path):
    model = _two_undamped_dofs(tmp_path, b=[[1.0], [1.0]])
    _main(["system=matrices", model, "controller=lqg", "controller.outputs=[position_1_m,position_2_m]",
           "sim.horizon=1", "sim.samples=101"], tmp_path)
    runs = load_runs(tmp_path / "store")
    assert runs["status"].tolist() == ["ok"] and runs["controller"].tolist() == ["lqg"]


def test_an_unstable_controller_runs_and_its_status_says_unstable(tmp_path):
    _main(["controller=statespace", "controller.d=[[5.0]]", "controller.outputs=[position_m]",
           f"controller.dt={PERIOD}"], tmp_path)
    runs = load_runs(tmp_path / "store")
    assert runs["status"].tolist() == ["unstable"]
    assert "unstable" in runs["status_detail"].iloc[0]
