"""Mean power under random and harmonic disturbances (issue 16): against the closed form,
a seeded stochastic simulation, time-domain steady states, brute-force covariance
propagation; the balance of every mean-power run; bad input; the store's table."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from pipeline.control.designs import design_controller
from pipeline.core.primitives import Kind
from pipeline.dynamics.loop import build_loop
from pipeline.energy.disturbance import (DisturbanceConfig, DisturbanceInputs, extreme_disturbance_directions,
                                         harmonic_mean_powers, van_loan_integrals, white_noise_mean_powers)
from pipeline.systems.smd import build_smd
from tests.conftest import snapshot

#: Every mean-power run's balance (issue 16's acceptance), relative to the injected power.
BALANCE_RTOL = 1e-9


def smd_loop(*, design: str, zeta: float = 0.15, mass: float = 1.0, stiffness: float = 1.0,
             period: float = 0.008):
    model = build_smd(mass=mass, stiffness=stiffness, zeta=zeta)
    law = design_controller(design=design, model=model, period=period,
                            settings={"q": None, "r": 1.0, "poles": None, "discrete": True}, force_limit=None)
    inputs = DisturbanceInputs(names=("mass",), matrix=np.array([[0.0], [1.0 / mass]]),
                               velocity=np.array([[0.0, 1.0]]))
    return build_loop(model=model, law=law, period=period), inputs


def by_name(mean) -> dict[str, float]:
    return dict(zip(mean.names, mean.power_W))


# --------------------------------------------------------------------- (a) closed form
@pytest.mark.parametrize("zeta", [0.01, 0.15, 0.7, 2.0])
def test_open_loop_damper_takes_pi_s0_over_m_whatever_the_damping(zeta):
    # m x'' + c x' + k x = w, two-sided S0 over angular frequency: E[v^2] = pi S0 / (c m).
    s0, mass = 0.37, 2.5
    loop, inputs = smd_loop(design="none", zeta=zeta, mass=mass, stiffness=4.0)
    mean = white_noise_mean_powers(loop=loop, inputs=inputs, density=np.array([[s0]]))
    assert by_name(mean)["damper"] == pytest.approx(math.pi * s0 / mass, rel=1e-12)
    assert mean.injected_W == pytest.approx(math.pi * s0 / mass, rel=1e-14)
    assert mean.relative_residual < BALANCE_RTOL
    assert abs(by_name(mean)["mass"]) + abs(by_name(mean)["spring"]) < 1e-12 * mean.injected_W


# --------------------------------------------------------------------- (b) simulation
def test_white_noise_mean_powers_agree_with_a_seeded_stochastic_simulation():
    """Continuous LQR loop of the SMD under white noise, simulated exactly in
    distribution (each step's noise is Gaussian with the covariance of the integrated
    noise over the step, by Van Loan), 400 independent chains of 2500 steps of 0.02 s
    after 25 s of burn-in from rest. Per chain the time average of each power at the
    steps; the chains are independent, so their mean has the standard error
    ``std / sqrt(400)``. The exact mean lies within the 99.9 % interval (3.29 standard
    errors) for the damper, the source and the stored energy's rates (zero)."""
    s0, step, chains, burn, steps = 0.05, 0.02, 400, 1250, 2500
    loop, inputs = smd_loop(design="lqr")
    exact = white_noise_mean_powers(loop=loop, inputs=inputs, density=np.array([[s0]]))
    f = loop.generator
    g = inputs.matrix
    noise_cov, _ = van_loan_integrals(a=f, q=g @ (2 * math.pi * s0 * np.eye(1)) @ g.T, t=step)
    phi = scipy.linalg.expm(f * step)
    chol = np.linalg.cholesky(noise_cov)
    rng = np.random.default_rng(20261216)
    z = np.zeros((chains, 2))
    powers = [loop.signal_map.T @ p.power @ loop.signal_map for p in loop.model.primitives]
    sums = np.zeros((chains, len(powers)))
    for k in range(burn + steps):
        z = z @ phi.T + rng.standard_normal((chains, 2)) @ chol.T
        if k >= burn:
            sums += np.stack([np.einsum("ci,ij,cj->c", z, q, z) for q in powers], axis=1)
    per_chain = sums / steps
    estimate = per_chain.mean(axis=0)
    stderr = per_chain.std(axis=0, ddof=1) / math.sqrt(chains)
    names = list(exact.names)
    for name in ("damper", "force"):
        i = names.index(name)
        assert abs(estimate[i] - exact.power_W[i]) <= 3.29 * stderr[i], (name, estimate[i], exact.power_W[i], stderr[i])
        assert stderr[i] < 0.02 * abs(exact.power_W[i])  # the test has teeth: a 2 % interval
    assert exact.relative_residual < BALANCE_RTOL


