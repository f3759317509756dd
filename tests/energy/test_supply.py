"""The supply analysis (issue 17, item 1): a buffer beside the source, checked against a
direct time-domain simulation of the buffer's charge, and refused bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from pipeline.cli.app import main
from pipeline.energy.supply import (Buffer, BufferKind, SupplyError, analyse_supply, buffer_from_config,
                                    minimum_buffer_J, run_buffer, supply_channels)
from pipeline.study.build import build_study
from pipeline.study.result import execute_study
from tests.conftest import smd_config, snapshot

#: Sub-steps per sample interval of the direct simulation: 8 ms / 400 = 20 us, which
#: puts its trapezoid and crossing errors below 1e-6 of the energies compared.
FINE_STEPS = 400

#: Relative tolerance of the comparison with the direct simulation (of the source's
#: gross supplied energy for energies, of the peak for powers).
RTOL = 1e-5


def _smd_run(x0, **supply):
    cfg = smd_config(ic__x0=list(x0))
    cfg["supply"] = {"enabled": True, "buffer": {"kind": "energy", "capacity_J": None}, "efficiency": 1.0,
                     "channels": None, **supply}
    return execute_study(build_study(cfg))


def _direct(result, *, capacity_J: float, efficiency: float):
    """The buffer simulated step by step on a fine grid of the exact state (matrix
    exponential steps from each sample's state, trapezoid energy per step).

    Returns external energy [J], level at the samples [J] (N,), the largest power the
    external supply delivers [W], and the levels on the fine grid [J]."""
    loop = result.study.loop
    channel = result.ledger.index("force")
    q = result.study.loop_energy.powers[channel]
    h = loop.period / FINE_STEPS
    step = scipy.linalg.expm(loop.generator * h)
    steps = [np.eye(step.shape[0])]
    for _ in range(FINE_STEPS):
        steps.append(step @ steps[-1])
    # Every sub-step state of every interval, each from its interval's (post-reset) start.
    z = np.einsum("jab,kb->kja", np.array(steps), result.trajectory.z[:-1])
    p = np.einsum("kja,ab,kjb->kj", z, q, z)
    d = 0.5 * (p[:, 1:] + p[:, :-1]) * h
    eta = math.sqrt(efficiency)
    b, external, peak = 0.0, 0.0, 0.0
    levels = [0.0]
    fine = [0.0]
    for dk, pk in zip(d.tolist(), p.tolist()):
        for j, dj in enumerate(dk):
            if dj > 0:
                if b * eta >= dj:
                    b -= dj / eta
                else:
                    external += dj - b * eta
                    peak = max(peak, pk[j] if b == 0 else 0.0, pk[j + 1])
                    b = 0.0
            elif dj < 0:
                b = min(capacity_J, b - dj * eta)
            fine.append(b)
        levels.append(b)
    return external, np.array(levels), peak, np.array(fine)


@pytest.mark.parametrize("x0, capacity_J", [([-1.0, -0.5], 2e-3), ([-1.0, -0.5], math.inf), ([0.1, 0.0], 5e-7)])
def test_the_buffer_matches_a_direct_simulation_of_its_charge(x0, capacity_J):
    eta = 0.81
    result = _smd_run(x0, efficiency=eta, buffer={"kind": "energy", "capacity_J": None if math.isinf(capacity_J)
                                                  else capacity_J})
    (supply,) = result.supply
    assert supply.exact and supply.primitive == "force"
    external, levels, peak, _ = _direct(result, capacity_J=capacity_J, efficiency=eta)
    scale = supply.supplied_J
    assert supply.external_energy_J == pytest.approx(external, abs=RTOL * scale)
    np.testing.assert_allclose(supply.buffer_J, levels, atol=RTOL * max(scale, levels.max()))
    if external > 0:
        assert supply.peak_external_power_W == pytest.approx(peak, rel=RTOL)
    else:
        assert supply.peak_external_power_W == 0.0
    # The ledger's gross figures are the history's.
    led = result.ledger
    c = led.index("force")
    assert supply.supplied_J == pytest.approx(led.gross_supplied_J[c], rel=1e-12)
    assert supply.absorbed_J == pytest.approx(led.gross_absorbed_J[c], rel=1e-12)


def test_the_smallest_buffer_saves_what_an_unbounded_one_saves_and_no_less_will():
    eta = 0.81
    result = _smd_run([-1.0, -0.5], efficiency=eta)
    (unbounded,) = result.supply
    assert unbounded.min_buffer_J > 0
    reusable = unbounded.reusable_energy_J
    assert unbounded.saved_energy_J == pytest.approx(reusable, rel=1e-12)
    for factor, saves_all in ((1.0, True), (0.98, False)):
        external, _, _, _ = _direct(result, capacity_J=factor * unbounded.min_buffer_J, efficiency=eta)
        saved = unbounded.supplied_J - external
        if saves_all:
            assert saved == pytest.approx(reusable, abs=RTOL * unbounded.supplied_J)
        else:
            assert saved < reusable - 1e-3 * unbounded.supplied_J


def test_the_recursion_on_a_hand_made_history():
    # +1 J out, -10 J in, +4 J out, -2 J in, +12 J out; eta = 1: the buffer saves 4 + 2.
    seg = np.array([1.0, -10.0, 4.0, -2.0, 12.0])
    run = run_buffer(segment_J=seg, capacity_J=math.inf, charge_efficiency=1.0, discharge_efficiency=1.0)
    np.testing.assert_allclose(run.level_J, [0, 0, 10, 6, 8, 0])
    assert run.external_J[-1] == pytest.approx(1.0 + 4.0)
    assert minimum_buffer_J(run.level_J) == pytest.approx(10.0)  # the 10 J are all used later
    capped = run_buffer(segment_J=seg, capacity_J=5.0, charge_efficiency=1.0, discharge_efficiency=1.0)
    assert capped.external_J[-1] == pytest.approx(1.0 + 0.0 + 12.0 - 3.0)  # 5 held, 4 used, 2 more: 3 left
    assert capped.spilled_J[-1] == pytest.approx(5.0)


def test_a_capacitor_holds_half_c_v_squared_and_sizes_in_farads():
    buffer = buffer_from_config({"buffer": {"kind": "capacitor", "capacitance_F": 2e-3, "voltage_V": 10.0},
                                 "efficiency": 0.9})
    assert buffer.kind is BufferKind.CAPACITOR
    assert buffer.capacity_J == pytest.approx(0.1)
    assert buffer.capacitance_for(0.1) == pytest.approx(2e-3)
    assert buffer.charge_efficiency * buffer.discharge_efficiency == pytest.approx(0.9)


def test_a_source_that_never_absorbs_saves_nothing():
    buffer = Buffer(kind=BufferKind.ENERGY, capacity_J=math.inf, efficiency=1.0)
    result = _smd_run([-1.0, -0.5])
    led = result.ledger
    # The damper as a "source" never changes sign: no charge, nothing saved.
    (damper,) = analyse_supply(loop_energy=result.study.loop_energy, trajectory=result.trajectory, ledger=led,
                               buffer=buffer, channels=[led.index("damper")], peaks_W=result.peak_power_W)
    assert damper.saved_energy_J == 0.0 and damper.min_buffer_J == 0.0
    assert supply_channels(ledger=led, names=None) == [led.index("force")]


@pytest.mark.parametrize("override, says", [
    ("supply.efficiency=0", "supply.efficiency must be a round-trip efficiency in (0, 1]"),
    ("supply.buffer.capacitance_F=-1e-3", "supply.buffer.capacitance_F must be a positive capacitance"),
    ("supply.buffer.kind=flywheel", "supply.buffer.kind must be one of capacitor, energy"),
])
def test_bad_supply_input_is_one_line_and_writes_nothing(override, says, tmp_path, capsys):
    root = tmp_path / "store"
    args = ["+experiment=fig4_4", "supply.enabled=true", "supply.buffer.kind=capacitor",
            "supply.buffer.capacitance_F=1e-3", "supply.buffer.voltage_V=10", override,
            f"store.root={root}", "recording=off", f"hydra.run.dir={tmp_path / 'hydra'}"]
    with pytest.raises(SystemExit) as exit_info:
        main(args)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and says in err, err
    assert snapshot(root) == {}


@pytest.mark.parametrize("supply, says", [
    ({"efficiency": 1.5}, "supply.efficiency must be a round-trip efficiency in (0, 1]"),
    ({"channels": ["nosuch"]}, "supply.channels: no channel 'nosuch' in the smd model"),
    ({"buffer": {"kind": "capacitor", "capacitance_F": 1e-3, "voltage_V": 0.0}}, "supply.buffer.voltage_V"),
])
def test_a_study_with_a_bad_supply_block_is_refused_before_any_work(supply, says):
    cfg = smd_config()
    cfg["supply"] = {"enabled": True, "buffer": {"kind": "energy"}, "efficiency": 1.0, "channels": None, **supply}
    with pytest.raises(SupplyError, match=r"^" + says.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
        build_study(cfg)


def test_buffer_rejects_bad_values_directly():
    with pytest.raises(SupplyError):
        Buffer(kind=BufferKind.ENERGY, capacity_J=-1.0, efficiency=1.0)
    with pytest.raises(SupplyError):
        buffer_from_config({"buffer": {"kind": "energy", "capacity_J": float("nan")}, "efficiency": 1.0})


def test_the_supply_figure_is_drawn_from_the_store(tmp_path):
    from analysis.figures import draw_supply_fig4_4

    root = tmp_path / "store"
    main(["+experiment=fig4_4", "supply.enabled=true", "supply.efficiency=0.81", f"store.root={root}",
          "recording=off", f"hydra.run.dir={tmp_path / 'hydra'}"])
    fig = draw_supply_fig4_4(root=root)
    caption = " ".join(" ".join(t.get_text() for t in fig.texts).split())
    assert "smallest buffer" in caption and "9.37 mJ without a buffer" in caption
    assert len(fig.axes) >= 3
    # The external supply's power without the buffer is drawn (every positive part of
    # the source's power), and the energy axis beside it reads from the same zero.
    from analysis.loaders import load_supply_trace
    from analysis.plots.style import renderer

    ax_power = fig.axes[2]
    twin = next(ax for ax in fig.axes[3:] if ax.bbox.bounds == ax_power.bbox.bounds)
    (no_buffer,) = [ln for ln in ax_power.get_lines() if ln.get_label() == "external power, no buffer"]
    trace = load_supply_trace(root, primitives=["force"]).sort_values("time_s")
    drawn = np.asarray(no_buffer.get_ydata())
    expected = np.clip(trace["source_power_W"].to_numpy(), 0.0, None)
    factor = drawn.max() / expected.max()
    assert factor in (1.0, 1e3) and np.allclose(drawn, expected * factor)
    renderer(fig)
    zero_left = ax_power.transData.transform((0.0, 0.0))[1]
    zero_right = twin.transData.transform((0.0, 0.0))[1]
    assert abs(zero_left - zero_right) < 0.5
    lo, hi = twin.get_ylim()
    assert lo <= 0.0 < hi and max(line.get_ydata().max() for line in twin.get_lines()) <= hi
    # The other supply figures need their own runs: never drawn from this one.
    from analysis.figures import MissingRunError, draw_supply_bpe_variable_source, draw_supply_fig4_1

    for draw in (draw_supply_fig4_1, draw_supply_bpe_variable_source):
        with pytest.raises(MissingRunError, match="supply"):
            draw(root=root)
