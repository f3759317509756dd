"""A model of one's own from Python (:func:`pipeline.api.run_model`, issue 27 item 4): a
python-control ``StateSpace`` and a declaration of its components give what the command
line's route gives for the same model, and a dynamic controller's loop what an
independent simulation of the plant and controller gives.

The plants are built here by hand from their parameters (the SMD's and the chain's
element lists), independently of the plug-ins.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.linalg
from matplotlib.colors import to_hex

from pipeline.api import Dissipator, Source, Storage, run_model, run_study

#: Largest accepted difference of a total, relative to the initial energy [-].
TOLERANCE = 1e-10

TIME = np.linspace(0.0, 4.0, 401)


def _smd_plant(*, m: float = 1.0, k: float = 1.0, zeta: float = 0.15):
    c = 2.0 * zeta * np.sqrt(k / m) * m
    plant = control.ss([[0.0, 1.0], [-k / m, -c / m]], [[0.0], [1.0 / m]], [[1.0, 0.0], [0.0, 1.0], [0.0, c]],
                       np.zeros((3, 1)), states=["x", "v"], inputs=["F"], outputs=["position", "velocity", "f_c"])
    components = [Storage("mass", energy=m, of="v"), Storage("spring", energy=k, of="x"),
                  Dissipator("damper", effort="f_c", flow="v"), Source("force", effort="F", flow="v")]
    return plant, components


def _totals(out) -> dict[str, np.ndarray]:
    t = out.totals.set_index("primitive")
    return {name: t.loc[name, ["energy_end_J", "energy_total_J"]].to_numpy(dtype=float) for name in t.index}


def _assert_same(got, want, *, names: dict[str, str] | None = None) -> None:
    scale = want.result.ledger.initial_energy_J
    a, b = _totals(got), _totals(want)
    names = names or {name: name for name in b}
    assert set(names.values()) <= set(b) and set(names) <= set(a)
    for mine, theirs in names.items():
        err = np.nanmax(np.abs(a[mine] - b[theirs])) / scale
        assert err <= TOLERANCE, f"{mine}: {a[mine]} against {b[theirs]} ({err:.3g} of the initial energy)"


@pytest.mark.parametrize("design, extra", [("dlqr", ["controller.r=0.5"]), ("lqr", []), ("none", [])])
def test_the_smd_as_a_statespace_gives_the_smd_runs_totals(design, extra):
    plant, components = _smd_plant()
    want = run_study(["system=smd", f"controller={design}", *extra, "sim.horizon=4", "sim.samples=401",
                      "ic=smd", "ic.x0=[0.1,0.0]"])
    settings = {"r": 0.5} if extra else {}
    got = run_model(plant, components, controller=design, settings=settings, x0=[0.1, 0.0], time=TIME)
    _assert_same(got, want)
    assert got.status == want.status == "ok"
    assert np.array_equal(got.result.study.law.gain, want.result.study.law.gain)
    assert list(got.totals["primitive"]) == list(want.totals["primitive"])
    z_got, z_want = got.result.trajectory.z, want.result.trajectory.z
    assert np.abs(z_got - z_want).max() <= 1e-12
    # The frames: the totals as the store holds them, the ledger per sample.
    assert got.to_pandas("totals") is got.totals and got.runs.at[0, "system"] == "statespace"
    assert got.runs.at[0, "controller"] == design


def _chain(masses, stiffnesses, dampings, actuators):
    """The chain's M, K, C, B by hand (element i joins mass i to i - 1, element 1 to ground)."""
    n = len(masses)

    def assemble(values):
        out = np.zeros((n, n))
        for i, value in enumerate(values):
            out[i, i] += value
            if i > 0:
                out[i - 1, i - 1] += value
                out[i, i - 1] -= value
                out[i - 1, i] -= value
        return out

    b = np.zeros((n, len(actuators)))
    for j, mass_no in enumerate(actuators):
        b[mass_no - 1, j] = 1.0
    return np.diag(masses), assemble(stiffnesses), assemble(dampings), b


