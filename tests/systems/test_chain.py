"""The chain of masses (``system=chain``, :mod:`pipeline.systems.chain`) and the control
designs for several inputs (:mod:`pipeline.control.designs`).

The chain of one mass must be the SMD bit for bit; longer chains with two actuators
must balance their ledgers, their allocations must match a long simulation, and bad
input must stop the CLI with one line.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from analysis.loaders import load_runs, load_states, load_totals
from pipeline.cli.app import main
from pipeline.control.base import ControllerError, discretize_zoh, energy_weight
from pipeline.control.designs import design_controller, registry
from pipeline.core.primitives import Kind, ModelError, check_conservation
from pipeline.energy.allocation import extreme_initial_conditions
from pipeline.study.build import build_study
from pipeline.study.result import execute_study
from pipeline.systems.chain import SYSTEM, ChainInitialConfig, build_chain, chain_spec, initial_state, mode_shapes
from pipeline.systems.smd import damping_coefficient
from tests.conftest import run_cli, smd_config, snapshot

ALL_DESIGNS = ("dlqr", "place", "lqr", "energy_lqr", "none")

#: Largest accepted ``max |residual| / initial energy`` of a ledger [-].
BALANCE_TOLERANCE = 1e-9

#: Sample period of the multi-mass studies [s].
PERIOD = 0.01

#: Two chains with two actuators each: uneven masses and dampers (3), and a uniform
#: chain with an end spring and damper and element damping from zeta (5).
CHAINS = {
    "three_masses": dict(masses=[1.0, 2.0, 0.5], stiffnesses=[2.0, 1.0, 1.5], dampings=[0.4, 0.3, 0.5],
                         actuators=[1, 3]),
    "five_masses": dict(masses=[1.0] * 5, stiffnesses=[1.0] * 5, zeta=0.3, end_stiffness=0.5,
                        end_damping=0.2, actuators=[2, 5]),
}


def chain_config(*, chain: dict, ic: dict, design: str = "dlqr", horizon: float = 30.0,
                 samples: int = 3001, **controller) -> dict:
    """A plain-dict configuration of a chain study (what Hydra would compose)."""
    system = {"name": "chain", "dampings": None, "zeta": None, "end_stiffness": 0.0, "end_damping": 0.0,
              "actuators": [1], **chain}
    return {
        "system": system,
        "controller": {"design": design, "q": None, "r": 1.0, "poles": None, "discrete": True,
                       "force_limit": None, **controller},
        "ic": {"name": "test", "mode": None, "amplitude": None, "mass": None, "displacement": None,
               "x0": None, **ic},
        "sim": {"horizon": horizon, "samples": samples},
        "store": {"root": "outputs/store"},
        "recording": {"enabled": False, "spawn": False, "application_id": "energyflow"},
        "experiment": None,
        "sweep_id": None,
    }


# --------------------------------------------------------------------------- n = 1
@pytest.mark.parametrize("x0", [(0.1, 0.0), (-1.0, -0.5)], ids=["fig4_1", "fig4_4"])
@pytest.mark.parametrize("design", ALL_DESIGNS)
def test_one_mass_chain_is_the_smd_bit_for_bit(design, x0):
    smd = execute_study(build_study(smd_config(controller__design=design, ic__x0=list(x0))))
    damping = damping_coefficient(mass=1.0, stiffness=1.0, zeta=0.15)
    chain = execute_study(build_study(chain_config(
        chain=dict(masses=[1.0], stiffnesses=[1.0], dampings=[damping], actuators=[1]),
        ic={"x0": list(x0)}, design=design, horizon=4.0, samples=501)))
    # No controller: no force source is listed (issue 25, item 10c).
    force = () if design == "none" else ("force",)
    assert chain.ledger.names == ("mass_1", "spring_1", "damper_1", *(f"{f}_1" for f in force))
    assert smd.ledger.names == ("mass", "spring", "damper", *force)
    for name in ("a", "b"):
        assert np.array_equal(getattr(chain.study.model, name), getattr(smd.study.model, name)), name
    assert np.array_equal(chain.study.law.gain, smd.study.law.gain)
    assert np.array_equal(chain.trajectory.z, smd.trajectory.z)
    for field in ("power_W", "energy_J", "energy_simpson_J", "stored_J", "residual_J",
                  "gross_supplied_J", "gross_absorbed_J", "sign_changes"):
        assert np.array_equal(getattr(chain.ledger, field), getattr(smd.ledger, field)), field
    assert smd.ledger.total_J is not None
    assert np.array_equal(chain.ledger.total_J, smd.ledger.total_J)
    assert smd.allocation is not None and chain.allocation is not None
    for field in ("matrices", "loop_matrices", "stored_energy"):
        assert np.array_equal(getattr(chain.allocation, field), getattr(smd.allocation, field)), field
    assert chain.status == smd.status == "ok"


# --------------------------------------------------------------------------- the model
def test_model_matrices_states_inputs_and_primitives():
    model = build_chain(masses=[1.0, 2.0, 0.5], stiffnesses=[2.0, 1.0, 1.5], dampings=[0.4, 0.3, 0.5],
                        end_stiffness=0.7, end_damping=0.1, actuators=[3, 1])
    assert model.state_names == ("position_1_m", "position_2_m", "position_3_m",
                                 "velocity_1_m_per_s", "velocity_2_m_per_s", "velocity_3_m_per_s")
    assert model.input_names == ("force_3_N", "force_1_N")
    stiffness = np.array([[3.0, -1.0, 0.0], [-1.0, 2.5, -1.5], [0.0, -1.5, 2.2]])
    damping = np.array([[0.7, -0.3, 0.0], [-0.3, 0.8, -0.5], [0.0, -0.5, 0.6]])
    mass = np.diag([1.0, 2.0, 0.5])
    np.testing.assert_allclose(model.a[3:, :3], -np.linalg.solve(mass, stiffness), rtol=1e-15)
    np.testing.assert_allclose(model.a[3:, 3:], -np.linalg.solve(mass, damping), rtol=1e-15)
    np.testing.assert_array_equal(model.b[3:], [[0.0, 1.0], [0.0, 0.0], [2.0, 0.0]])
    # Stored energy 1/2 x^T K x + 1/2 v^T M v, from the primitives.
    np.testing.assert_allclose(energy_weight(model), 0.5 * scipy.linalg.block_diag(stiffness, mass), rtol=1e-15)
    kinds = {p.name: p.kind for p in model.primitives}
    assert [n for n, k in kinds.items() if k is Kind.STORAGE] == [
        "mass_1", "mass_2", "mass_3", "spring_1", "spring_2", "spring_3", "spring_end"]
    assert [n for n, k in kinds.items() if k is Kind.DISSIPATOR] == ["damper_1", "damper_2", "damper_3", "damper_end"]
    assert [n for n, k in kinds.items() if k is Kind.SOURCE] == ["force_3", "force_1"]
    assert check_conservation(model).ok
    # A free end has no end primitives.
    free = build_chain(masses=[1.0, 1.0], stiffnesses=[1.0, 1.0], zeta=0.1)
    assert [p.name for p in free.primitives] == ["mass_1", "mass_2", "spring_1", "spring_2", "damper_1",
                                                 "damper_2", "force_1"]


def test_zeta_gives_each_element_the_smd_damping_coefficient():
    spec = chain_spec(masses=[1.0, 2.0], stiffnesses=[4.0, 3.0], zeta=0.2)
    expected = [damping_coefficient(mass=1.0, stiffness=4.0, zeta=0.2),
                damping_coefficient(mass=2.0, stiffness=3.0, zeta=0.2)]
    assert spec.dampings.tolist() == expected
    model = build_chain(masses=[1.0, 2.0], stiffnesses=[4.0, 3.0], zeta=0.2)
    assert model.parameters["dampings_N_s_per_m"] == expected
    assert model.parameters["zeta"] == 0.2


def test_every_parameter_is_a_declared_run_field():
    declared = {f.name for f in SYSTEM.run_fields}
    model = build_chain(masses=[1.0, 2.0], stiffnesses=[1.0, 1.0], dampings=[0.1, 0.1], actuators=[2])
    assert set(model.parameters) <= declared
    assert model.parameters["n_masses"] == 2
    assert model.parameters["actuators"] == [2.0]


@pytest.mark.parametrize("mode", [1, 2, 3, 4])
def test_mode_initial_condition_is_an_eigenvector_of_m_inverse_k(mode):
    spec = chain_spec(masses=[1.0, 2.0, 0.5, 1.5], stiffnesses=[2.0, 1.0, 1.5, 1.0], dampings=[0.1] * 4,
                      end_stiffness=0.7)
    amplitude = 0.05
    x0 = initial_state(spec=spec, ic=ChainInitialConfig(name="m", mode=mode, amplitude=amplitude))
    shape, velocity = x0[:4], x0[4:]
    assert np.all(velocity == 0.0)
    lead = np.argmax(np.abs(shape))
    assert shape[lead] == pytest.approx(amplitude, rel=1e-14)
    m_inv_k = np.linalg.solve(np.diag(spec.masses), spec.stiffness_matrix)
    eigenvalue = np.sort(np.linalg.eigvals(m_inv_k).real)[mode - 1]
    np.testing.assert_allclose(m_inv_k @ shape, eigenvalue * shape, rtol=0, atol=1e-13 * eigenvalue * amplitude)
    omega_sq, _ = mode_shapes(spec)
    assert omega_sq[mode - 1] == pytest.approx(eigenvalue, rel=1e-12)


def test_displaced_mass_initial_condition():
    spec = chain_spec(masses=[1.0, 1.0, 1.0], stiffnesses=[1.0, 1.0, 1.0], zeta=0.05)
    x0 = initial_state(spec=spec, ic=ChainInitialConfig(name="d", mass=2, displacement=-0.3))
    np.testing.assert_array_equal(x0, [0.0, -0.3, 0.0, 0.0, 0.0, 0.0])


# --------------------------------------------------------------------------- longer chains
def chain_study(*, name: str, design: str, x0: np.ndarray | None = None, horizon: float = 30.0):
    chain = CHAINS[name]
    ic = {"x0": list(map(float, x0))} if x0 is not None else {"mode": 1, "amplitude": 0.1}
    samples = int(round(horizon / PERIOD)) + 1
    return build_study(chain_config(chain=chain, ic=ic, design=design, horizon=horizon, samples=samples))


def decay_horizon(study) -> float:
    """A horizon after which the loop's stored energy is below about 1e-13 of its start [s]."""
    slowest = max(v for v in study.law.info["closed_loop_poles_real_per_s"] if v is not None)
    assert slowest < 0
    return PERIOD * math.ceil(15.0 / -slowest / PERIOD)


