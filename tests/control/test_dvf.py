"""Direct velocity feedback (``controller=dvf``, issue 26 item 3) against closed loops
derived by hand.

- SMD, ``m x'' + c x' + k x = u`` with ``u = -g x'``: the closed loop is
  ``m x'' + (c + g) x' + k x = 0``; its poles are the roots of ``m s^2 + (c + g) s + k``.
  The source's power is ``u v = -g v^2``: over ``[0, T]`` it absorbs
  ``g int v^2 dt``, computed here from the hand-built closed loop by a Lyapunov equation.
  Sampled: the held force ``u_k = -g v(t_k)`` does work ``u_k (x_{k+1} - x_k)`` over
  each period.
- Chain with forces at masses ``a_j``: ``A_cl = A`` with ``g_j / m_{a_j}`` subtracted at
  ``(v_{a_j}, v_{a_j})``: each actuator is a damper to the ground at its mass.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
import yaml

from pipeline.control.base import ControllerError
from pipeline.control.designs import design_controller, registry, settings_schema
from pipeline.study.build import build_study
from pipeline.study.result import execute_study
from pipeline.systems.chain import build_chain
from pipeline.systems.smd import build_smd, damping_coefficient
from tests.conftest import smd_config

ROOT = Path(__file__).resolve().parents[2]
MASS, STIFFNESS, ZETA = 1.0, 1.0, 0.15
DAMPING = damping_coefficient(mass=MASS, stiffness=STIFFNESS, zeta=ZETA)


def dvf_config(*, gain, discrete: bool, horizon: float = 4.0, samples: int = 501, x0=(0.1, 0.0)) -> dict:
    cfg = smd_config(controller__design="dvf", controller__gain=gain, controller__discrete=discrete,
                     ic__x0=list(x0))
    cfg["sim"] = {"horizon": horizon, "samples": samples}
    return cfg


def smd_closed_loop(g: float) -> np.ndarray:
    """By hand: x'' = -(k x + (c + g) x') / m."""
    return np.array([[0.0, 1.0], [-STIFFNESS / MASS, -(DAMPING + g) / MASS]])


def test_dvf_is_registered_with_its_yaml_and_settings():
    assert "dvf" in registry()
    assert {"gain", "discrete"} <= {f.name for f in dataclasses.fields(settings_schema())}
    body = yaml.safe_load((ROOT / "conf" / "controller" / "dvf.yaml").read_text())
    assert body["design"] == "dvf" and body["gain"] > 0


@pytest.mark.parametrize("g", [0.3, 2.0, 5.0])
def test_smd_continuous_closed_loop_poles_are_those_of_the_added_damper(g):
    study = build_study(dvf_config(gain=g, discrete=False))
    law = study.law
    assert not law.sampled
    assert np.array_equal(law.gain, [[0.0, g]])
    expected = np.sort_complex(np.roots([MASS, DAMPING + g, STIFFNESS]))
    got = np.sort_complex(np.array(law.info["closed_loop_poles_real_per_s"])
                          + 1j * np.array(law.info["closed_loop_poles_imag_rad_per_s"]))
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
    a_cl = study.model.a - study.model.b @ law.gain
    np.testing.assert_allclose(a_cl, smd_closed_loop(g), rtol=0, atol=1e-15)


@pytest.mark.parametrize("g", [0.5, 3.0])
def test_smd_continuous_source_absorbs_g_times_the_integral_of_v_squared(g):
    horizon, x0 = 6.0, np.array([-1.0, -0.5])
    result = execute_study(build_study(dvf_config(gain=g, discrete=False, horizon=horizon, samples=601,
                                                  x0=x0)))
    ledger = result.ledger
    # int_0^T x x^T dt = X - e^{A^T T} X e^{A T}, A^T X + X A = -e_v e_v^T (v = x[1]).
    a_cl = smd_closed_loop(g)
    weight = np.diag([0.0, 1.0])
    x_inf = scipy.linalg.solve_continuous_lyapunov(a_cl.T, -weight)
    e_t = scipy.linalg.expm(a_cl * horizon)
    v2 = float(x0 @ (x_inf - e_t.T @ x_inf @ e_t) @ x0)
    force, damper = ledger.index("force"), ledger.index("damper")
    assert ledger.energy_J[-1, force] == pytest.approx(-g * v2, rel=1e-9)
    assert ledger.energy_J[-1, damper] == pytest.approx(DAMPING * v2, rel=1e-9)
    # The source only absorbs, and over the whole transient it takes g / (c + g) of W0.
    assert ledger.gross_supplied_J[force] == 0.0
    assert ledger.gross_absorbed_J[force] == pytest.approx(g * v2, rel=1e-9)
    w0 = 0.5 * (STIFFNESS * x0[0] ** 2 + MASS * x0[1] ** 2)
    assert ledger.total_J[force] == pytest.approx(-g / (DAMPING + g) * w0, rel=1e-9)
    assert ledger.max_relative_residual < 1e-9
    assert result.status == "ok", result.status_detail


@pytest.mark.parametrize("g", [0.5, 3.0])
def test_smd_sampled_force_is_minus_g_times_the_sampled_velocity_held(g):
    samples, horizon = 401, 4.0
    period = horizon / (samples - 1)
    result = execute_study(build_study(dvf_config(gain=g, discrete=True, horizon=horizon, samples=samples,
                                                  x0=(-1.0, -0.5))))
    law, z = result.study.law, result.trajectory.z
    assert law.sampled
    # Closed loop by hand: Phi - Gamma [0, g] on the ZOH plant of the SMD.
    a = np.array([[0.0, 1.0], [-STIFFNESS / MASS, -DAMPING / MASS]])
    b = np.array([[0.0], [1.0 / MASS]])
    block = scipy.linalg.expm(np.block([[a, b], [np.zeros((1, 3))]]) * period)
    phi, gamma = block[:2, :2], block[:2, 2:]
    closed = phi - gamma @ np.array([[0.0, g]])
    expected = np.sort_complex(np.linalg.eigvals(closed))
    got = np.sort_complex(np.array([complex(*p) for p in law.info["closed_loop_poles_z"]]))
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-13)
    # The held input is -g v at each sample; its work over a period is u_k (x_{k+1} - x_k).
    np.testing.assert_allclose(z[:, 2], -g * z[:, 1], rtol=1e-13, atol=1e-15)
    work = float(np.sum(z[:-1, 2] * np.diff(z[:, 0])))
    ledger = result.ledger
    force = ledger.index("force")
    assert ledger.energy_J[-1, force] == pytest.approx(work, rel=1e-9)
    assert ledger.max_relative_residual < 1e-9