def test_sampled_white_noise_agrees_with_brute_force_covariance_propagation():
    """The sampled loop's periodic covariance, propagated over 32 sub-steps per period
    (each exact: e^{Fh} P e^{F^T h} + Qc(h), the reset at every sample) until it repeats,
    and its power averaged over the period by Simpson's rule on each interval: equal to
    the discrete-Lyapunov and Van Loan answer to 1e-8."""
    s0 = 0.2
    loop, inputs = smd_loop(design="dlqr", zeta=0.05, period=0.05)
    exact = white_noise_mean_powers(loop=loop, inputs=inputs, density=np.array([[s0]]))
    f, period, jmat = loop.generator, loop.period, loop.reset_matrix
    g = np.vstack([inputs.matrix, [[0.0]]])
    sub = 32
    h = period / sub
    qc, _ = van_loan_integrals(a=f, q=g @ g.T * 2 * math.pi * s0, t=h)
    phi_h = scipy.linalg.expm(f * h)
    cov = np.zeros((3, 3))
    for _ in range(3000):  # about 20 time constants of the slowest mode
        cov = jmat @ cov @ jmat.T
        for _ in range(sub):
            cov = phi_h @ cov @ phi_h.T + qc
    cov = jmat @ cov @ jmat.T
    trace = []
    for _ in range(sub + 1):
        trace.append([float(np.sum(p.power * cov)) for p in loop.model.primitives])
        cov = phi_h @ cov @ phi_h.T + qc
    averaged = scipy.integrate.simpson(np.array(trace), dx=h, axis=0) / period
    for name in ("damper", "force"):
        i = exact.names.index(name)
        assert averaged[i] == pytest.approx(exact.power_W[i], rel=1e-8)


def test_van_loan_integrals_against_quadrature():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(3, 3)) - 2 * np.eye(3)
    q = rng.normal(size=(3, 3))
    q = q + q.T
    t = 0.7
    gram, weighted = van_loan_integrals(a=a, q=q, t=t)
    s = np.linspace(0, t, 2001)
    values = np.array([scipy.linalg.expm(a * x) @ q @ scipy.linalg.expm(a.T * x) for x in s])
    assert np.abs(gram - scipy.integrate.simpson(values, x=s, axis=0)).max() < 1e-10
    assert np.abs(weighted - scipy.integrate.simpson(values * (t - s)[:, None, None], x=s, axis=0)).max() < 1e-10


# --------------------------------------------------------------------- (c) harmonic
def _steady_average(*, loop, inputs, amplitude: float, omega: float, burn_s: float, periods: int, sub: int):
    """Time-domain steady state: the loop and the forcing's oscillator ``[cos; sin]`` as
    one linear system, stepped exactly (``expm``) from rest for ``burn_s``, then each
    primitive's power and the injected power ``w v`` at ``sub`` points per sample
    interval, averaged by Simpson's rule over ``periods`` common periods (resets at the
    sample instants of a sampled loop: left and right limits)."""
    f = loop.generator
    nz = f.shape[0]
    g = inputs.matrix if not loop.sampled else np.vstack([inputs.matrix, np.zeros((1, 1))])
    aug = np.zeros((nz + 2, nz + 2))
    aug[:nz, :nz] = f
    aug[:nz, nz] = g[:, 0] * amplitude
    aug[nz, nz + 1], aug[nz + 1, nz] = -omega, omega
    jmat = np.eye(nz + 2)
    jmat[:nz, :nz] = loop.reset_matrix
    lmap = loop.signal_map
    powers = [lmap.T @ p.power @ lmap for p in loop.model.primitives]
    velocity = inputs.velocity if not loop.sampled else np.hstack([inputs.velocity, [[0.0]]])
    interval = loop.period if loop.sampled else 2 * math.pi / omega / sub
    inner = sub if loop.sampled else 1
    h = interval / inner
    step = scipy.linalg.expm(aug * h)
    w = np.zeros(nz + 2)
    w[nz] = 1.0
    for _ in range(int(round(burn_s / interval))):
        w = jmat @ w
        for _ in range(inner):
            w = step @ w
    span = periods * (2 * math.pi / omega)
    total = np.zeros(len(powers) + 1)
    for _ in range(int(round(span / interval))):
        w = jmat @ w
        points = [w]
        for _ in range(inner):
            points.append(step @ points[-1])
        w = points[-1]
        z = np.array(points)[:, :nz]
        values = [np.einsum("ti,ij,tj->t", z, q, z) for q in powers]
        values.append(amplitude * np.array(points)[:, nz] * (z @ velocity[0]))
        total += scipy.integrate.simpson(np.array(values), dx=h, axis=1) if inner > 1 else \
            0.5 * h * (np.array(values)[:, 0] + np.array(values)[:, 1])
    return total / span


