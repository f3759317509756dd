"""BPE closed loop (4 modes, 6000 steps): the exact ledger against the thesis' method and
python-control, on the same run (make bench).

- exact: this project's simulation and ledger, every channel with its gross split (both
  op-amp models), on a new system (set-up included) and on a known one;
- thesis: BEAM2.M's ``expm(A t) x0`` at every time step, then every power and
  Simpson's rule (BEAM3.M);
- python-control: ``initial_response`` for the states alone (the goal's yardstick), and
  with every power and the trapezoidal rule.

Printed: time ratios (in this process) and each method's energy error against the exact
figure at 4 s. Absolute times are labelled as such.
"""

from __future__ import annotations

import os

import control as ct
import numpy as np
import scipy.integrate
from hydra import compose, initialize_config_dir

from pipeline.cli.app import CONF_DIR
from pipeline.systems.bpe.study import constant_source_channels
from pipeline.config.schemas import register_configs
from pipeline.cli.memory import configure_allocator
from pipeline.energy.ledger import compute_ledger
from pipeline.energy.loop_energy import LoopEnergy
from pipeline.core.quadrature import simpson_cumulative
from pipeline.energy.thesis_method import thesis_expm_trajectory
from pipeline.dynamics.loop import build_loop
from pipeline.dynamics.simulate import simulate_loop
from pipeline.study.build import build_study
from tests.benchmarks.timing import best_of_interleaved

CHANNELS = ("beam_damping", "feedback_resistor", "output_resistor", "opamp_source")


def _study():
    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["recording=off"])
    return build_study(cfg)


def _reference_energies(*, a, x0, t, powers, digits=40):
    """Energies over [0, t] of each power matrix, in ``digits``-digit arithmetic."""
    import mpmath as mp

    mp.mp.dps = digits
    n = a.shape[0]
    am = mp.matrix(a.tolist())
    x0m = mp.matrix(list(map(float, x0)))
    xt = mp.expm(am * t) * x0m
    # vec(A^T W + W A) = L vec(W), row-major vec.
    lyap = mp.matrix(n * n, n * n)
    for i in range(n):
        for j in range(n):
            for k in range(n):
                lyap[i * n + j, k * n + j] += am[k, i]
                lyap[i * n + j, i * n + k] += am[k, j]
    inverse = mp.inverse(lyap)
    out = {}
    for name, q in powers.items():
        w = inverse * mp.matrix([-float(q[i, j]) for i in range(n) for j in range(n)])
        wm = mp.matrix(n, n)
        for i in range(n):
            for j in range(n):
                wm[i, j] = w[i * n + j]
        out[name] = float((x0m.T * wm * x0m)[0] - (xt.T * wm * xt)[0])
    return out