@pytest.mark.parametrize("design", ALL_DESIGNS)
@pytest.mark.parametrize("name", sorted(CHAINS))
def test_chain_ledger_balances_and_its_allocation_matches_a_long_simulation(name, design):
    study = chain_study(name=name, design=design)
    assert study.model.n_inputs == 2 and study.law.gain.shape == (2, study.model.n_states)
    result = execute_study(study)
    assert result.status == "ok", result.status_detail
    assert result.ledger.max_relative_residual < BALANCE_TOLERANCE
    if design != "none":
        # Both actuators act.
        forces = [result.ledger.index(f"force_{a}") for a in CHAINS[name]["actuators"]]
        assert all(np.abs(result.ledger.power_W[:, i]).max() > 0 for i in forces)
    else:  # no controller: no force source is listed (issue 25, item 10c)
        assert not any(n.startswith("force_") for n in result.ledger.names)
    allocation = result.allocation
    assert allocation is not None and allocation.balance_error() < 1e-9
    # The allocation's whole-transient totals against the exact ledger of a run long
    # enough for the stored energy to be gone (1e-13 of the initial energy).
    long = execute_study(chain_study(name=name, design=design, horizon=decay_horizon(study)))
    w0 = long.ledger.initial_energy_J
    assert long.ledger.stored_J[-1].sum() < 1e-12 * w0
    assert long.ledger.max_relative_residual < BALANCE_TOLERANCE
    totals = allocation.split(study.x0)
    np.testing.assert_allclose(totals, long.ledger.energy_J[-1], rtol=0, atol=1e-9 * w0)
    assert totals[[i for i, k in enumerate(allocation.kinds) if k is Kind.DISSIPATOR]].sum() > 0


