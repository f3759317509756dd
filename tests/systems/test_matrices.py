"""Structures from matrices (``system=matrices``, :mod:`pipeline.systems.matrices`),
issue 27 item 1 and its acceptance: a chain written to ``.npz``, ``.mat`` and ``.mtx``
gives the chain's totals; modal and Rayleigh damping give what the equivalent explicit
``C`` gives; the modal reduction keeps the retained modes' energies and reports the
dropped energy as a hand computation says.

Every model here is built by hand from its parameters (the chain's M, K, C, B from its
element lists), independently of the plug-ins.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.io
import scipy.linalg
import scipy.sparse

from analysis.loaders import load_runs
from pipeline.api import run_study
from pipeline.core.primitives import Kind
from tests.conftest import run_cli

#: Largest accepted difference of a role's totals, relative to the initial energy [-].
TOLERANCE = 1e-10

#: Short grids: the sampled loop's period stays 0.01 s.
GRID = ["sim.horizon=4", "sim.samples=401"]

#: Chains of the acceptance (the parameters of conf/system/chain.yaml's keys): uneven
#: masses and dampers with two actuators, and a uniform chain with element damping from
#: zeta, an end spring and damper and one actuator at the middle.
CHAINS = {
    "three_masses": dict(masses=[1.0, 2.0, 0.5], stiffnesses=[2.0, 1.0, 1.5], dampings=[0.4, 0.3, 0.5],
                         end_stiffness=0.0, end_damping=0.0, actuators=[1, 3]),
    "five_masses": dict(masses=[1.0] * 5, stiffnesses=[1.0] * 5, zeta=0.3, end_stiffness=0.5,
                        end_damping=0.2, actuators=[3]),
}


def _chain_matrices(chain: dict) -> dict[str, np.ndarray]:
    """The chain's M, K, C, B by hand from its elements (element i joins mass i to i - 1)."""
    m = np.asarray(chain["masses"], dtype=float)
    k = np.asarray(chain["stiffnesses"], dtype=float)
    if "zeta" in chain:
        c = 2.0 * chain["zeta"] * np.sqrt(k / m) * m
    else:
        c = np.asarray(chain["dampings"], dtype=float)
    n = m.size

    def assemble(values: np.ndarray, end: float) -> np.ndarray:
        out = np.zeros((n, n))
        for i, value in enumerate(values):
            out[i, i] += value
            if i > 0:
                out[i - 1, i - 1] += value
                out[i, i - 1] -= value
                out[i - 1, i] -= value
        out[-1, -1] += end
        return out

    b = np.zeros((n, len(chain["actuators"])))
    for j, mass_no in enumerate(chain["actuators"]):
        b[mass_no - 1, j] = 1.0
    return {"M": np.diag(m), "K": assemble(k, chain["end_stiffness"]),
            "C": assemble(c, chain["end_damping"]), "B": b}


def _list(values) -> str:
    return "[" + ",".join(repr(float(v)) for v in values) + "]"


def _chain_overrides(chain: dict) -> list[str]:
    out = ["system=chain", f"system.masses={_list(chain['masses'])}",
           f"system.stiffnesses={_list(chain['stiffnesses'])}",
           f"system.end_stiffness={chain['end_stiffness']}", f"system.end_damping={chain['end_damping']}",
           f"system.actuators=[{','.join(str(a) for a in chain['actuators'])}]"]
    if "zeta" in chain:
        out.append(f"system.zeta={chain['zeta']}")
    else:
        out += ["system.zeta=null", f"system.dampings={_list(chain['dampings'])}"]
    return out


def _role_totals(out) -> dict[str, np.ndarray]:
    """Per role (storage, dissipator, source): the sums of the totals' energies."""
    totals = out.totals
    columns = ["energy_end_J", "energy_total_J", "energy_simpson_J"]
    return {kind.value: totals.loc[totals["kind"] == kind.value, columns].to_numpy(dtype=float).sum(axis=0)
            for kind in (Kind.STORAGE, Kind.DISSIPATOR, Kind.SOURCE)}