def chain_config(*, actuators, gain, discrete: bool) -> dict:
    """conf/system/chain.yaml with forces at ``actuators`` (what Hydra would compose)."""
    system = yaml.safe_load((ROOT / "conf" / "system" / "chain.yaml").read_text())
    del system["defaults"]
    system.update(name="chain", actuators=list(actuators))
    cfg = smd_config(controller__design="dvf", controller__gain=gain, controller__discrete=discrete)
    cfg["system"] = system
    cfg["ic"] = {"name": "chain_ic", "x0": [0.1, 0.0, -0.05, 0.0, 0.2, 0.0]}
    cfg["sim"] = {"horizon": 10.0, "samples": 1001}
    return cfg


@pytest.mark.parametrize(("actuators", "gain"), [([1, 3], [0.8, 2.5]), ([2], 1.5), ([1, 2, 3], 0.7)])
def test_chain_closed_loop_is_a_damper_to_ground_at_each_actuated_mass(actuators, gain):
    study = build_study(chain_config(actuators=actuators, gain=gain, discrete=False))
    model, law = study.model, study.law
    masses = np.asarray(study.config["system"]["masses"], float)
    n = len(masses)
    gains = np.broadcast_to(np.asarray(gain, float), (len(actuators),))
    # By hand: K has g_j at the velocity of mass a_j; A_cl adds -g_j / m_aj on the diagonal there.
    k_hand = np.zeros((len(actuators), 2 * n))
    a_hand = model.a.copy()
    for j, mass_no in enumerate(actuators):
        k_hand[j, n + mass_no - 1] = gains[j]
        a_hand[n + mass_no - 1, n + mass_no - 1] -= gains[j] / masses[mass_no - 1]
    assert np.array_equal(law.gain, k_hand)
    np.testing.assert_allclose(model.a - model.b @ law.gain, a_hand, rtol=1e-15, atol=1e-15)
    result = execute_study(study)
    ledger = result.ledger
    assert ledger.max_relative_residual < 1e-9
    for mass_no in actuators:
        i = ledger.index(f"force_{mass_no}")
        assert ledger.gross_supplied_J[i] == 0.0 and ledger.energy_J[-1, i] < 0
    assert result.status == "ok", result.status_detail