def _chain_model(masses, stiffnesses, dampings, actuators):
    """The chain as a StateSpace and one component per element, declared by their ports
    (springs and dampers on the elongation of their element, its rate)."""
    m, k, c, b = _chain(masses, stiffnesses, dampings, actuators)
    n = len(masses)
    minv = np.linalg.inv(m)
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-minv @ k, -minv @ c]])
    bb = np.vstack([np.zeros((n, b.shape[1])), minv @ b])
    states = [f"x{i + 1}" for i in range(n)] + [f"v{i + 1}" for i in range(n)]
    inputs = [f"F{j + 1}" for j in range(b.shape[1])]
    plant = control.ss(a, bb, np.eye(2 * n), np.zeros((2 * n, b.shape[1])), states=states, inputs=inputs,
                       outputs=[f"y_{s}" for s in states])
    components = [Storage(f"mass_{i + 1}", energy=masses[i], of=f"v{i + 1}") for i in range(n)]
    for i in range(n):
        stretch = {f"x{i + 1}": 1.0, **({f"x{i}": -1.0} if i else {})}
        rate = {f"v{i + 1}": 1.0, **({f"v{i}": -1.0} if i else {})}
        components.append(Storage(f"spring_{i + 1}", effort={key: stiffnesses[i] * value
                                                             for key, value in stretch.items()}, flow=rate))
        components.append(Dissipator(f"damper_{i + 1}", effort={key: dampings[i] * value
                                                                for key, value in rate.items()}, flow=rate))
    # Named as the chain names its actuators: by the mass they push.
    components += [Source(f"force_{a_}", effort=f"F{j + 1}", flow=f"v{a_}") for j, a_ in enumerate(actuators)]
    return plant, components


@pytest.mark.parametrize("design", ["dlqr", "lqr"])
def test_a_chain_as_a_statespace_gives_the_chain_runs_totals(design):
    masses, stiffnesses, dampings, actuators = [1.0, 2.0, 0.5], [2.0, 1.0, 1.5], [0.4, 0.3, 0.5], [1, 3]
    plant, components = _chain_model(masses, stiffnesses, dampings, actuators)
    x0 = np.random.default_rng(0).uniform(-0.1, 0.1, size=6)
    want = run_study(["system=chain", "system.masses=[1.0,2.0,0.5]", "system.stiffnesses=[2.0,1.0,1.5]",
                      "system.zeta=null", "system.dampings=[0.4,0.3,0.5]", "system.end_stiffness=0.0",
                      "system.end_damping=0.0", "system.actuators=[1,3]", f"controller={design}", "sim.horizon=4",
                      "sim.samples=401", "ic=chain_mass", "ic.mass=null", f"ic.x0=[{','.join(repr(float(v)) for v in x0)}]"])
    got = run_model(plant, components, controller=design, x0=x0, time=TIME)
    names = {f"{kind}_{i}": f"{kind}_{i}" for kind in ("mass", "spring", "damper") for i in (1, 2, 3)}
    names |= {"force_1": "force_1", "force_3": "force_3"}
    _assert_same(got, want, names=names)
    assert got.status == "ok"


def test_a_gain_and_a_static_statespace_give_the_designs_run():
    plant, components = _smd_plant()
    want = run_model(plant, components, controller="dlqr", x0=[0.1, 0.0], time=TIME)
    gain = want.result.study.law.gain
    as_gain = run_model(plant, components, controller=gain, sampled=True, x0=[0.1, 0.0], time=TIME)
    static = control.ss([], [], [], -gain, dt=TIME[1])
    as_statespace = run_model(plant, components, controller=static, measured=["x", "v"], x0=[0.1, 0.0], time=TIME)
    for got in (as_gain, as_statespace):
        _assert_same(got, want)
        assert got.result.study.law.sampled