def _assert_same_roles(got, want, *, scale: float) -> None:
    a, b = _role_totals(got), _role_totals(want)
    for role in a:
        # A loop that is not asymptotically stable has no whole-transient total (NaN).
        assert np.array_equal(np.isnan(a[role]), np.isnan(b[role])), (role, a[role], b[role])
        err = np.nanmax(np.abs(a[role] - b[role])) / scale
        assert err <= TOLERANCE, f"{role}: totals differ by {err:.3g} of the initial energy ({a[role]} vs {b[role]})"


def _matrices(path, *extra: str, x0=None, design: str = "dlqr"):
    ic = ["ic.mode=null", f"ic.x0={_list(x0)}"] if x0 is not None else []
    return run_study(["system=matrices", f"system.file={path}", f"controller={design}", *GRID, *ic, *extra])


def _x0(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-0.1, 0.1, size=2 * n)


# --------------------------------------------------------------------- the chain
@pytest.mark.parametrize("name", sorted(CHAINS))
@pytest.mark.parametrize("form", ["npz", "mat"])
def test_a_chain_from_its_matrices_gives_the_chains_totals(name, form, tmp_path):
    chain = CHAINS[name]
    mats = _chain_matrices(chain)
    n = mats["M"].shape[0]
    path = tmp_path / f"chain.{form}"
    if form == "npz":
        np.savez(path, **mats)
    else:
        scipy.io.savemat(path, mats)
    x0 = _x0(n)
    want = run_study([*_chain_overrides(chain), "controller=dlqr", *GRID, "ic=chain_mass", "ic.mass=null",
                      f"ic.x0={_list(x0)}"])
    got = _matrices(path, x0=x0)
    scale = want.result.ledger.initial_energy_J
    assert got.runs["initial_energy_J"][0] == pytest.approx(scale, rel=1e-12)
    _assert_same_roles(got, want, scale=scale)
    # The same states (the chain's names: DOFs named 1..n) and the same trajectory.
    assert got.result.study.model.state_names == want.result.study.model.state_names
    states = got.result.trajectory.z[:, :2 * n]
    assert np.abs(states - want.result.trajectory.z[:, :2 * n]).max() <= 1e-10 * np.abs(states).max()
    assert [*got.totals["primitive"]] == ["kinetic_energy", "strain_energy", "damping",
                                          *(f"force_{j + 1}" for j in range(len(chain["actuators"])))]
    assert got.status == "ok" and got.runs["damping_form"][0] == "matrix"
    assert got.runs["n_dof"][0] == n and len(got.runs["model_sha256"][0]) == 64


def test_names_from_the_file_or_the_config_name_states_inputs_and_sources(tmp_path):
    mats = _chain_matrices(CHAINS["three_masses"])
    np.savez(tmp_path / "named.npz", **mats, dof_names=np.array(["base", "mid", "top"]),
             input_names=np.array(["low", "high"]))
    scipy.io.savemat(tmp_path / "named.mat", {**mats, "dof_names": np.array(["base", "mid", "top"], dtype=object),
                                              "input_names": np.array(["low", "high"], dtype=object)})
    # A MATLAB char matrix (names padded to one length) as well as cells.
    scipy.io.savemat(tmp_path / "chars.mat", {**mats, "dof_names": np.array(["base", "mid", "top"]),
                                              "input_names": np.array(["low", "high"])})
    for path in (tmp_path / "named.npz", tmp_path / "named.mat", tmp_path / "chars.mat"):
        model = _matrices(path, "controller.r=2.0").result.study.model
        assert model.state_names == ("position_base_m", "position_mid_m", "position_top_m",
                                     "velocity_base_m_per_s", "velocity_mid_m_per_s", "velocity_top_m_per_s")
        assert model.input_names == ("force_low_N", "force_high_N")
        assert [p.name for p in model.primitives][-2:] == ["force_low", "force_high"]
    model = _matrices(tmp_path / "named.npz", "system.input_names=[a,b]").result.study.model
    assert model.input_names == ("force_a_N", "force_b_N")