def test_bpe_exact_ledger_vs_thesis_and_python_control(benchmark):
    # The allocator settings every pipeline job runs with (python -m pipeline); they
    # apply to this whole process, python-control's and the thesis' method included.
    allocator = configure_allocator()
    study = _study()
    loop, model = study.loop, study.model
    powers = np.stack([p.power for p in model.primitives])
    names = [p.name for p in model.primitives]
    time_s = np.arange(study.samples) * loop.period

    def exact(*, fresh: bool = True):
        # Cold (the default): a new loop and a new LoopEnergy (nothing is kept anywhere
        # else), so the per-system set-up (transition matrix, eigendecomposition, Lyapunov
        # solutions, interval Gramians) is paid as a single run pays it. Warm: the same
        # loop again (another initial condition on a known system).
        energy = LoopEnergy(build_loop(model=model, law=study.law, period=loop.period)) if fresh else study.loop_energy
        traj = simulate_loop(loop=energy.loop, x0=study.x0, samples=study.samples)
        led = compute_ledger(loop_energy=energy, trajectory=traj)
        led, _ = constant_source_channels(ledger=led, model=model, trajectory=traj, integrator=energy.integrator,
                                          vcc="auto", iq=1e-6, resets=False)
        return led

    def thesis():
        x = thesis_expm_trajectory(a=loop.generator, x0=study.x0, time_s=time_s)
        p = np.einsum("ki,pij,kj->kp", x, powers, x)
        return simpson_cumulative(p, loop.period)[-1]

    sys = ct.ss(loop.generator, np.zeros((model.n_states, 1)), np.eye(model.n_states), 0)

    def python_control_states():
        return ct.initial_response(sys, T=time_s, X0=study.x0).states

    def python_control():
        x = python_control_states().T
        p = np.einsum("ki,pij,kj->kp", x, powers, x)
        return scipy.integrate.trapezoid(p, dx=loop.period, axis=0)

    led = benchmark.pedantic(exact, rounds=3, iterations=1)
    # Best of many: this machine's timings wander by tens of per cent between calls.
    # Each ratio is timed between its own two contenders, which alternate (see
    # best_of_interleaved), best of 30 each: a contender's time depends on what ran
    # just before it (the new-system ledger, best of 40 on 2026-12-15: 5.4 ms right
    # after itself, 6.7 ms after python-control's states, 6.3 to 7.1 ms after
    # python-control with its powers), so the goal's figure has each run right after
    # the other and no third one between. The same pair in turns of five calls (each
    # mostly after itself, as in a sweep of many designs) is printed beside it.
    goal, last = best_of_interleaved({"exact": exact, "states": python_control_states}, repeat=30)
    sweep, _ = best_of_interleaved({"exact": exact, "states": python_control_states}, repeat=8, run_length=5)
    known, _ = best_of_interleaved({"warm": lambda: exact(fresh=False), "states": python_control_states}, repeat=30)
    powers_too, last_ctrl = best_of_interleaved({"exact": exact, "ctrl": python_control}, repeat=30)
    t_exact, t_states = goal["exact"], goal["states"]
    t_warm, t_states_known = known["warm"], known["states"]
    t_exact_ctrl, t_ctrl = powers_too["exact"], powers_too["ctrl"]
    led, e_ctrl = last["exact"], last_ctrl["ctrl"]
    # The thesis' method against the ledger in turns as well (a quarter of a second a
    # call, so five rounds): timed on its own, a fast spell for one and a slow one for
    # the other moved this ratio by a third.
    thesis_pair, last_thesis = best_of_interleaved({"exact": exact, "thesis": thesis}, repeat=5)
    t_thesis, t_exact_thesis, e_thesis = thesis_pair["thesis"], thesis_pair["exact"], last_thesis["thesis"]
    cores = os.cpu_count()
    print(f"\n[BPE closed loop, 4 modes, {study.samples - 1} steps, {cores} cores; every ledger channel, "
          f"gross split, both op-amp models; pipeline allocator settings {'on' if allocator else 'unavailable'}]")
    print(f"  time ratio python-control initial_response (states alone) / exact ledger: {t_states / t_exact:.2f}"
          " (goal >= 1; new system, set-up included)")
    print(f"  ... the same, each timed mostly right after itself (turns of five calls, as in a sweep): "
          f"{sweep['states'] / sweep['exact']:.2f}")
    print(f"  ... the same against the exact ledger of another initial condition on a known system: "
          f"{t_states_known / t_warm:.2f}")
    print(f"  time ratio python-control (states + powers + trapezoid) / exact ledger: {t_ctrl / t_exact_ctrl:.2f}")
    print(f"  time ratio thesis method / exact ledger: {t_thesis / t_exact_thesis:.1f} (goal >= 30)")
    print(f"  absolute times: exact {1e3 * t_exact:.1f} ms (new system), {1e3 * t_warm:.1f} ms (known system); "
          f"python-control {1e3 * t_states:.1f} ms (states), {1e3 * t_ctrl:.1f} ms (with powers); "
          f"thesis {1e3 * t_thesis:.0f} ms")
    print(f"  exact ledger residual: {led.max_relative_residual:.2e} of the initial energy")
    # Reference energies at 4 s in 40-digit arithmetic (mpmath), without stepping:
    # E(0, t) = x0^T W x0 - x(t)^T W x(t), A^T W + W A = -Q, x(t) = expm(A t) x0.
    ref = _reference_energies(a=loop.generator, x0=study.x0, t=float(time_s[-1]),
                              powers={name: powers[names.index(name)] for name in CHANNELS})
    w0 = led.initial_energy_J
    worst_ratio = float("inf")
    for name in CHANNELS:
        i = names.index(name)
        err_x = abs(led.energy_J[-1, led.index(name)] - ref[name])
        err_t = abs(e_thesis[i] - ref[name])
        err_c = abs(e_ctrl[i] - ref[name])
        worst_ratio = min(worst_ratio, err_t / max(err_x, 1e-18 * w0))
        print(f"  {name:<18} {ref[name]:.12e} J; errors: exact ledger {err_x:.1e} J, thesis Simpson {err_t:.1e} J, "
              f"python-control+trapezoid {err_c:.1e} J")
    print(f"  Simpson error / exact-ledger error, worst channel: {worst_ratio:.1e} (goal >= 1e4)")
    assert led.max_relative_residual < 1e-9
    assert worst_ratio >= 1e4