@pytest.mark.parametrize("name", sorted(CHAINS))
def test_extreme_initial_conditions_of_each_source(name):
    study = chain_study(name=name, design="dlqr")
    allocation = execute_study(study).allocation
    n = study.model.n_states
    rng = np.random.default_rng(12)
    random_states = rng.normal(size=(500, n))
    for actuator in CHAINS[name]["actuators"]:
        source = f"force_{actuator}"
        extremes = extreme_initial_conditions(allocation=allocation, primitive=source)
        assert extremes.shares.shape == (n,) and not extremes.restricted
        assert np.all(np.diff(extremes.shares) >= 0)
        np.testing.assert_allclose(allocation.initial_energy(extremes.states), 1.0, rtol=1e-10)
        index = allocation.index(source)
        np.testing.assert_allclose(allocation.shares(extremes.states)[:, index], extremes.shares, atol=1e-10)
        shares = allocation.shares(random_states)[:, index]
        assert np.all(shares >= extremes.min_share - 1e-12) and np.all(shares <= extremes.max_share + 1e-12)
        assert extremes.max_share > extremes.min_share
    # The state that makes the first source absorb the most, simulated to the end.
    extremes = extreme_initial_conditions(allocation=allocation, primitive=f"force_{CHAINS[name]['actuators'][0]}")
    long = execute_study(chain_study(name=name, design="dlqr", x0=extremes.min_state,
                                     horizon=decay_horizon(study)))
    i = long.ledger.index(extremes.primitive)
    assert long.ledger.initial_energy_J == pytest.approx(1.0, rel=1e-10)
    assert long.ledger.energy_J[-1, i] == pytest.approx(extremes.min_share, abs=1e-9)