# --------------------------------------------------------------------- damping forms
def _structure(n: int = 4, inputs: int = 2, seed: int = 3) -> dict[str, np.ndarray]:
    """A full (not diagonal) positive definite M and K, and a random B."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, n))
    mass = a @ a.T + n * np.eye(n)
    b = rng.normal(size=(n, n))
    stiffness = 5.0 * (b @ b.T + np.eye(n))
    return {"M": mass, "K": stiffness, "B": rng.normal(size=(n, inputs))}


def _modes(mats):
    omega_sq, phi = scipy.linalg.eigh(mats["K"], mats["M"])
    return omega_sq, phi


@pytest.mark.parametrize("zeta", [[0.02, 0.05, 0.1, 0.2], [0.05]], ids=["per_mode", "one_value"])
def test_modal_damping_gives_what_the_equivalent_explicit_c_gives(zeta, tmp_path):
    mats = _structure()
    omega_sq, phi = _modes(mats)
    ratios = np.resize(np.asarray(zeta), omega_sq.size)
    # C with Phi^T C Phi = diag(2 zeta omega): C = Phi^-T diag Phi^-1, Phi^-1 = Phi^T M.
    inv = np.linalg.inv(phi)
    explicit = inv.T @ np.diag(2.0 * ratios * np.sqrt(omega_sq)) @ inv
    np.savez(tmp_path / "bare.npz", **mats)
    np.savez(tmp_path / "damped.npz", **mats, C=0.5 * (explicit + explicit.T))
    x0 = _x0(4, seed=1)
    modal = _matrices(tmp_path / "bare.npz", f"system.zeta={_list(zeta)}", x0=x0)
    want = _matrices(tmp_path / "damped.npz", x0=x0)
    scale = want.result.ledger.initial_energy_J
    _assert_same_roles(modal, want, scale=scale)
    totals = modal.totals.set_index("primitive")
    names = [f"{kind}_mode_{j}" for j in range(1, 5) for kind in ("kinetic", "strain", "damping")]
    assert set(names) <= set(totals.index)
    # The whole model's terms are reported too, as the sums of the modes' (aggregates).
    explicit_totals = want.totals.set_index("primitive")
    for whole, kind in (("kinetic_energy", "kinetic"), ("strain_energy", "strain"), ("damping", "damping")):
        assert totals.loc[whole, "kind"] == "aggregate"
        per_mode = totals.loc[[f"{kind}_mode_{j}" for j in range(1, 5)], "energy_end_J"].sum()
        assert abs(totals.loc[whole, "energy_end_J"] - per_mode) <= TOLERANCE * scale
        assert abs(totals.loc[whole, "energy_end_J"] - explicit_totals.loc[whole, "energy_end_J"]) <= TOLERANCE * scale
    # Mode j's damping, by hand: the time integral of 2 zeta_j omega_j qdot_j^2.
    ledger = modal.result.ledger
    t = modal.result.trajectory.time_s
    qdot = (phi.T @ mats["M"] @ modal.result.trajectory.z[:, 4:8].T)  # (modes, N)
    for j in range(4):
        hand = np.trapezoid(2 * ratios[j] * np.sqrt(omega_sq[j]) * qdot[j] ** 2, t)
        channel = ledger.energy_J[-1, ledger.names.index(f"damping_mode_{j + 1}")]
        assert abs(hand - channel) <= 1e-4 * scale  # the trapezoid's own error on 401 samples
    assert modal.runs["damping_form"][0] == "modal"
    assert modal.runs["modal_damping_ratios"][0].tolist() == pytest.approx(ratios.tolist())


def test_rayleigh_damping_gives_what_alpha_m_plus_beta_k_explicit_gives(tmp_path):
    mats = _structure(n=5, inputs=1, seed=7)
    alpha, beta = 0.08, 0.004
    np.savez(tmp_path / "bare.npz", **mats)
    np.savez(tmp_path / "damped.npz", **mats, C=alpha * mats["M"] + beta * mats["K"])
    x0 = _x0(5, seed=2)
    got = _matrices(tmp_path / "bare.npz", f"system.rayleigh=[{alpha},{beta}]", x0=x0)
    want = _matrices(tmp_path / "damped.npz", x0=x0)
    _assert_same_roles(got, want, scale=want.result.ledger.initial_energy_J)
    assert got.runs["rayleigh_alpha_per_s"][0] == alpha and got.runs["rayleigh_beta_s"][0] == beta


# --------------------------------------------------------------------- reduction
def test_reduction_keeps_the_retained_modes_energies_when_x0_lies_in_them(tmp_path):
    mats = _structure(n=6, inputs=1, seed=11)
    omega_sq, phi = _modes(mats)
    np.savez(tmp_path / "model.npz", **mats)
    r = 3
    rng = np.random.default_rng(5)
    q0, qdot0 = rng.normal(size=r), rng.normal(size=r)
    x0 = 0.05 * np.concatenate([phi[:, :r] @ q0, phi[:, :r] @ qdot0])
    zeta = [0.01, 0.03, 0.05, 0.07, 0.09, 0.11]
    # No controller: modal damping keeps the modes apart, so the full model's retained
    # modes do exactly what the reduced model's modes do.
    full = _matrices(tmp_path / "model.npz", f"system.zeta={_list(zeta)}", x0=x0, design="none")
    reduced = _matrices(tmp_path / "model.npz", f"system.zeta={_list(zeta)}", f"system.n_modes={r}",
                        x0=x0, design="none")
    scale = full.result.ledger.initial_energy_J
    assert reduced.result.ledger.initial_energy_J == pytest.approx(scale, rel=1e-12)
    a, b = full.totals.set_index("primitive"), reduced.totals.set_index("primitive")
    kept = [f"{kind}_mode_{j}" for j in range(1, r + 1) for kind in ("kinetic", "strain", "damping")]
    assert set(b.index) == {*kept, "kinetic_energy", "strain_energy", "damping"}
    for name in kept:
        for column in ("energy_end_J", "energy_total_J"):
            assert abs(a.loc[name, column] - b.loc[name, column]) <= TOLERANCE * scale, (name, column)
    for name in (f"{kind}_mode_{j}" for j in range(r + 1, 7) for kind in ("kinetic", "strain", "damping")):
        assert abs(a.loc[name, "energy_total_J"]) <= TOLERANCE * scale  # nothing in the dropped modes
    runs = reduced.runs
    assert abs(runs["dropped_initial_energy_J"][0]) <= 1e-12 * scale
    assert runs["n_modes_retained"][0] == r
    assert reduced.result.study.model.state_names[0] == "modal_coordinate_1_m_sqrt_kg"


@pytest.mark.parametrize("damping", ["system.rayleigh=[0.05,0.002]", "system.zeta=0.04"])
def test_reduction_reports_the_dropped_energy_of_the_initial_state(damping, tmp_path):
    mats = _structure(n=6, inputs=2, seed=13)
    omega_sq, phi = _modes(mats)
    np.savez(tmp_path / "model.npz", **mats)
    r = 2
    x0 = _x0(6, seed=9)
    out = _matrices(tmp_path / "model.npz", damping, f"system.n_modes={r}", x0=x0)
    m, k = mats["M"], mats["K"]

    def energy(x, v):
        return 0.5 * v @ m @ v + 0.5 * x @ k @ x

    # By hand, in physical coordinates: project on the retained modes, x_r = Phi_r Phi_r^T M x.
    project = phi[:, :r] @ phi[:, :r].T @ m
    x, v = x0[:6], x0[6:]
    whole, kept = energy(x, v), energy(project @ x, project @ v)
    runs = out.runs
    assert runs["dropped_initial_energy_J"][0] == pytest.approx(whole - kept, rel=1e-9)
    assert runs["dropped_initial_energy_fraction"][0] == pytest.approx((whole - kept) / whole, rel=1e-9)
    assert out.result.ledger.initial_energy_J == pytest.approx(kept, rel=1e-10)
    assert "note: modal reduction to 2 of 6 modes dropped" in out.status_detail
    assert out.status == "ok"
    # The reduced model's states are the retained modes' coordinates of x0.
    q0 = phi[:, :r].T @ m @ x
    assert out.result.study.x0[:r] == pytest.approx(q0, rel=1e-10)


# --------------------------------------------------------------------- MatrixMarket
def test_matrix_market_files_give_what_the_npz_gives(tmp_path):
    mats = _chain_matrices(CHAINS["five_masses"])
    np.savez(tmp_path / "model.npz", **mats)
    folder = tmp_path / "mtx"
    folder.mkdir()
    for key, value in mats.items():
        # Sparse (coordinate) for the square matrices, as finite-element codes export them.
        scipy.io.mmwrite(folder / f"{key}.mtx", scipy.sparse.coo_matrix(value) if key != "B" else value)
    x0 = _x0(5, seed=4)
    want = _matrices(tmp_path / "model.npz", x0=x0)
    by_folder = _matrices(folder, x0=x0)
    mapping = ",".join(f"{key}:{folder / f'{key}.mtx'}" for key in mats)
    by_mapping = _matrices(f"{{{mapping}}}", x0=x0)
    scale = want.result.ledger.initial_energy_J
    for got in (by_folder, by_mapping):
        _assert_same_roles(got, want, scale=scale)
        assert got.runs["model_sha256"][0] == want.runs["model_sha256"][0]


# --------------------------------------------------------------------- the command line
def test_the_command_line_runs_a_model_file_and_stores_it(tmp_path):
    mats = _chain_matrices(CHAINS["three_masses"])
    np.savez(tmp_path / "model.npz", **mats)
    root = tmp_path / "store"
    proc = run_cli(["system=matrices", f"system.file={tmp_path / 'model.npz'}", "system.n_modes=2",
                    "sim.horizon=2", "sim.samples=201", f"store.root={root}",
                    f"hydra.run.dir={tmp_path / 'hydra'}"], cwd=Path(__file__).resolve().parents[2])
    assert proc.returncode == 0, proc.stderr
    runs = load_runs(root)
    assert len(runs) == 1 and runs["system"][0] == "matrices"
    assert runs["model_file"][0] == str(tmp_path / "model.npz") and runs["n_modes_retained"][0] == 2
    # The default ic (matrices) lies in mode 1: nothing dropped.
    assert abs(runs["dropped_initial_energy_J"][0]) <= 1e-12 * runs["initial_energy_J"][0]


# --------------------------------------------------------------------- sizes, disturbances
@pytest.mark.parametrize("form", ["npz", "npz_compressed", "mat", "mtx"])
def test_the_size_guard_reads_the_sizes_from_the_headers(form, tmp_path):
    from pipeline.systems.matrices import SYSTEM, MatricesSystemConfig

    mats = _structure(n=5, inputs=2)
    if form.startswith("npz"):
        path = tmp_path / "model.npz"
        (np.savez_compressed if form == "npz_compressed" else np.savez)(path, **mats)
    elif form == "mat":
        path = tmp_path / "model.mat"
        scipy.io.savemat(path, {**mats, "M": scipy.sparse.csc_matrix(mats["M"])})
    else:
        path = tmp_path / "mtx"
        path.mkdir()
        for key, value in mats.items():
            scipy.io.mmwrite(path / f"{key}.mtx", value)
    hint = SYSTEM.size_hint(system=MatricesSystemConfig(file=str(path), zeta=None, n_modes=None))
    assert (hint["states"], hint["inputs"], hint["channels"]) == (10, 2, 5)
    hint = SYSTEM.size_hint(system=MatricesSystemConfig(file=str(path), zeta=0.1, n_modes=3))
    assert (hint["states"], hint["inputs"], hint["channels"]) == (6, 2, 3 * 3 + 3 + 2)
    assert SYSTEM.size_hint(system=MatricesSystemConfig(file=str(tmp_path / "none.npz"))) is None


def test_white_noise_on_a_dof_gives_the_chains_mean_powers(tmp_path):
    chain = CHAINS["three_masses"]
    np.savez(tmp_path / "chain.npz", **_chain_matrices(chain))
    noise = ["disturbance=white_noise", "disturbance.s0_N2_s_per_rad=0.002"]
    want = run_study([*_chain_overrides(chain), "controller=dlqr", *GRID, *noise, "disturbance.inputs=[mass_2]"])
    got = run_study(["system=matrices", f"system.file={tmp_path / 'chain.npz'}", "controller=dlqr", *GRID,
                     *noise, "disturbance.inputs=[dof_2]"])
    for column in ("injected_power_W", "dissipated_mean_power_W", "source_mean_power_W"):
        a, b = got.runs[column][0], want.runs[column][0]
        assert abs(a - b) <= 1e-10 * abs(want.runs["injected_power_W"][0]), (column, a, b)


# --------------------------------------------------------------------- piezoelectric patches
def _piezo_structure() -> dict[str, np.ndarray]:
    """Three DOFs, one force input and two patches (coupling [N/V], capacitance [F])."""
    mats = _structure(n=3, inputs=1, seed=21)
    mats["Theta"] = np.array([[0.8, 0.0], [-0.3, 0.5], [0.1, -0.6]])
    mats["Cp"] = np.array([0.2, 0.4])
    return mats


def _hand_piezo_a(mats, *, zeta_c: np.ndarray, r1: float, r2: float, l2: float) -> np.ndarray:
    """The state matrix by hand, states [x; v; V_1; V_2; i_2]: patch 1 shunted by R, patch 2
    by R-L in series: M x'' + C x' + K x = Theta V, Cp V' = -Theta^T v - (V/R or i)."""
    m, k, th, cp = mats["M"], mats["K"], mats["Theta"], mats["Cp"]
    minv = np.linalg.inv(m)
    a = np.zeros((9, 9))
    a[:3, 3:6] = np.eye(3)
    a[3:6, :3] = -minv @ k
    a[3:6, 3:6] = -minv @ zeta_c
    a[3:6, 6] = minv @ th[:, 0]
    a[3:6, 7] = minv @ th[:, 1]
    a[6, 3:6] = -th[:, 0] / cp[0]
    a[6, 6] = -1.0 / (r1 * cp[0])
    a[7, 3:6] = -th[:, 1] / cp[1]
    a[7, 8] = -1.0 / cp[1]
    a[8, 7] = 1.0 / l2
    a[8, 8] = -r2 / l2
    return a


def test_shunted_patches_follow_the_hand_built_equations_and_balance(tmp_path):
    mats = _piezo_structure()
    alpha, beta = 0.05, 0.001
    np.savez(tmp_path / "piezo.npz", **mats)
    r1, r2, l2 = 3.0, 1.5, 0.8
    x0 = np.concatenate([_x0(3, seed=6), [0.01, 0.0, 0.0]])
    out = _matrices(tmp_path / "piezo.npz", f"system.rayleigh=[{alpha},{beta}]",
                    "system.patch_names=[p1,p2]",
                    f"system.patches={{p1:{{connection:shunt,r:{r1}}},p2:{{connection:shunt,r:{r2},l:{l2}}}}}",
                    x0=x0, design="none")
    model = out.result.study.model
    want = _hand_piezo_a(mats, zeta_c=alpha * mats["M"] + beta * mats["K"], r1=r1, r2=r2, l2=l2)
    assert np.abs(model.a - want).max() <= 1e-12 * np.abs(want).max()
    assert model.state_names[-3:] == ("patch_voltage_p1_V", "patch_voltage_p2_V", "shunt_current_p2_A")
    t = out.result.trajectory.time_s
    exact = np.array([scipy.linalg.expm(want * ti) @ x0 for ti in t[::50]])
    assert np.abs(out.result.trajectory.z[::50, :9] - exact).max() <= 1e-10 * np.abs(x0).max()
    assert out.status == "ok" and out.result.ledger.max_relative_residual <= 1e-9
    totals = out.totals.set_index("primitive")
    for name, kind in (("patch_p1_capacitance", "storage"), ("patch_p1_coupling", "coupling"),
                       ("patch_p1_shunt_resistor", "dissipator"), ("patch_p2_shunt_inductor", "storage"),
                       ("patch_p2_shunt_resistor", "dissipator")):
        assert totals.loc[name, "kind"] == kind
    # The shunt resistor's energy against the trapezoid of V^2 / R on the samples.
    volts = out.result.trajectory.z[:, 6]
    hand = np.trapezoid(volts ** 2 / r1, t)
    assert totals.loc["patch_p1_shunt_resistor", "energy_end_J"] == pytest.approx(hand, rel=1e-3)
    assert out.runs["patch_connections"][0].tolist() == ["shunt", "shunt"]


def test_an_open_patch_stiffens_the_structure_by_theta_theta_t_over_cp(tmp_path):
    mats = _piezo_structure()
    np.savez(tmp_path / "piezo.npz", **mats)
    out = _matrices(tmp_path / "piezo.npz", "system.zeta=0", "system.patches={1:{connection:open}}",
                    design="none")
    th, cp = mats["Theta"][:, 0], mats["Cp"][0]
    omega_sq = scipy.linalg.eigh(mats["K"] + np.outer(th, th) / cp, mats["M"], eigvals_only=True)
    poles = np.linalg.eigvals(out.result.study.model.a)
    assert poles.size == 6  # the open patch adds no state
    assert np.sort(np.abs(poles.imag))[::2] == pytest.approx(np.sqrt(omega_sq), rel=1e-9)
    # Under dlqr (Q = I on the six mechanical states) the open patch runs and balances.
    closed = _matrices(tmp_path / "piezo.npz", "system.zeta=0.02", "system.patches={1:{connection:open}}")
    assert closed.status == "ok" and closed.result.ledger.max_relative_residual <= 1e-9
    # Undamped and open: the stored energy stays, traded between the structure and Cp.
    ledger = out.result.ledger
    assert ledger.max_relative_residual <= 1e-9
    stored = ledger.stored_J[:, ledger.storage_names.index("patch_1_capacitance")]
    assert stored.max() > 1e-6 * ledger.initial_energy_J


def test_a_driven_patch_is_a_force_input_along_its_theta(tmp_path):
    mats = _piezo_structure()
    np.savez(tmp_path / "piezo.npz", **mats)
    as_force = {key: mats[key] for key in ("M", "K")}
    as_force["B"] = np.column_stack([mats["B"], mats["Theta"][:, 1]])
    np.savez(tmp_path / "force.npz", **as_force)
    x0 = _x0(3, seed=8)
    got = _matrices(tmp_path / "piezo.npz", "system.zeta=0.05", "system.patches={2:{connection:driven}}", x0=x0)
    want = _matrices(tmp_path / "force.npz", "system.zeta=0.05", x0=x0)
    assert got.result.study.model.input_names == ("force_1_N", "voltage_2_V")
    _assert_same_roles(got, want, scale=want.result.ledger.initial_energy_J)
    a, b = got.totals.set_index("primitive"), want.totals.set_index("primitive")
    assert a.loc["patch_2_source", "energy_end_J"] == pytest.approx(b.loc["force_2", "energy_end_J"], rel=1e-9)


def test_patches_in_modal_coordinates_give_what_the_physical_model_gives(tmp_path):
    mats = _piezo_structure()
    np.savez(tmp_path / "piezo.npz", **mats)
    x0 = np.concatenate([_x0(3, seed=12), [0.02, 0.001]])  # patch 2's V and i (patch 1 open: none)
    patches = "system.patches={1:{connection:open},2:{connection:shunt,r:2.0,l:0.5}}"
    # No controller: the modal model's dlqr weighs other states (modal coordinates).
    full = _matrices(tmp_path / "piezo.npz", "system.rayleigh=[0.02,0.002]", patches, x0=x0, design="none")
    modal = _matrices(tmp_path / "piezo.npz", "system.rayleigh=[0.02,0.002]", patches, "system.n_modes=3",
                      x0=x0, design="none")
    assert full.status == "ok" and modal.status == "ok"
    scale = full.result.ledger.initial_energy_J
    _assert_same_roles(modal, full, scale=scale)
    a, b = full.totals.set_index("primitive"), modal.totals.set_index("primitive")
    for name in ("patch_1_capacitance", "patch_1_coupling", "patch_2_shunt_inductor", "patch_2_shunt_resistor"):
        assert abs(a.loc[name, "energy_end_J"] - b.loc[name, "energy_end_J"]) <= TOLERANCE * scale, name
    assert abs(modal.runs["dropped_initial_energy_J"][0]) <= 1e-12 * scale


# --------------------------------------------------------------------- the BPE's beam
@pytest.mark.parametrize("suffix", [".mat", ".npz"])
def test_the_bpe_open_loop_from_its_matrices_gives_the_bpes_totals(suffix, tmp_path):
    """The BPE with its electrodes shorted (``system.loop=open``) is its modal M, K and C
    (C not symmetric: BEAM1.M's; its skew part does no work), its patches' Theta and Cp
    (shorted, the default connection) and no inputs, exported by
    :func:`pipeline.systems.bpe.export.bpe_model_arrays`."""
    from pipeline.api import compose_config
    from pipeline.study.spec import spec_from_config
    from pipeline.systems.bpe.export import bpe_model_arrays
    from pipeline.systems.matrices import write_model_file

    grid = ["sim.horizon=0.5", "sim.samples=501"]
    want = run_study(["system=bpe", "system.loop=open", *grid])
    study = want.result.study
    spec = spec_from_config(compose_config(["system=bpe", "system.loop=open"]))
    arrays = bpe_model_arrays(system=spec.system_config, ic=spec.ic_config)
    assert np.abs(arrays["C"] - arrays["C"].T).max() > 0  # the case this covers
    path = write_model_file(tmp_path / f"bpe{suffix}", arrays)
    got = run_study(["system=matrices", f"system.file={path}", "controller=none", *grid,
                     "ic.mode=null", f"ic.x0={_list(study.x0)}"])
    assert np.array_equal(got.result.study.model.a, study.model.a) or \
        np.abs(got.result.study.model.a - study.model.a).max() <= 1e-12 * np.abs(study.model.a).max()
    _assert_same_roles(got, want, scale=want.result.ledger.initial_energy_J)
    assert got.runs["patch_names"][0].tolist() == list(study.parts.context.patch_names)
    assert got.runs["patch_connections"][0].tolist() == ["shorted"] * len(study.parts.context.patch_names)
    a, b = got.totals.set_index("primitive"), want.totals.set_index("primitive")
    for mine, theirs in (("kinetic_energy", "beam_kinetic"), ("strain_energy", "beam_potential"),
                         ("damping", "beam_damping")):
        assert abs(a.loc[mine, "energy_end_J"] - b.loc[theirs, "energy_end_J"]) \
            <= TOLERANCE * want.result.ledger.initial_energy_J, mine