def _observer_controller(plant, *, period: float | None):
    """An observer-based compensator from the position alone: LQR gain and a Kalman
    estimator (continuous, or both designed on the ZOH plant)."""
    a, b = plant.A, plant.B
    c = np.array([[1.0, 0.0]])
    if period is None:
        k, _, _ = control.lqr(a, b, np.eye(2), np.eye(1))
        l_gain, _, _ = control.lqe(a, np.eye(2), c, 0.1 * np.eye(2), 0.01 * np.eye(1))
        return control.ss(a - b @ k - l_gain @ c, l_gain, -k, np.zeros((1, 1)))
    sysd = control.c2d(control.ss(a, b, c, 0), period)
    k, _, _ = control.dlqr(sysd.A, sysd.B, np.eye(2), np.eye(1))
    l_gain, _, _ = control.dlqe(sysd.A, np.eye(2), sysd.C, 0.1 * np.eye(2), 0.01 * np.eye(1))
    # Predictor form: xhat[k+1] = A xhat + B u + L (y - C xhat), u = -K xhat.
    return control.ss(sysd.A - sysd.B @ k - l_gain @ sysd.C, l_gain, -k, np.zeros((1, 1)), period)


def test_a_continuous_dynamic_controller_gives_the_independent_simulation():
    plant, components = _smd_plant(zeta=0.02)
    ctl = _observer_controller(plant, period=None)
    xc0 = [0.02, -0.01]
    out = run_model(plant, components, controller=ctl, measured=["x"], x0=[0.1, 0.0], controller_x0=xc0, time=TIME)
    # Independently: the closed loop's matrix exponential on [x; x_c].
    a, b = plant.A, plant.B
    cl = np.block([[a, b @ ctl.C], [ctl.B @ np.array([[1.0, 0.0]]), ctl.A]])
    z0 = np.array([0.1, 0.0, *xc0])
    exact = np.array([scipy.linalg.expm(cl * t) @ z0 for t in TIME])
    assert np.abs(out.result.trajectory.z - exact).max() <= 1e-10
    assert out.status == "ok" and out.result.ledger.max_relative_residual <= 1e-9
    # The force's energy: the time integral of u v on the exact trajectory (the fine trapezoid).
    u = exact[:, 2:] @ ctl.C.T
    totals = out.totals.set_index("primitive")
    fine = np.linspace(0.0, 4.0, 40001)
    zf = np.array([scipy.linalg.expm(cl * t) @ z0 for t in fine[::10]])
    assert totals.loc["force", "energy_end_J"] == pytest.approx(
        np.trapezoid((zf[:, 2:] @ ctl.C.T)[:, 0] * zf[:, 1], fine[::10]), rel=1e-4)
    assert u.shape == (TIME.size, 1)
    # The controller's states are listed and store nothing.
    assert out.result.study.model.state_names[2:] == ("controller_x[0]", "controller_x[1]")
    assert set(totals.index) == {"mass", "spring", "damper", "force"}


def test_a_sampled_dynamic_controller_gives_the_independent_simulation():
    plant, components = _smd_plant(zeta=0.02)
    period = TIME[1]
    ctl = _observer_controller(plant, period=period)
    xc0 = np.array([0.02, -0.01])
    out = run_model(plant, components, controller=ctl, measured=["x"], x0=[0.1, 0.0], controller_x0=xc0, time=TIME)
    # Independently: step the plant's ZOH pair and the controller's difference equation.
    phi, gamma = (lambda e: (e[:2, :2], e[:2, 2:]))(scipy.linalg.expm(
        np.block([[plant.A, plant.B], [np.zeros((1, 3))]]) * period))
    x, xc, xs, us = np.array([0.1, 0.0]), xc0.copy(), [], []
    for _ in TIME:
        xs.append(x)
        y = x[:1]
        u = ctl.C @ xc + ctl.D @ y
        us.append(u)
        x, xc = phi @ x + gamma @ u, ctl.A @ xc + ctl.B @ y
    assert np.abs(out.result.trajectory.z[:, :2] - np.array(xs)).max() <= 1e-11
    # The held force's peak is the largest |u[k]| (the controller's held rates are no plant input).
    assert out.runs.at[0, "peak_input"] == pytest.approx(np.abs(us[:-1]).max(), rel=1e-9)
    assert out.status == "ok" and out.result.ledger.max_relative_residual <= 1e-9
    # Power balance over the plant only: the stored energy's fall is what the damper took
    # less what the force gave.
    led = out.result.ledger
    stored = led.stored_J.sum(axis=1)
    i_d, i_f = led.names.index("damper"), led.names.index("force")
    assert abs((stored[0] - stored[-1]) - (led.energy_J[-1, i_d] - led.energy_J[-1, i_f])) <= 1e-12


