"""The worked example of docs "Your own controller" (issue 27, item 7, "from a file"): the
three-storey shear frame with an active mass driver, written by
``docs/examples/shear_frame/make_model.py``, under LQG from the floor displacements, run from
the example's own config folder (``-cd docs/examples/shear_frame experiment=shear_frame_lqg``).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from analysis.loaders import load_runs, load_states, load_totals
from pipeline.cli.app import main

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "docs" / "examples" / "shear_frame"


@pytest.fixture(scope="module")
def make_model():
    spec = importlib.util.spec_from_file_location("make_model", EXAMPLE / "make_model.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_model_script_writes_the_frame_by_hand(make_model, tmp_path):
    path = make_model.main([str(tmp_path / "frame.npz")])
    with np.load(path) as data:
        k1, k2, k3 = make_model.STOREY_STIFFNESS
        ka = make_model.AMD_STIFFNESS
        np.testing.assert_array_equal(data["K"], [[k1 + k2, -k2, 0, 0], [-k2, k2 + k3, -k3, 0],
                                                  [0, -k3, k3 + ka, -ka], [0, 0, -ka, ka]])
        np.testing.assert_array_equal(data["B"].ravel(), [0, 0, -1, 1])
        assert list(data["dof_names"]) == ["floor1", "floor2", "floor3", "amd"]


def test_the_worked_example_runs_from_its_config_folder(make_model, tmp_path):
    model = make_model.main([str(tmp_path / "frame.npz")])
    store = tmp_path / "store"
    main(["-cd", str(EXAMPLE), "experiment=shear_frame_lqg", f"system.file={model}", f"store.root={store}",
          "recording.enabled=false", f"hydra.run.dir={tmp_path / 'hydra'}"])
    runs = load_runs(store)
    row = runs.iloc[0]
    assert row["status"] == "ok", row["status_detail"]
    assert row["controller"] == "lqg" and row["sampled_loop"]
    assert row["residual_max_rel"] < 1e-9
    assert list(row["controller.outputs"]) == ["position_floor1_m", "position_floor2_m", "position_floor3_m"]
    totals = load_totals(store).set_index("primitive")
    # Every joule of the initial energy is accounted for over the whole transient:
    # dissipated by the structure's dampers, or taken (or given) by the actuator.
    w0 = row["initial_energy_J"]
    assert totals.loc["damping", "energy_total_J"] - totals.loc["force_amd", "energy_total_J"] == pytest.approx(
        w0, rel=1e-10)
    # The estimator's states are in the states table beside the plant's.
    channels = set(load_states(store)["channel"])
    assert {"estimate_position_floor3_m", "estimate_velocity_amd_m_per_s", "position_floor3_m"} <= channels
    # Observer-based control damps the frame: the least damped closed-loop mode is better
    # damped than the least damped of the open loop.
    import json

    info = json.loads(row["design_json"])
    poles = np.array(info["closed_loop_poles_real_per_s"]) + 1j * np.array(info["closed_loop_poles_imag_rad_per_s"])
    main(["-cd", str(EXAMPLE), "experiment=shear_frame_lqg", "controller=none", f"system.file={model}",
          f"store.root={tmp_path / 'open'}", "recording.enabled=false", f"hydra.run.dir={tmp_path / 'hydra2'}"])
    open_info = json.loads(load_runs(tmp_path / "open").iloc[0]["design_json"])
    open_poles = (np.array(open_info["closed_loop_poles_real_per_s"])
                  + 1j * np.array(open_info["closed_loop_poles_imag_rad_per_s"]))
    assert np.min(-poles.real / np.abs(poles)) > 2 * np.min(-open_poles.real / np.abs(open_poles))