# --------------------------------------------------------------------------- designs
def test_design_table_and_an_unknown_design():
    # The thesis' designs are registered; the message names every registered one.
    assert set(ALL_DESIGNS) <= set(registry())
    model = build_chain(masses=[1.0, 1.0], stiffnesses=[1.0, 1.0], zeta=0.1, actuators=[1, 2])
    with pytest.raises(ControllerError) as info:
        design_controller(design="hinf", model=model, period=PERIOD)
    message = str(info.value)
    assert "\n" not in message and "'hinf'" in message
    assert all(name in message for name in registry())


@pytest.mark.parametrize("r", [0.5, 3.0])
def test_dlqr_with_two_inputs_weights_them_with_r_times_identity(r):
    model = build_chain(masses=[1.0, 2.0, 0.5], stiffnesses=[2.0, 1.0, 1.5], dampings=[0.4, 0.3, 0.5],
                        actuators=[1, 3])
    law = design_controller(design="dlqr", model=model, period=PERIOD, settings={"r": r})
    phi, gamma = discretize_zoh(a=model.a, b=model.b, period=PERIOD)
    rmat = r * np.eye(2)
    p = scipy.linalg.solve_discrete_are(phi, gamma, np.eye(6), rmat)
    expected = np.linalg.solve(rmat + gamma.T @ p @ gamma, gamma.T @ p @ phi)
    np.testing.assert_allclose(law.gain, expected, rtol=1e-8, atol=1e-12)
    assert law.info["r"] == r and law.sampled