def test_harmonic_continuous_loop_against_a_time_domain_steady_state():
    """Continuous LQR loop, 1 N at 0.3 Hz: 60 s of transient (its slowest mode has
    decayed by e^-40), then the average over 4 forcing periods by the trapezoidal
    rule on 800 points per period (exact to rounding for a periodic integrand): equal
    to 1/2 Re(Z^H Q Z) to 1e-8 of the injected power."""
    loop, inputs = smd_loop(design="lqr")
    omega = 2 * math.pi * 0.3
    (exact,) = harmonic_mean_powers(loop=loop, inputs=inputs, amplitude=np.array([1.0]),
                                    frequencies_Hz=np.array([0.3]))
    got = _steady_average(loop=loop, inputs=inputs, amplitude=1.0, omega=omega, burn_s=60.0, periods=4, sub=800)
    scale = exact.injected_W
    for name in ("damper", "force"):
        i = exact.names.index(name)
        assert abs(got[i] - exact.power_W[i]) < 1e-8 * scale
    assert abs(got[-1] - exact.injected_W) < 1e-8 * scale
    assert exact.relative_residual < BALANCE_RTOL


def test_harmonic_sampled_loop_against_a_time_domain_steady_state():
    """Sampled dlqr loop (T = 0.008 s), forced at nu T = 1/350 (0.357 Hz): the response
    repeats every 350 samples; its average over those, Simpson's rule on 16 points per
    interval after 60 s of transient, equals the lifted Van Loan answer to 1e-7."""
    loop, inputs = smd_loop(design="dlqr")
    nu = 1.0 / (350 * loop.period)
    (exact,) = harmonic_mean_powers(loop=loop, inputs=inputs, amplitude=np.array([2.0]),
                                    frequencies_Hz=np.array([nu]))
    got = _steady_average(loop=loop, inputs=inputs, amplitude=2.0, omega=2 * math.pi * nu, burn_s=60.0,
                          periods=1, sub=16)
    scale = exact.injected_W
    for name in ("damper", "force"):
        i = exact.names.index(name)
        assert abs(got[i] - exact.power_W[i]) < 1e-7 * scale, (name, got[i], exact.power_W[i])
    assert abs(got[-1] - exact.injected_W) < 1e-7 * scale
    assert exact.relative_residual < BALANCE_RTOL


# --------------------------------------------------------------------- (e) balances
@pytest.mark.parametrize("design", ["dlqr", "energy_lqr", "lqr"])
def test_closed_loop_smd_mean_power_balance(design):
    loop, inputs = smd_loop(design=design, zeta=0.05)
    noise = white_noise_mean_powers(loop=loop, inputs=inputs, density=np.array([[1.0]]))
    assert noise.relative_residual < BALANCE_RTOL
    assert abs(noise.stored_W) < BALANCE_RTOL * noise.injected_W
    spectrum = harmonic_mean_powers(loop=loop, inputs=inputs, amplitude=np.array([1.0]),
                                    frequencies_Hz=np.geomspace(0.01, 40.0, 9))
    assert max(m.relative_residual for m in spectrum) < BALANCE_RTOL