def test_chain_sampled_closed_loop_is_the_zoh_plant_with_the_velocity_gain():
    study = build_study(chain_config(actuators=[1, 3], gain=[0.8, 2.5], discrete=True))
    model, law = study.model, study.law
    period = 10.0 / 1000
    n, m = model.n_states, model.n_inputs
    block = scipy.linalg.expm(np.block([[model.a, model.b], [np.zeros((m, n + m))]]) * period)
    k_hand = np.zeros((2, n))
    k_hand[0, 3], k_hand[1, 5] = 0.8, 2.5
    expected = np.sort_complex(np.linalg.eigvals(block[:n, :n] - block[:n, n:] @ k_hand))
    got = np.sort_complex(np.array([complex(*p) for p in law.info["closed_loop_poles_z"]]))
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    assert execute_study(study).ledger.max_relative_residual < 1e-9


@pytest.mark.parametrize(("gain", "message"), [
    (None, "controller.gain must be one number"),
    ("high", "controller.gain must be one number"),
    ([1.0, 2.0, 3.0], "controller.gain must hold one number or 2"),
    (-1.0, "finite and non-negative"),
    ([1.0, float("inf")], "finite and non-negative"),
])
def test_bad_gains_are_refused_in_one_line(gain, message):
    model = build_chain(masses=[1.0, 1.0], stiffnesses=[1.0, 1.0], zeta=0.1, actuators=[1, 2])
    with pytest.raises(ControllerError, match=message) as info:
        design_controller(design="dvf", model=model, period=0.01, settings={"gain": gain})
    assert "\n" not in str(info.value)


def test_a_plant_without_a_collocated_velocity_is_refused():
    smd = build_smd(mass=1.0, stiffness=1.0, zeta=0.1)
    # The same plant with its source's power matrix removed: no rate is conjugate to the force.
    model = dataclasses.replace(smd, primitives=tuple(p if p.name != "force" else dataclasses.replace(
        p, power=np.zeros_like(p.power)) for p in smd.primitives))
    with pytest.raises(ControllerError, match="no collocated velocity"):
        design_controller(design="dvf", model=model, period=0.01, settings={"gain": 1.0})


def test_the_command_line_lists_and_runs_dvf(tmp_path, capsys):
    from pipeline.cli.app import format_help, main

    assert "dvf" in format_help().split("controller:")[1].splitlines()[0]
    main(["system=smd", "controller=dvf", "controller.gain=2.0", "recording=off",
          f"store.root={tmp_path / 'store'}", f"hydra.run.dir={tmp_path / 'hydra'}"])
    out = capsys.readouterr().out
    assert "controller=dvf" in out
    from pipeline.io.store import Store

    runs = Store(tmp_path / "store").scan("runs")
    assert runs.column("controller").to_pylist() == ["dvf"]
    assert runs.column("controller.gain").to_pylist() == [2.0]