def test_place_default_damps_every_mode_and_keeps_its_frequency():
    model = build_chain(**CHAINS["five_masses"])
    law = design_controller(design="place", model=model, period=PERIOD)
    closed = np.array(law.info["closed_loop_poles_real_per_s"]) + 1j * np.array(
        law.info["closed_loop_poles_imag_rad_per_s"])
    opened = np.linalg.eigvals(model.a)
    np.testing.assert_allclose(np.sort(np.abs(closed)), np.sort(np.abs(opened)), rtol=1e-8)
    damping_ratio = -closed.real / np.abs(closed)
    assert np.all(damping_ratio >= 0.7 - 1e-8)
    assert np.abs(law.gain).max() < 100.0


def test_place_default_on_a_free_floating_chain_moves_its_rigid_mode_to_minus_one_and_two():
    # No spring to the ground: a double pole at 0 (rigid-body motion) besides one mode.
    model = build_chain(masses=[1.0, 1.0], stiffnesses=[0.0, 1.0], dampings=[0.0, 0.1])
    law = design_controller(design="place", model=model, period=PERIOD)
    closed = np.array(law.info["closed_loop_poles_real_per_s"]) + 1j * np.array(
        law.info["closed_loop_poles_imag_rad_per_s"])
    real = np.sort(closed[np.abs(closed.imag) < 1e-9].real)
    np.testing.assert_allclose(real, [-2.0, -1.0], rtol=1e-8)
    pair = closed[closed.imag > 1e-9]
    np.testing.assert_allclose(np.abs(pair), [math.sqrt(2.0)], rtol=1e-8)
    np.testing.assert_allclose(-pair.real / np.abs(pair), [0.7], rtol=1e-8)


def test_place_with_too_many_far_poles_for_one_input_is_refused():
    model = build_chain(masses=[1.0, 1.25, 1.5, 1.75, 2.0], stiffnesses=[1.0] * 5, zeta=0.05, actuators=[3])
    with pytest.raises(ControllerError, match="cannot be placed accurately"):
        design_controller(design="place", model=model, period=PERIOD,
                          settings={"poles": list(-np.arange(1.0, 11.0))})


@pytest.mark.parametrize(("kwargs", "message"), [
    (dict(masses=[], stiffnesses=[]), "at least one mass"),
    (dict(masses=[1.0, -1.0], stiffnesses=[1.0, 1.0], zeta=0.1), "mass 2 must be positive"),
    (dict(masses=[1.0], stiffnesses=[1.0], dampings=[0.1], zeta=0.1), "exactly one of zeta"),
    (dict(masses=[1.0, 1.0], stiffnesses=[1.0, 0.0], zeta=0.1), "zeta needs positive stiffnesses"),
    (dict(masses=[1.0], stiffnesses=[1.0], dampings=[0.1], end_damping=-1.0), "end_damping must be non-negative"),
    (dict(masses=[1.0], stiffnesses=[1.0], zeta=0.1, actuators=[1.5]), "whole number"),
])
def test_bad_chain_parameters_raise_model_error(kwargs, message):
    with pytest.raises(ModelError, match=message):
        build_chain(**kwargs)


