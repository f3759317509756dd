"""The SMD energy study: the thesis' numbers computed, and the exact ledger's promises."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.io.tables import result_tables
from pipeline.control.designs import design_controller
from pipeline.energy.ledger import compute_ledger
from pipeline.energy.loop_energy import LoopEnergy
from pipeline.core.primitives import Kind, check_conservation
from pipeline.dynamics.loop import build_loop
from pipeline.dynamics.simulate import simulate_loop
from pipeline.systems.smd import build_smd
from pipeline.study.build import build_study
from pipeline.study.result import execute_study
from tests.conftest import smd_config


def smd_ledger(*, design="dlqr", zeta=0.15, x0=(0.1, 0.0), samples=501, horizon=4.0, **ctl):
    model = build_smd(mass=1.0, stiffness=1.0, zeta=zeta)
    period = horizon / (samples - 1)
    force_limit = ctl.pop("force_limit", None)
    law = design_controller(design=design, model=model, period=period, settings=ctl, force_limit=force_limit)
    loop = build_loop(model=model, law=law, period=period)
    traj = simulate_loop(loop=loop, x0=np.asarray(x0, float), samples=samples)
    return loop, traj, compute_ledger(loop_energy=LoopEnergy(loop), trajectory=traj)


def test_conservation_identity_holds_for_the_model():
    for zeta in (0.0, 0.15, 1.0, 1.5):
        report = check_conservation(build_smd(mass=2.0, stiffness=3.0, zeta=zeta))
        assert report.ok, report


def test_conservation_check_catches_a_wrong_primitive():
    model = build_smd(mass=1.0, stiffness=1.0, zeta=0.15)
    damper = model.primitive("damper")
    broken = type(model)(**{**model.__dict__, "primitives": tuple(
        type(damper)(**{**damper.__dict__, "power": 2 * damper.power}) if p.name == "damper" else p
        for p in model.primitives)})
    assert not check_conservation(broken).ok


@pytest.mark.parametrize("samples", [501, 51, 500, 2])
def test_thesis_case_initial_energy_and_exact_balance(samples):
    _, _, led = smd_ledger(samples=samples)
    assert led.initial_energy_J == pytest.approx(0.005, rel=1e-15)
    # Exact residual: below 1e-9 of the initial energy at any sample count.
    assert led.max_relative_residual < 1e-9
    damper = led.energy_J[-1, led.index("damper")]
    source = led.energy_J[-1, led.index("force")]
    stored_end = led.stored_J[-1].sum()
    assert damper > 0 and source < 0
    assert damper - source + stored_end == pytest.approx(0.005, rel=1e-9)


def test_simpson_figure_agrees_with_the_thesis_to_two_significant_figures():
    _, _, led = smd_ledger(samples=501)
    simpson = abs(led.energy_simpson_J[-1, led.index("damper")]) + abs(led.energy_simpson_J[-1, led.index("force")])
    # The thesis: "0.0050 J to two significant figures".
    assert float(f"{simpson:.2g}") == 0.005


def test_exact_energy_is_independent_of_sample_count_where_simpson_is_not():
    _, _, fine = smd_ledger(samples=4001)
    _, _, coarse = smd_ledger(samples=41)
    # Continuous-time loops: the energy at t = 4 s does not depend on the grid.
    _, _, fine_c = smd_ledger(design="lqr", samples=4001)
    _, _, coarse_c = smd_ledger(design="lqr", samples=41)
    i = fine_c.index("damper")
    assert coarse_c.energy_J[-1, i] == pytest.approx(fine_c.energy_J[-1, i], rel=1e-11)
    simpson_err = abs(coarse_c.energy_simpson_J[-1, i] - fine_c.energy_J[-1, i])
    assert simpson_err > 1e3 * abs(coarse_c.energy_J[-1, i] - fine_c.energy_J[-1, i])
    # Sampled loops change with the sample period (the controller does), but each is exact.
    assert fine.max_relative_residual < 1e-9 and coarse.max_relative_residual < 1e-9


def test_no_damping_source_removes_all_initial_energy():
    _, _, led = smd_ledger(zeta=0.0)
    src = led.index("force")
    assert led.energy_J[-1, led.index("damper")] == 0.0
    assert led.total_J is not None
    assert led.total_J[src] == pytest.approx(-0.005, rel=1e-9)
    assert led.max_relative_residual < 1e-9


@pytest.mark.parametrize("design", ["energy_lqr", "place", "lqr", "none"])
def test_other_designs_close_their_balance(design):
    _, _, led = smd_ledger(design=design)
    assert led.max_relative_residual < 1e-9
    if design == "none":
        assert np.all(led.power_W[:, led.index("force")] == 0)


def test_energy_lqr_weights_stored_energy():
    from pipeline.control.base import energy_weight

    model = build_smd(mass=2.0, stiffness=5.0, zeta=0.1)
    assert np.allclose(energy_weight(model), 0.5 * np.diag([5.0, 2.0]))


def test_whole_transient_total_matches_a_long_simulation():
    loop, _, led = smd_ledger(samples=501)
    _, _, long = smd_ledger(samples=501 * 10 - 9, horizon=40.0)  # same period, 10x horizon
    assert loop.period == pytest.approx(40.0 / (501 * 10 - 10))
    i = led.index("force")
    assert long.energy_J[-1, i] == pytest.approx(led.total_J[i], rel=1e-6)


def test_gross_source_energies_split_the_net_energy():
    for x0 in ((0.1, 0.0), (-1.0, -0.5)):
        _, _, led = smd_ledger(x0=x0)
        i = led.index("force")
        net = led.energy_J[-1, i]
        assert led.gross_supplied_J[i] - led.gross_absorbed_J[i] == pytest.approx(net, rel=1e-9, abs=1e-15)
        assert led.gross_supplied_J[i] > 0 and led.gross_absorbed_J[i] > 0
        # Gross energies from a fine-grid quadrature of the positive and negative parts.
        _, _, fine = smd_ledger(x0=x0, samples=200001)
        p = fine.power_W[:, i]
        dt = fine.time_s[1] - fine.time_s[0]
        pos = np.trapezoid(np.clip(p, 0, None), dx=dt)
        # The fine grid is a different sampled loop; its gross split differs by O(dt).
        assert led.gross_supplied_J[i] == pytest.approx(pos, rel=0.05)


def test_source_power_direction_at_the_start_depends_on_the_initial_condition():
    # Thesis Fig. 4.1 against Fig. 4.4: which way power flows at first.
    _, _, a = smd_ledger(x0=(0.1, 0.0))
    _, _, b = smd_ledger(x0=(-1.0, -0.5))
    pa_, pb = a.power_W[:, a.index("force")], b.power_W[:, b.index("force")]
    assert pa_[1] > 0  # from rest at +0.1 m the source first delivers power
    assert pb[0] < 0  # from (-1, -0.5) it first absorbs power
    t_first = b.time_s[np.argmax(pb > 0)]
    assert 0.2 < t_first < 0.4  # the thesis reads "the first 0.33 seconds"


def test_force_limit_saturates_and_the_balance_still_closes():
    _, traj, led = smd_ledger(x0=(-1.0, -0.5), force_limit=0.5)
    assert traj.saturated_samples > 0
    forces = traj.z[:, 2]
    assert np.max(np.abs(forces)) <= 0.5 + 1e-15
    assert led.max_relative_residual < 1e-9
    assert led.total_J is None  # no closed form for a saturating loop


def test_study_result_frames_carry_units_and_no_nan():
    result = execute_study(build_study(smd_config()))
    tables = result_tables(result, run_id="r1", meta={})
    ledger = tables["ledger"].to_pandas()
    assert {"time_s", "power_W", "energy_J", "primitive", "kind", "domain"} <= set(ledger.columns)
    assert set(ledger["kind"].astype(str)) == {k.value for k in (Kind.STORAGE, Kind.DISSIPATOR, Kind.SOURCE)}
    assert len(ledger) == 501 * 4
    totals = tables["totals"].to_pandas()
    assert np.isfinite(totals.select_dtypes("number").to_numpy()).all()
    runs = tables["runs"].to_pandas()
    assert runs.loc[0, "status"] == "ok"
    assert runs.loc[0, "initial_energy_J"] == pytest.approx(0.005)
    assert runs.loc[0, "zeta"] == pytest.approx(0.15)