@pytest.mark.parametrize("change, words", [
    (dict(components=[Storage("mass", energy=1.0, of="v")]), "does not balance"),
    (dict(components=[Storage("mass", energy=1.0, of="vv")]), "no signal 'vv' (states: x, v; inputs: F"),
    (dict(components=[Storage("mass", energy=1.0, of="F")]), "of= reads an input"),
    (dict(components=[Storage("mass", energy=[[1.0, 2.0], [0.0, 1.0]])]), "energy is not symmetric"),
    (dict(components=[Storage("mass", energy=[[1.0, 0.0], [0.0, -1.0]])]), "not positive semi-definite"),
    (dict(components=[Storage("mass", energy=1.0)]), "say of which signal"),
    (dict(components=[Storage("a b", energy=1.0, of="v")]), "not a name of letters"),
    (dict(components=[Dissipator("d", effort="v", flow="v")]), "no Storage"),
    (dict(components=[Storage("s", effort="F", flow="v")]), "not the rate of change of an energy"),
    (dict(controller=np.ones((2, 2))), "a gain K must be 1 x 2"),
    (dict(controller="dlqrr"), "unknown controller design 'dlqrr'"),
    (dict(x0=[0.1]), "x0 must be 2 finite numbers"),
    (dict(time=[0.0, 0.1, 0.3]), "evenly spaced"),
    (dict(time=[0.5, 1.0]), "start at 0"),
    (dict(controller=control.ss([], [], [], [[-1.0, -1.0]], dt=0.5), measured=["x", "v"]), "not the time grid's 0.01 s"),
    (dict(controller=control.ss([], [], [], [[-1.0, -1.0]])), "must map the 3 measured signals"),
    (dict(controller="dlqr", settings={"rr": 1.0}), "unknown controller setting 'rr'"),
    (dict(controller="lqr", sampled=True), "sampled=True belongs to a gain K"),
    (dict(controller="lqr", measured=["x"]), "belong to a StateSpace controller"),
    (dict(controller=np.ones((1, 2)), settings={"r": 1.0}), "settings belong to a design's name"),
])
def test_bad_declarations_are_one_line(change, words):
    plant, components = _smd_plant()
    kwargs = dict(components=components, x0=[0.1, 0.0], time=TIME) | change
    with pytest.raises(ValueError) as info:
        run_model(plant, **kwargs)
    assert words in str(info.value) and "\n" not in str(info.value), str(info.value)


def test_a_storage_from_its_port_is_the_energy_form():
    """A spring declared by its port (force k x, flow v) is the one declared by its energy."""
    plant, components = _smd_plant()
    by_port = [components[0], Storage("spring", effort={"x": 1.0}, flow="v"), *components[2:]]
    a = run_model(plant, components, controller="dlqr", x0=[0.1, 0.0], time=TIME)
    b = run_model(plant, by_port, controller="dlqr", x0=[0.1, 0.0], time=TIME)
    _assert_same(b, a)
    spring = b.result.study.model.primitive("spring").storage
    assert np.abs(spring[:2, :2] - np.diag([1.0, 0.0])).max() <= 1e-12


