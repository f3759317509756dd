"""Lumped networks from a netlist (``system=network``, :mod:`pipeline.systems.network`),
issue 27 item 2 and its acceptance: the SMD as a netlist gives ``system=smd``'s totals,
the chain netlist ``system=chain``'s, the series RLC circuit's free decay its closed form,
the piezo shunt's balance closes with its dissipation equal to the drop of stored energy,
and every two-port's port powers sum to zero at every sample.

The references are built here, independently of the plug-in: the other systems' own
models, closed forms, and state equations written by hand from each circuit's laws.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from pipeline.api import compose_config, run_study
from pipeline.core.primitives import Kind
from pipeline.study.build import build_study
from pipeline.study.result import execute_study
from pipeline.systems import network as nw

#: Largest accepted difference of a total, relative to the initial energy [-].
TOLERANCE = 1e-10

TOTAL_COLUMNS = ["energy_end_J", "energy_total_J", "energy_simpson_J"]


def _plain(overrides: list[str]) -> dict:
    from omegaconf import OmegaConf

    return OmegaConf.to_container(compose_config(overrides), resolve=True)


def _run_netlist(elements: dict, *, initial: dict | None = None, x0=None, overrides: tuple = ()):
    """A network study of the netlist ``elements`` (built as YAML would give it)."""
    cfg = _plain(["system=network", *overrides])
    cfg["system"]["elements"] = elements
    cfg["ic"]["initial"] = initial
    cfg["ic"]["x0"] = None if x0 is None else list(map(float, x0))
    return execute_study(build_study(cfg))


def _model(elements: dict):
    network = nw.assemble(nw.netlist_from_config(nw.NetworkSystemConfig(elements=elements)))
    return network, nw.network_model(network)


def _totals(result, names: dict[str, str]) -> dict[str, np.ndarray]:
    frame = result.totals_frame().set_index("primitive")
    return {names.get(p, p): frame.loc[p, TOTAL_COLUMNS].to_numpy(dtype=float) for p in frame.index}


def _assert_same_totals(got: dict, want: dict, *, scale: float) -> None:
    assert sorted(got) == sorted(want)
    for name, values in want.items():
        assert np.array_equal(np.isnan(got[name]), np.isnan(values)), name
        err = np.nanmax(np.abs(got[name] - values)) / scale
        assert err <= TOLERANCE, f"{name}: {got[name]} vs {values} ({err:.3g} of the initial energy)"


# --------------------------------------------------------------------- the SMD
SMD_NAMES = {"m": "mass", "k": "spring", "c": "damper", "f": "force"}


@pytest.mark.parametrize("design", ["dlqr", "lqr", "none"])
@pytest.mark.parametrize("mass, stiffness, damping, x0", [(1.0, 1.0, 0.3, [0.1, 0.0]),
                                                           (2.5, 7.0, 0.9, [-0.3, 0.4])])
def test_the_smd_netlist_gives_system_smds_totals(design, mass, stiffness, damping, x0):
    grid = ["sim.horizon=4", "sim.samples=401", f"controller={design}"]
    want = run_study(["system=smd", f"system.mass={mass}", f"system.stiffness={stiffness}", "system.zeta=null",
                      f"system.damping={damping}", "ic=smd_fig4_1", f"ic.x0=[{x0[0]},{x0[1]}]", *grid])
    got = run_study(["system=network", f"system.elements.m.value={mass}", f"system.elements.k.value={stiffness}",
                     f"system.elements.c.value={damping}", f"+ic.initial.m={x0[1]}", f"ic.initial.k={x0[0]}", *grid])
    scale = want.result.ledger.initial_energy_J
    assert got.runs["initial_energy_J"][0] == pytest.approx(scale, rel=1e-14)
    model = got.result.study.model
    assert model.state_names == ("displacement_k_m", "velocity_m_m_per_s")
    assert model.input_names == ("force_f_N",)
    np.testing.assert_array_equal(model.a, want.result.study.model.a)
    _assert_same_totals(_totals(got.result, SMD_NAMES), _totals(want.result, {}), scale=scale)
    z, z_ref = got.result.trajectory.z, want.result.trajectory.z
    assert np.abs(z - z_ref).max() <= 1e-12 * np.abs(z_ref).max()
    assert got.status == want.status == "ok"


def test_the_default_network_is_the_smd_and_records_its_netlist():
    out = run_study(["system=network", "controller=none"])
    runs = out.runs
    assert runs["n_elements"][0] == 4 and runs["n_nodes"][0] == 1
    assert list(runs["element_kinds"][0]) == ["mass", "spring", "damper", "force"]
    assert runs["system.elements.k.value"][0] == 1.0
    # No controller: the force source carries no power and is not listed.
    assert list(out.totals["primitive"]) == ["m", "k", "c"]


# --------------------------------------------------------------------- the chain
def _chain_netlist(masses, stiffnesses, dampings, *, end_stiffness=0.0, end_damping=0.0, actuators=()):
    """Element i joins mass i to mass i - 1 (1: the ground), as conf/system/chain.yaml."""
    elements = {}
    for i, (m, k, c) in enumerate(zip(masses, stiffnesses, dampings), start=1):
        below = "ground" if i == 1 else f"n{i - 1}"
        elements[f"m{i}"] = {"kind": "mass", "nodes": [f"n{i}"], "value": m}
        elements[f"k{i}"] = {"kind": "spring", "nodes": [f"n{i}", below], "value": k}
        elements[f"c{i}"] = {"kind": "damper", "nodes": [f"n{i}", below], "value": c}
    n = len(masses)
    if end_stiffness:
        elements["kend"] = {"kind": "spring", "nodes": [f"n{n}", "ground"], "value": end_stiffness}
    if end_damping:
        elements["cend"] = {"kind": "damper", "nodes": [f"n{n}", "ground"], "value": end_damping}
    for a in actuators:
        elements[f"f{a}"] = {"kind": "force", "nodes": [f"n{a}", "ground"]}
    return elements


def _chain_names(n: int) -> dict[str, str]:
    names = {"kend": "spring_end", "cend": "damper_end"}
    for i in range(1, n + 1):
        names.update({f"m{i}": f"mass_{i}", f"k{i}": f"spring_{i}", f"c{i}": f"damper_{i}", f"f{i}": f"force_{i}"})
    return names


def test_the_chain_netlist_gives_system_chains_totals():
    grid = ["sim.horizon=30", "sim.samples=3001", "controller=none"]
    want = run_study(["system=chain", "ic=chain_mass", *grid])
    got = run_study(["system=network_chain", *grid])
    scale = want.result.ledger.initial_energy_J
    _assert_same_totals(_totals(got.result, _chain_names(3)), _totals(want.result, {}), scale=scale)
    # The same velocities; the springs' displacements are differences of the positions.
    z, z_ref = got.result.trajectory.z, want.result.trajectory.z
    np.testing.assert_allclose(z[:, 3:6], z_ref[:, 3:6], rtol=0, atol=1e-12)
    np.testing.assert_allclose(z[:, :3], np.diff(np.c_[np.zeros(len(z)), z_ref[:, :3]], axis=1), rtol=0, atol=1e-12)


def test_an_uneven_chain_closed_by_an_end_spring_gives_the_chains_totals():
    """The end spring closes a loop of springs through the ground: its state is dependent
    (compatibility: the drifts sum to zero around the loop), so the network has the
    chain's 2 n states and the chain's energies."""
    masses, stiffnesses, dampings = [1.0, 2.0, 0.5, 1.5], [2.0, 1.0, 1.5, 3.0], [0.4, 0.3, 0.5, 0.2]
    x0 = np.random.default_rng(1).uniform(-0.1, 0.1, size=8)

    def text(values) -> str:
        return "[" + ",".join(repr(float(v)) for v in values) + "]"

    grid = ["sim.horizon=6", "sim.samples=601", "controller=none"]
    want = run_study(["system=chain", f"system.masses={text(masses)}", f"system.stiffnesses={text(stiffnesses)}",
                      "system.zeta=null", f"system.dampings={text(dampings)}", "system.end_stiffness=0.7",
                      "system.end_damping=0.1", "system.actuators=[1,3]", "ic=chain_mass", "ic.mass=null",
                      f"ic.x0={text(x0)}", *grid])
    elements = _chain_netlist(masses, stiffnesses, dampings, end_stiffness=0.7, end_damping=0.1, actuators=(1, 3))
    network, model = _model(elements)
    assert network.dependent == ["kend"] and model.n_states == 8
    drifts = np.diff(np.r_[0.0, x0[:4]])
    got = _run_netlist(elements, x0=np.r_[drifts, x0[4:]], overrides=tuple(grid))
    scale = want.result.ledger.initial_energy_J
    assert got.ledger.initial_energy_J == pytest.approx(scale, rel=1e-13)
    _assert_same_totals(_totals(got, _chain_names(4)), _totals(want.result, {}), scale=scale)
    # The dependent end spring's energy: 1/2 k_end x_4^2, with x_4 the sum of the drifts.
    stored = got.ledger.stored_J[:, list(got.ledger.storage_names).index("kend")]
    np.testing.assert_allclose(stored, 0.35 * got.trajectory.z[:, :4].sum(axis=1) ** 2, rtol=1e-12, atol=1e-18)


# --------------------------------------------------------------------- series RLC
@pytest.mark.parametrize("resistance", [10.0, 30.0])  # zeta 0.5 (oscillating) and 1.5 (overdamped)
def test_the_series_rlc_free_decay_follows_its_closed_form(resistance):
    out = run_study(["system=network_rlc", "controller=none", f"system.elements.R.value={resistance}"])
    r, ind, c, v0 = resistance, 0.01, 1e-4, 1.0
    alpha, omega0 = r / (2 * ind), 1 / math.sqrt(ind * c)
    omega_d = np.sqrt(complex(omega0 ** 2 - alpha ** 2))

    def voltage(t):
        return (v0 * np.exp(-alpha * t) * (np.cos(omega_d * t) + alpha * np.sin(omega_d * t) / omega_d)).real

    def current(t):  # i = C dv/dt, through L from p2 to p3
        return (-(v0 / (ind * omega_d)) * np.exp(-alpha * t) * np.sin(omega_d * t)).real

    ledger = out.ledger
    t = ledger.loc[ledger["primitive"] == "C", "time_s"].to_numpy()
    stored_c = ledger.loc[ledger["primitive"] == "C", "stored_J"].to_numpy()
    stored_l = ledger.loc[ledger["primitive"] == "L", "stored_J"].to_numpy()
    dissipated = ledger.loc[ledger["primitive"] == "R", "energy_J"].to_numpy()
    e0 = 0.5 * c * v0 ** 2
    np.testing.assert_allclose(stored_c, 0.5 * c * voltage(t) ** 2, rtol=0, atol=1e-12 * e0)
    np.testing.assert_allclose(stored_l, 0.5 * ind * current(t) ** 2, rtol=0, atol=1e-12 * e0)
    states = out.result.trajectory.z
    np.testing.assert_allclose(states[:, 0], current(t), rtol=0, atol=1e-10 * v0 / (ind * omega0))
    for k in (40, 133, 400):  # R i^2 integrated by adaptive quadrature of the closed form
        ref, _ = scipy.integrate.quad(lambda s: r * current(s) ** 2, 0.0, t[k], limit=200, epsabs=1e-16)
        assert dissipated[k] == pytest.approx(ref, rel=1e-9, abs=1e-13 * e0)
    assert out.status == "ok"


# --------------------------------------------------------------------- piezo shunt
def test_the_piezo_shunt_matches_its_state_equations_and_its_balance_closes():
    out = run_study(["system=network_piezo_shunt", "controller=none"])
    model = out.result.study.model
    m, k, c, theta, cp, ksc, ind, r = 10.0, 3e6, 63.0, 0.632, 2e-6, 1e6, 1.19, 240.0
    # By hand, states [x, i_L, v, V]: m x'' = -(k + ksc) x - c x' + Theta V + f, the
    # electrodes' charge balance Cp V' + Theta x' + i = 0, the shunt L i' = V - R i.
    a = np.array([[0, 0, 1, 0], [0, -r / ind, 0, 1 / ind], [-(k + ksc) / m, 0, -c / m, theta / m],
                  [0, -1 / cp, -theta / cp, 0]])
    b = np.array([[0], [0], [1 / m], [0]])
    assert model.state_names == ("displacement_k_m", "current_L_A", "velocity_m_m_per_s", "voltage_p_capacitance_V")
    np.testing.assert_allclose(model.a, a, rtol=1e-14, atol=0)
    full = run_study(["system=network_piezo_shunt", "controller=dlqr", "sim.samples=201", "sim.horizon=0.05"])
    np.testing.assert_allclose(full.result.study.model.b, b, rtol=1e-14, atol=0)

    ledger = out.ledger.pivot(index="time_s", columns="primitive", values="energy_J")
    stored = out.ledger.pivot(index="time_s", columns="primitive", values="stored_J")
    storages = ["m", "k", "p_capacitance", "p_stiffness", "L"]
    drop = stored[storages].iloc[0].sum() - stored[storages].sum(axis=1)
    e0 = out.result.ledger.initial_energy_J
    assert e0 == pytest.approx(0.5 * (k + ksc) * 0.001 ** 2, rel=1e-14)
    # The stack's stiffness moves with the structure's spring (parallel springs).
    np.testing.assert_allclose(stored["p_stiffness"], stored["k"] * ksc / k, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(ledger["R"] + ledger["c"], drop, rtol=0, atol=1e-12 * e0)
    assert out.runs["residual_max_J"][0] <= 1e-12 * e0
    # Coupling: what the structure gives the stack reaches the electrodes.
    np.testing.assert_allclose(ledger["p_coupling_mechanical"], -ledger["p_coupling_electrical"], atol=1e-12 * e0)

    # Without the structure's damper, the shunt alone takes the stored energy.
    bare = run_study(["system=network_piezo_shunt", "controller=none", "~system.elements.c"])
    frame = bare.ledger.pivot(index="time_s", columns="primitive", values="stored_J")
    drop = frame[storages].iloc[0].sum() - frame[storages].sum(axis=1)
    shunt = bare.ledger.pivot(index="time_s", columns="primitive", values="energy_J")["R"]
    np.testing.assert_allclose(shunt, drop, rtol=0, atol=1e-12 * e0)
    assert shunt.iloc[-1] > 0.9 * e0  # the tuned shunt takes most of it in 52 periods
    totals = bare.totals.set_index("primitive")
    assert totals.loc["R", "energy_total_J"] == pytest.approx(e0, rel=1e-10)


# --------------------------------------------------------------------- two-ports
def _circuit(kind: str, ratio: float) -> dict:
    """A voltage source behind R1 on the primary; C2 and R2 across the secondary."""
    return {
        "vs": {"kind": "voltage", "nodes": ["s", "ground"]},
        "R1": {"kind": "resistor", "nodes": ["s", "p1"], "value": 2.0},
        "T": {"kind": kind, "primary": ["p1", "ground"], "secondary": ["s1", "ground"], "value": ratio},
        "C2": {"kind": "capacitor", "nodes": ["s1", "ground"], "value": 0.5},
        "R2": {"kind": "resistor", "nodes": ["s1", "ground"], "value": 3.0},
    }


@pytest.mark.parametrize("kind, ratio", [("transformer", 4.0), ("transformer", -0.5), ("gyrator", 1.5)])
def test_transformer_and_gyrator_circuits_match_their_laws(kind, ratio):
    r1, c2, r2 = 2.0, 0.5, 3.0
    _, model = _model(_circuit(kind, ratio))
    if kind == "transformer":  # v1 = n v2, i2 = -n i1: C2 v2' = n (vs - n v2) / R1 - v2 / R2
        a, b = -(ratio ** 2 / r1 + 1 / r2) / c2, ratio / (r1 * c2)
    else:  # v1 = -r i2, v2 = r i1: C2 v2' = vs / r - (R1 / r^2 + 1 / R2) v2
        a, b = -(r1 / ratio ** 2 + 1 / r2) / c2, 1 / (ratio * c2)
    np.testing.assert_allclose(model.a, [[a]], rtol=1e-14)
    np.testing.assert_allclose(model.b, [[b]], rtol=1e-14)


def _voice_coil_netlist() -> dict:
    return {
        "m": {"kind": "mass", "nodes": ["a"], "value": 0.2},
        "k": {"kind": "spring", "nodes": ["a", "ground"], "value": 800.0},
        "c": {"kind": "damper", "nodes": ["a", "ground"], "value": 0.5},
        "vc": {"kind": "voice_coil", "electrical": ["e1", "ground"], "mechanical": ["a", "ground"], "value": 5.0},
        "Re": {"kind": "resistor", "nodes": ["e2", "e1"], "value": 4.0},
        "Le": {"kind": "inductor", "nodes": ["e3", "e2"], "value": 1e-3},
        "amp": {"kind": "voltage", "nodes": ["e3", "ground"]},
    }


def test_a_voice_coil_actuator_matches_its_state_equations():
    _, model = _model(_voice_coil_netlist())
    m, k, c, bl, re, le = 0.2, 800.0, 0.5, 5.0, 4.0, 1e-3
    # States [x, i, v], i through Le from e3 to e2 and on through Re and the coil to
    # ground: m v' = -k x - c v + Bl i (the coil's force on a), Le i' = u - Re i - Bl v
    # (the back emf across the coil).
    assert model.state_names == ("displacement_k_m", "current_Le_A", "velocity_m_m_per_s")
    a = np.array([[0, 0, 1], [0, -re / le, -bl / le], [-k / m, bl / m, -c / m]])
    np.testing.assert_allclose(model.a, a, rtol=1e-14, atol=1e-300)
    np.testing.assert_allclose(model.b, [[0], [1 / le], [0]], rtol=1e-14)


@pytest.mark.parametrize("name, ports", [
    ("transformer", ("T_primary", "T_secondary")),
    ("gyrator", ("T_primary", "T_secondary")),
    ("voice_coil", ("vc_electrical", "vc_mechanical")),
    ("piezo", ("p_coupling_electrical", "p_coupling_mechanical")),
])
def test_every_two_ports_powers_sum_to_zero_at_every_sample(name, ports):
    grid = ("sim.horizon=0.2", "sim.samples=401", "controller=dlqr")
    if name in ("transformer", "gyrator"):
        result = _run_netlist(_circuit(name, 1.7), initial={"C2": 1.0}, overrides=grid)
    elif name == "voice_coil":
        result = _run_netlist(_voice_coil_netlist(), initial={"k": 0.01, "m": 0.3}, overrides=grid)
    else:
        result = execute_study(build_study(_plain(["system=network_piezo_shunt", "controller=dlqr",
                                                   "sim.horizon=0.05", "sim.samples=401"])))
    ledger = result.ledger
    one, two = (ledger.power_W[:, ledger.names.index(port)] for port in ports)
    scale = np.abs(ledger.power_W).max()
    assert np.abs(one).max() > 1e-3 * scale  # power does pass through
    assert np.abs(one + two).max() <= 1e-13 * scale
    kinds = {p.name: p.kind for p in result.study.model.primitives}
    assert kinds[ports[0]] is kinds[ports[1]] is Kind.COUPLING
    assert result.status in ("ok",)


# --------------------------------------------------------------------- dependent storages
def test_an_inerter_between_two_masses_is_a_dependent_storage_with_its_exact_energy():
    m1, m2, b, k1, k2, c1 = 1.0, 0.5, 0.3, 4.0, 2.0, 0.2
    elements = {
        "m1": {"kind": "mass", "nodes": ["a"], "value": m1},
        "k1": {"kind": "spring", "nodes": ["a", "ground"], "value": k1},
        "c1": {"kind": "damper", "nodes": ["a", "ground"], "value": c1},
        "m2": {"kind": "mass", "nodes": ["b"], "value": m2},
        "k2": {"kind": "spring", "nodes": ["b", "a"], "value": k2},
        "b": {"kind": "inerter", "nodes": ["b", "a"], "value": b},
    }
    network, model = _model(elements)
    assert network.dependent == ["b"] and model.n_states == 4
    # By hand in positions: M = [[m1 + b, -b], [-b, m2 + b]].
    mass = np.array([[m1 + b, -b], [-b, m2 + b]])
    stiff = np.array([[k1 + k2, -k2], [-k2, k2]])
    damp = np.array([[c1, 0.0], [0.0, 0.0]])
    inv = np.linalg.inv(mass)
    a_ref = np.block([[np.zeros((2, 2)), np.eye(2)], [-inv @ stiff, -inv @ damp]])
    got = np.sort_complex(np.linalg.eigvals(model.a))
    np.testing.assert_allclose(got, np.sort_complex(np.linalg.eigvals(a_ref)), rtol=1e-12)
    result = _run_netlist(elements, initial={"k1": 0.1, "m2": 0.2}, overrides=("controller=none",))
    z = result.trajectory.z  # [x_k1, x_k2, v1, v2]
    stored = result.ledger.stored_J[:, list(result.ledger.storage_names).index("b")]
    np.testing.assert_allclose(stored, 0.5 * b * (z[:, 3] - z[:, 2]) ** 2, rtol=1e-12, atol=1e-18)
    assert np.abs(result.ledger.residual_J).max() <= 1e-13 * result.ledger.initial_energy_J


def test_springs_in_series_at_a_massless_node_share_one_force():
    elements = {
        "m": {"kind": "mass", "nodes": ["a"], "value": 2.0},
        "k1": {"kind": "spring", "nodes": ["a", "b"], "value": 3.0},
        "k2": {"kind": "spring", "nodes": ["b", "ground"], "value": 6.0},
        "c": {"kind": "damper", "nodes": ["a", "ground"], "value": 0.1},
    }
    network, model = _model(elements)
    assert network.dependent == ["k2"] and model.state_names == ("displacement_k1_m", "velocity_m_m_per_s")
    # k1 x1 = k2 x2, and the mass sees 3 * 6 / 9 = 2 N/m through the whole displacement.
    np.testing.assert_allclose(network.transform[:2, 0], [1.0, 0.5], rtol=1e-15)
    np.testing.assert_allclose(model.a, [[0, 1 / (1 + 3 / 6)], [-3.0 / 2.0, -0.05]], rtol=1e-14)
    x0 = nw.initial_state(network=network, ic=nw.NetworkInitialConfig(name="test", initial={"k2": 0.05}))
    np.testing.assert_allclose(x0, [0.1, 0.0], rtol=1e-15)
    with pytest.raises(Exception, match="break the constraints"):
        nw.initial_state(network=network, ic=nw.NetworkInitialConfig(name="test", initial={"k1": 0.1, "k2": 0.1}))


# --------------------------------------------------------------------- every example
@pytest.mark.parametrize("option", ["network", "network_chain", "network_shear_frame_tmd", "network_rlc",
                                    "network_piezo_shunt"])
def test_every_example_runs_and_balances(option):
    out = run_study([f"system={option}", "sim.samples=401"])
    assert out.status == "ok", out.status_detail
    e0 = out.result.ledger.initial_energy_J
    assert e0 > 0 and out.runs["residual_max_J"][0] <= 1e-11 * e0
    kinds = set(out.totals["kind"])
    assert {"storage", "dissipator", "source"} <= kinds


# --------------------------------------------------------------------- disturbances
def test_white_noise_on_the_chain_netlists_nodes_gives_the_chains_mean_powers():
    common = ["controller=none", "disturbance=white_noise", "disturbance.s0_N2_s_per_rad=0.002"]
    got = run_study(["system=network_chain", "disturbance.inputs=[n1,n3]", *common])
    want = run_study(["system=chain", "ic=chain_mass", "disturbance.inputs=[mass_1,mass_3]", *common])

    def mean_powers(out, names) -> dict:
        cols = out.result.mean_power_columns(run_id="")
        primitive = cols["primitive"]  # a categorical column: codes into levels
        return {names.get(primitive.levels[code], primitive.levels[code]): float(v)
                for code, v in zip(primitive.codes, cols["mean_power_W"])}

    a, b = mean_powers(got, _chain_names(3)), mean_powers(want, {})
    assert sorted(a) == sorted(b)
    scale = max(abs(v) for v in b.values())
    assert scale > 0 and all(abs(a[p] - b[p]) <= 1e-12 * scale for p in b)


def test_disturbances_are_offered_where_a_force_is_well_posed():
    elements = {
        "m": {"kind": "mass", "nodes": ["a"], "value": 1.0},
        "k1": {"kind": "spring", "nodes": ["a", "b"], "value": 3.0},  # b: massless, springs only
        "k2": {"kind": "spring", "nodes": ["b", "ground"], "value": 6.0},
        "kc": {"kind": "spring", "nodes": ["a", "c"], "value": 1.0},  # c: massless, its damper
        "c": {"kind": "damper", "nodes": ["c", "ground"], "value": 0.1},  # gives it a velocity u / c
    }
    network, model = _model(elements)
    assert network.disturbance_nodes == ("a",)
    # A force on the mass: E = [0, ..., 1/m] on its velocity, C_w its velocity.
    np.testing.assert_allclose(network.disturbance_matrix[:, 0], [0.0, 0.0, 1.0], atol=1e-15)
    np.testing.assert_allclose(network.disturbance_velocity[0], [0.0, 0.0, 1.0], atol=1e-15)


def test_a_transformers_isolated_secondary_and_a_shorted_voice_coil_match_their_laws():
    """Parts that do not reach ground take a reference node of their own."""
    n, r, c, ind = 3.0, 1.0, 1e-3, 1e-2
    _, model = _model({
        "vs": {"kind": "voltage", "nodes": ["p", "ground"]},
        "R": {"kind": "resistor", "nodes": ["p", "q"], "value": r},
        "T": {"kind": "transformer", "primary": ["q", "ground"], "secondary": ["s1", "s2"], "value": n},
        "C": {"kind": "capacitor", "nodes": ["s1", "s2"], "value": c},
        "L": {"kind": "inductor", "nodes": ["s1", "s2"], "value": ind},
    })
    # C v' = n (vs - n v) / R - i, L i' = v.
    np.testing.assert_allclose(model.a, [[0, 1 / ind], [-1 / c, -n ** 2 / (r * c)]], rtol=1e-14)
    np.testing.assert_allclose(model.b, [[0], [n / (r * c)]], rtol=1e-14)
    _, model = _model({
        "m": {"kind": "mass", "nodes": ["a"], "value": 1.0},
        "k": {"kind": "spring", "nodes": ["a", "ground"], "value": 1.0},
        "vc": {"kind": "voice_coil", "electrical": ["e1", "e2"], "mechanical": ["a", "ground"], "value": 2.0},
        "R": {"kind": "resistor", "nodes": ["e1", "e2"], "value": 3.0},
    })
    # The coil shorted through R damps the mass by Bl^2 / R.
    np.testing.assert_allclose(model.a, [[0, 1], [-1, -4.0 / 3.0]], rtol=1e-14)


def test_velocity_and_current_sources_match_their_laws():
    m, k, c = 2.0, 5.0, 0.4
    _, model = _model({
        "m": {"kind": "mass", "nodes": ["a"], "value": m},
        "k": {"kind": "spring", "nodes": ["a", "g"], "value": k},
        "c": {"kind": "damper", "nodes": ["a", "g"], "value": c},
        "base": {"kind": "velocity", "nodes": ["g", "ground"]},
    })
    # Base excitation, x = x_a - x_g: x' = v - u, m v' = -k x - c (v - u).
    assert model.input_names == ("velocity_base_m_per_s",)
    np.testing.assert_allclose(model.a, [[0, 1], [-k / m, -c / m]], rtol=1e-14)
    np.testing.assert_allclose(model.b, [[-1], [c / m]], rtol=1e-14)
    # The spring and damper pull the base towards the mass with k x + c (v - u), so the
    # source holding it to its velocity delivers -u (k x + c (v - u)).
    source = model.primitive("base")
    s = np.array([0.3, -0.2, 0.5])
    assert s @ source.power @ s == pytest.approx(-0.5 * (k * 0.3 + c * (-0.2 - 0.5)), rel=1e-14)
    _, model = _model({
        "i": {"kind": "current", "nodes": ["p"]},
        "C": {"kind": "capacitor", "nodes": ["p", "ground"], "value": 0.1},
        "R": {"kind": "resistor", "nodes": ["p", "ground"], "value": 20.0},
    })
    # C v' = u - v / R, and the source gives u v.
    np.testing.assert_allclose(model.a, [[-1 / (20.0 * 0.1)]], rtol=1e-14)
    np.testing.assert_allclose(model.b, [[1 / 0.1]], rtol=1e-14)
    s = np.array([3.0, 0.5])
    assert s @ model.primitive("i").power @ s == pytest.approx(1.5, rel=1e-14)


def test_a_massless_kelvin_voigt_node_is_first_order():
    _, model = _model({
        "k": {"kind": "spring", "nodes": ["a", "ground"], "value": 4.0},
        "c": {"kind": "damper", "nodes": ["a", "ground"], "value": 2.0},
        "f": {"kind": "force", "nodes": ["a"]},
    })
    # c x' + k x = u.
    np.testing.assert_allclose(model.a, [[-2.0]], rtol=1e-15)
    np.testing.assert_allclose(model.b, [[0.5]], rtol=1e-15)