@pytest.fixture(scope="module")
def disturbed_store(tmp_path_factory):
    """Both disturbance studies, small: the BPE tip harmonic over 25 frequencies (101
    samples, no stage tables) and three points of the SMD white-noise zeta sweep (one
    sweep id), written in-process as the command line writes them."""
    from pipeline.api import run_study

    root = tmp_path_factory.mktemp("disturbed") / "store"
    bpe = run_study(["+experiment=bpe_tip_harmonic", "disturbance.grid.start_Hz=5", "disturbance.grid.stop_Hz=1500",
                     "disturbance.grid.count=25", "sim.samples=101", "system.stages.root_locus=false",
                     "system.stages.bode=false"], store=str(root))
    smd = [run_study(["+experiment=zeta_sweep_noise", f"system.zeta={zeta}", "sim.samples=51",
                      "sweep_id=noise-sweep"], store=str(root)) for zeta in (0.0, 0.5, 1.0)]
    return root, bpe, smd


def test_bpe_tip_harmonic_run_balances_and_is_stored(disturbed_store):
    from analysis import load_mean_power, load_runs

    root, out, _ = disturbed_store
    rows = out.result.disturbance.rows
    assert len(rows) == 25
    assert max(r.relative_residual for r in rows) < BALANCE_RTOL
    assert all(abs(r.stored_W) < BALANCE_RTOL * r.injected_W for r in rows)
    table = load_mean_power(root, run_ids=[out.run_id])
    assert len(table) == 25 * len(out.result.study.model.primitives)
    assert set(table.frequency_Hz.round(9)) == {round(r.frequency_Hz, 9) for r in rows}
    src = table[table.primitive == "opamp_source"].sort_values("frequency_Hz")
    assert np.array_equal(src.mean_power_W.to_numpy(), [r.power_W[r.names.index("opamp_source")] for r in rows])
    assert np.allclose(src.share_of_injected, src.mean_power_W / src.injected_power_W)
    runs = load_runs(root, run_ids=[out.run_id])
    assert runs["mean_power_residual_rel"].iloc[0] < BALANCE_RTOL
    assert runs["disturbance.kind"].iloc[0] == "harmonic"
    assert math.isnan(runs["injected_power_W"].iloc[0])  # a grid: the rows have it



def test_a_harmonic_grid_is_a_series_over_frequency_in_the_run_recording(disturbed_store, tmp_path):
    """The run's recording holds every primitive's mean power and the injected power on a
    ``frequency_Hz`` timeline (``rerun rrd print -vv`` lists the entities and their index)."""
    import subprocess
    import sys
    from pathlib import Path

    from pipeline.io.recording import write_recording

    _, out, _ = disturbed_store
    path = write_recording(result=out.result, path=tmp_path / "run.rrd", run_id=out.run_id)
    rerun = Path(sys.executable).parent / "rerun"
    printed = subprocess.run([str(rerun), "rrd", "print", "-vv", str(path)], capture_output=True, text=True,
                             timeout=120)
    assert printed.returncode == 0, printed.stderr
    text = printed.stdout + printed.stderr
    assert "/mean_power/source/opamp_source" in text and "/mean_power/injected" in text
    assert "/mean_power/dissipator/output_resistor" in text and "index_name: frequency_Hz" in text

def test_smd_white_noise_runs_write_one_row_per_primitive_and_their_headline(disturbed_store):
    from analysis import load_mean_power, load_runs

    root, _, smd = disturbed_store
    s0 = 1.0e-3  # conf/experiment/zeta_sweep_noise.yaml
    for out in smd:
        table = load_mean_power(root, run_ids=[out.run_id])
        assert table.frequency_Hz.isna().all() and len(table) == 4
        assert table.injected_power_W.iloc[0] == pytest.approx(math.pi * s0, rel=1e-14)  # m = 1 kg
        runs = load_runs(root, run_ids=[out.run_id])
        assert runs["mean_power_residual_rel"].iloc[0] < BALANCE_RTOL
        assert out.status == "ok"
    zero = load_mean_power(root, run_ids=[smd[0].run_id]).set_index("primitive")
    # No damping: the source absorbs everything the noise injects.
    assert zero.loc["force", "share_of_injected"] == pytest.approx(-1.0, rel=1e-9)


def test_the_disturbance_figures_are_drawn_from_the_store(disturbed_store, tmp_path):
    from analysis.figures import DISTURBANCE_FIGURES, write_figures
    from tests.analysis.test_analysis_figures import assert_real_png

    root, _, _ = disturbed_store
    report = write_figures(root=root, out=tmp_path, names=DISTURBANCE_FIGURES, per_run=False)
    assert not report.failed, report.failed
    for name in DISTURBANCE_FIGURES:
        assert_real_png(report.written[name])