# --------------------------------------------------------------------------- the CLI
BAD_INPUTS = [
    (["system=chain", "system.masses=[1,0,1]"], "system.masses: mass 2 must be positive [kg], got 0.0"),
    (["system=chain", "system.stiffnesses=[1,1]"], "system.stiffnesses must hold one value per mass (3 [N/m]), got 2"),
    (["system=chain", "system.zeta=null", "system.dampings=[0.1,0.1]"], "system.dampings must hold one value per mass"),
    (["system=chain", "system.dampings=[0.1,0.1,0.1]"], "give exactly one of zeta"),
    (["system=chain", "system.stiffnesses=[1,-1,1]"], "element 2 must be non-negative"),
    (["system=chain", "system.masses=[]", "system.stiffnesses=[]"], "at least one mass"),
    (["system=chain", "system.actuators=[4]"], "system.actuators: mass 4 is out of range (the chain has masses 1 to 3)"),
    (["system=chain", "system.actuators=[1,1]"], "system.actuators lists mass 1 twice"),
    (["system=chain", "system.actuators=[]", "controller=dlqr"], "needs an input"),
    (["system=chain", "ic.mode=4"], "ic.mode must be between 1 and 3 (the chain has 3 masses), got 4"),
    (["system=chain", "ic=chain_mass", "ic.mass=0"], "ic.mass must be between 1 and 3"),
    (["system=chain", "ic=chain_mass", "ic.mode=1"], "give only one of mode, mass and x0"),
    (["system=chain", "ic=smd_fig4_1"], "ic.x0 must hold 6 values"),
    (["system=chain", "ic=bpe"], "is not an initial condition of the chain system"),
    (["system=chain", "controller=place", "controller.poles=[-1,-2]"], "controller.poles must hold 6 poles"),
    (["system=chain", "controller.r=0"], "controller.r must be positive definite"),
    (["system=chain", "controller=lqr", "controller.q=[1,1]"], "controller.q must have 6 diagonal entries"),
    (["system=chain", "system.masss=[1]"], "unknown key system.masss (did you mean system.masses? valid keys under system: "),
]


@pytest.mark.parametrize(("args", "message"), BAD_INPUTS, ids=[" ".join(a) for a, _ in BAD_INPUTS])
def test_bad_chain_input_one_line_exit_2_nothing_written(args, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    store = tmp_path / "store"
    before = snapshot(tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        main([*args, f"store.root={store}"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("error: ") and message in err, err
    assert snapshot(tmp_path) == before


def test_bad_chain_input_through_a_subprocess(tmp_path):
    proc = run_cli(["system=chain", "system.actuators=[0]", f"store.root={tmp_path / 'store'}"], cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "error: system.actuators: mass 0 is out of range (the chain has masses 1 to 3)"]
    assert not (tmp_path / "store").exists()


def test_chain_modes_experiment_writes_its_runs_row_and_a_recording(tmp_path):
    store = tmp_path / "store"
    proc = run_cli(["+experiment=chain_modes", f"store.root={store}", "recording.enabled=true"], cwd=tmp_path,
                   env={"RERUN": "on"})
    assert proc.returncode == 0, proc.stderr
    runs = load_runs(store)
    assert len(runs) == 1
    row = runs.iloc[0]
    assert row["system"] == "chain" and row["experiment"] == "chain_modes" and row["controller"] == "dlqr"
    assert row["status"] == "ok", row["status_detail"]
    assert row["ic"] == "chain_mode"
    assert row["n_masses"] == 3
    assert list(row["masses_kg"]) == [1.0, 1.0, 1.0]
    assert list(row["stiffnesses_N_per_m"]) == [1.0, 1.0, 1.0]
    assert list(row["dampings_N_s_per_m"]) == [0.1, 0.1, 0.1]
    assert list(row["actuators"]) == [1.0, 3.0]
    assert row["system.name"] == "chain" and row["experiment"] == "chain_modes"
    assert row["zeta"] == 0.05 and row["end_stiffness_N_per_m"] == 0.0
    assert len(row["natural_frequencies_Hz"]) == 3 and np.all(np.diff(row["natural_frequencies_Hz"]) > 0)
    assert row["residual_max_rel"] < BALANCE_TOLERANCE
    # Released in mode 1: the free end (mass 3) carries the amplitude, all at rest.
    assert list(row["x0"])[2] == pytest.approx(0.1) and list(row["x0"])[3:] == [0.0, 0.0, 0.0]
    rrd = Path(row["recording_path"])
    assert rrd.suffix == ".rrd" and rrd.is_file() and rrd.stat().st_size > 1000
    states = load_states(store, run_ids=[row["run_id"]])
    assert {"position_3_m", "velocity_1_m_per_s", "force_1_N", "force_3_N"} <= set(states["channel"].astype(str))
    totals = load_totals(store, run_ids=[row["run_id"]])
    sources = totals[totals["kind"] == "source"]
    assert sorted(sources["primitive"]) == ["force_1", "force_3"]