def test_plot_draws_every_primitive_with_the_declared_colours():
    plant, components = _smd_plant()
    components[2] = Dissipator("damper", effort="f_c", flow="v", label="viscous damper", color="#123456")
    components[3] = Source("force", effort="F", flow="v", color="C3")  # the cycle's 4th: the spring's otherwise
    out = run_model(plant, components, controller="lqr", x0=[0.1, 0.0], time=TIME)
    fig = out.plot()
    power_ax, energy_ax = fig.axes
    labels = [line.get_label() for line in power_ax.get_lines()]
    assert labels == ["mass (storage)", "spring (storage)", "viscous damper (dissipator)", "force (source)"]
    colors = [line.get_color() for line in power_ax.get_lines()]
    assert colors[2] == "#123456" and colors[3] == "C3" and len(set(map(to_hex, colors))) == 4
    damper = energy_ax.get_lines()[2].get_ydata()
    assert damper[-1] == pytest.approx(out.totals.set_index("primitive").loc["damper", "energy_end_J"])


def test_a_general_structure_gives_what_system_matrices_gives_from_its_file(tmp_path):
    """A full (not diagonal) M, K and C, two inputs, declared as whole-model energies
    (matrices over the states) and ports on outputs: the API and the command line's
    system=matrices give the same totals per role."""
    rng = np.random.default_rng(8)
    n, m = 4, 2
    g = rng.normal(size=(n, n))
    mass = g @ g.T + n * np.eye(n)
    h = rng.normal(size=(n, n))
    stiffness = 5.0 * (h @ h.T + np.eye(n))
    damping = 0.02 * stiffness + 0.05 * mass
    influence = rng.normal(size=(n, m))
    np.savez(tmp_path / "model.npz", M=mass, K=stiffness, C=damping, B=influence)
    minv = np.linalg.inv(mass)
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-minv @ stiffness, -minv @ damping]])
    b = np.vstack([np.zeros((n, m)), minv @ influence])
    zero = np.zeros((n, n))
    # Outputs: the damping forces C v and the actuators' work-conjugate velocities B^T v.
    outputs = np.vstack([np.hstack([zero, damping]), np.hstack([np.zeros((m, n)), influence.T])])
    states = [f"x{i}" for i in range(n)] + [f"v{i}" for i in range(n)]
    plant = control.ss(a, b, outputs, np.zeros((n + m, m)), states=states, inputs=["u0", "u1"],
                       outputs=[f"f{i}" for i in range(n)] + ["w0", "w1"])
    # The damping's power v^T C v as a sum of ports: the force (C v)_i on the velocity v_i.
    components = [Storage("kinetic_energy", energy=np.block([[zero, zero], [zero, mass]])),
                  Storage("strain_energy", energy=np.block([[stiffness, zero], [zero, zero]])),
                  *(Dissipator(f"damping_{i}", effort=f"f{i}", flow=f"v{i}") for i in range(n))]
    components += [Source(f"force_{j + 1}", effort=f"u{j}", flow=f"w{j}") for j in range(m)]
    x0 = rng.uniform(-0.1, 0.1, size=2 * n)
    got = run_model(plant, components, controller="dlqr", x0=x0, time=TIME)
    want = run_study(["system=matrices", f"system.file={tmp_path / 'model.npz'}", "controller=dlqr",
                      "sim.horizon=4", "sim.samples=401", "ic.mode=null",
                      f"ic.x0=[{','.join(repr(float(v)) for v in x0)}]"])
    scale = want.result.ledger.initial_energy_J
    a_tot, b_tot = got.totals, want.totals
    for kind in ("storage", "dissipator", "source"):
        for column in ("energy_end_J", "energy_total_J"):
            x = a_tot.loc[a_tot["kind"] == kind, column].sum()
            y = b_tot.loc[b_tot["kind"] == kind, column].sum()
            assert abs(x - y) <= TOLERANCE * scale, (kind, column, x, y)
    assert got.status == want.status == "ok"


def test_an_unstable_gain_runs_and_says_so():
    plant, components = _smd_plant()
    out = run_model(plant, components, controller=np.array([[-3.0, -1.0]]), x0=[0.1, 0.0], time=TIME)
    assert out.status == "unstable" and "energy grows" in out.status_detail
    assert out.allocation is None and np.isnan(out.totals["energy_total_J"]).all()