# --------------------------------------------------------------------- directions
def test_extreme_noise_directions_bound_every_direction():
    """Two independent forces on a 3-mass chain under dlqr: the share of the injected
    power the source absorbs along any unit direction lies between the generalized
    eigenvalues, which the returned directions attain."""
    from pipeline.systems.chain import SYSTEM as CHAIN, chain_spec, chain_model
    from pipeline.systems.base import SystemParts

    spec = chain_spec(masses=[1.0, 1.0, 1.0], stiffnesses=[1.0, 1.0, 1.0], dampings=None, zeta=0.05,
                      end_stiffness=0.0, end_damping=0.0, actuators=[1])
    model = chain_model(spec)
    parts = SystemParts(model=model, x0=np.zeros(6), ic_name="x", context=spec)
    inputs = CHAIN.disturbance_inputs(disturbance=DisturbanceConfig(), parts=parts).select(["mass_2", "mass_3"])
    law = design_controller(design="dlqr", model=model, period=0.01,
                            settings={"q": None, "r": 1.0, "poles": None, "discrete": True}, force_limit=None)
    loop = build_loop(model=model, law=law, period=0.01)
    ext = extreme_disturbance_directions(loop=loop, inputs=inputs, primitive=Kind.SOURCE)
    assert ext.smallest_share < ext.largest_share

    def share(w: np.ndarray) -> float:
        mean = white_noise_mean_powers(loop=loop, inputs=inputs, density=np.outer(w, w))
        return mean.supplied_W / mean.injected_W

    assert share(ext.largest) == pytest.approx(ext.largest_share, rel=1e-9)
    assert share(ext.smallest) == pytest.approx(ext.smallest_share, rel=1e-9)
    for angle in np.linspace(0, math.pi, 13):
        value = share(np.array([math.cos(angle), math.sin(angle)]))
        assert ext.smallest_share - 1e-12 <= value <= ext.largest_share + 1e-12


# --------------------------------------------------------------------- (d) bad input
BAD = [
    (["system=smd", "disturbance=white_noise", "disturbance.inputs=[wheel]"],
     "disturbance.inputs: unknown input 'wheel' for system 'smd' (available: mass)"),
    (["system=smd", "disturbance=white_noise", "disturbance.s0_N2_s_per_rad=-1"],
     "disturbance.s0_N2_s_per_rad must be a positive spectral density"),
    (["system=smd", "disturbance=harmonic", "disturbance.frequency_Hz=null"],
     "a harmonic disturbance needs disturbance.frequency_Hz or disturbance.grid"),
    (["system=smd", "disturbance=harmonic", "disturbance.frequency_Hz=62.5"],
     "is a multiple of the sampled loop's Nyquist frequency"),
    (["system=smd", "disturbance=white_noise", "disturbance.kind=pink"], "disturbance.kind must be one of"),
    (["system=chain", "disturbance=white_noise", "disturbance.inputs=[mass_1,mass_2]",
      "disturbance.s0_N2_s_per_rad=null", "disturbance.density_N2_s_per_rad=[[1,2],[2,1]]"],
     "must be positive semi-definite"),
    (["disturbance=harmonic", "disturbance.inputs=[point]"], "unknown input 'point' for system 'bpe'"),
]


@pytest.mark.parametrize("args, message", BAD, ids=[m[:30] for _, m in BAD])
def test_bad_disturbance_is_refused_with_one_line(args, message):
    from pipeline.cli.app import BadInput, validate

    with pytest.raises(BadInput) as info:
        validate(args)
    text = str(info.value)
    assert len(text.splitlines()) == 1 and message in text, text


def test_bad_disturbance_exits_2_and_writes_nothing(tmp_path, capsys, monkeypatch):
    from pipeline.cli.app import main

    monkeypatch.chdir(tmp_path)
    root = tmp_path / "store"
    args, message = BAD[1]
    with pytest.raises(SystemExit) as info:
        main([*args, f"store.root={root}", "recording=off", f"hydra.run.dir={tmp_path / 'hydra'}"])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and message in err, err
    assert snapshot(root) == {}
    assert not (tmp_path / "hydra").exists()


@pytest.mark.parametrize("option", ["none", "white_noise", "harmonic"])
def test_every_disturbance_option_composes_and_builds_for_the_smd(option):
    from pipeline.cli.app import validate

    validate(["system=smd", f"disturbance={option}"])
