"""The BPE study through the pipeline: ledger, both op-amp models, ratings, stages."""

from __future__ import annotations

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from analysis.loaders import load_frequency_response, load_root_locus, load_runs
from pipeline.cli.app import CONF_DIR, run
from pipeline.config.schemas import register_configs
from pipeline.study.build import build_study
from pipeline.study.result import execute_study


def compose_cfg(*overrides: str):
    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


@pytest.fixture(scope="module")
def thesis_run():
    """The default run: thesis closed loop, N = -5, section 4.2 amplitude, 6001 samples."""
    return execute_study(build_study(compose_cfg()))


def test_default_run_is_the_thesis_closed_loop(thesis_run):
    study = thesis_run.study
    assert study.system == "bpe" and study.law.design == "none"
    assert study.config["system"]["circuit"]["n_ratio"] == -5.0
    assert study.config["system"]["opamp"]["model"] == "variable_source"
    assert study.samples == 6001
    # Section 4.2's amplitude (reading note 4): the thesis' 0.04942 J.
    assert thesis_run.ledger.initial_energy_J == pytest.approx(0.04942, rel=1e-3)


def test_balance_closes_for_both_opamp_models(thesis_run):
    led = thesis_run.ledger
    w0 = led.initial_energy_J
    assert led.max_relative_residual < 1e-9
    # Constant-source model: everything outside the op-amp plus the black box.
    e = {name: led.energy_J[:, led.index(name)] for name in led.names}
    stored = led.stored_J.sum(axis=1) - led.stored_J[0].sum()
    residual_cs = (stored + e["beam_damping"] + e["feedback_resistor"]
                   + e["opamp_constant_source"] - e["opamp_rails"])
    assert np.max(np.abs(residual_cs)) / w0 < 1e-9
    # The transformer conserves power: zero net energy to the same tolerance.
    assert np.max(np.abs(e["transformer"])) / w0 < 1e-9
    # The op-amp as a whole (variable source) is R_i + R_o - source, exactly.
    agg = e["input_resistor"] + e["output_resistor"] - e["opamp_source"]
    assert np.allclose(e["opamp"], agg, rtol=1e-9, atol=1e-15 * w0)


def test_resistor_energies_match_the_thesis(thesis_run):
    led = thesis_run.ledger
    rf = led.energy_J[-1, led.index("feedback_resistor")]
    ri = led.energy_J[-1, led.index("input_resistor")]
    assert rf == pytest.approx(1.989e-4, rel=5e-4)  # "only 1.989e-4 J"
    assert 1e-17 < ri < 1e-15  # "on the order of 1e-16 J"


def test_opamp_models_ratio_and_ratings_are_reported(thesis_run):
    fields = thesis_run.run_fields
    ratio = fields["opamp_dissipation_ratio"]
    assert np.isfinite(ratio) and ratio > 0
    # the 741's rating as configured (conf/system/opamp/variable_source.yaml: 0.57 W)
    rating = thesis_run.study.config["system"]["opamp"]["power_rating"]
    assert fields["opamp_peak_power_W"] > rating  # the thesis: "about 0.83 W" > 0.57 W rating
    assert thesis_run.status == "rating_exceeded"
    assert f"{rating:.4g} W rating" in thesis_run.status_detail
    assert fields["actuator_peak_voltage_V"] == pytest.approx(80, rel=0.05)  # "about 80 volts"
    # vcc=auto is BEAM4.M's peak output voltage, taken between samples too: at least the
    # sampled peak, and within the grid's reach of it.
    sampled = np.max(np.abs(thesis_run.trajectory.z @ thesis_run.study.model.primitive("opamp_output").effort))
    assert sampled <= fields["vcc_V"] <= sampled * (1 + 1e-4)


def test_both_opamp_models_share_one_rating():
    """The op-amp's data are written once: the two model options differ in the name only."""
    from omegaconf import OmegaConf

    own = OmegaConf.load(CONF_DIR / "system" / "opamp" / "constant_source.yaml")
    assert set(own) == {"defaults", "model"} and "variable_source" in own.defaults
    variable = dict(compose_cfg().system.opamp)
    constant = dict(compose_cfg("system/opamp=constant_source").system.opamp)
    assert (variable.pop("model"), constant.pop("model")) == ("variable_source", "constant_source")
    assert constant == variable
    moved = compose_cfg("system/opamp=constant_source", "system.opamp.power_rating=1.5").system.opamp
    assert moved.power_rating == 1.5 and moved.model == "constant_source"


def test_abs_current_integral_is_exact_against_fine_quadrature(thesis_run):
    """The |i| term: compare with a dense evaluation of the exact trajectory."""
    from pipeline.energy.integrator import IntervalIntegrator
    from pipeline.energy.gross_split import integrate_abs_linear
    from pipeline.dynamics.loop import build_loop
    from pipeline.dynamics.simulate import simulate_loop

    study = thesis_run.study
    row = study.model.primitive("opamp_output").flow
    coarse = build_loop(model=study.model, law=study.law, period=0.5 / 600)
    traj = simulate_loop(loop=coarse, x0=study.x0, samples=601)
    integ = IntervalIntegrator.for_loop(generator=coarse.generator, period=coarse.period)
    exact, changes = integrate_abs_linear(integrator=integ, row=row, trajectory=traj)
    fine = build_loop(model=study.model, law=study.law, period=0.5 / 240000)
    ftraj = simulate_loop(loop=fine, x0=study.x0, samples=240001)
    i_fine = np.abs(ftraj.z @ row)
    dense = np.trapezoid(i_fine, dx=fine.period)
    assert changes > 10
    assert exact[-1] == pytest.approx(dense, rel=1e-6)


def test_settling_times_open_and_closed_from_beam2_amplitude():
    result = execute_study(build_study(compose_cfg("ic=bpe_beam2", "recording=off")))
    step = 4.0 / 6000
    # The thesis' figures are BEAM2.M's sampled definition; the exact times lie after them.
    assert abs(result.run_fields["settling_time_5pct_sampled_s"] - 3.363) <= step
    assert abs(result.run_fields["settling_time_5pct_open_sampled_s"] - 3.958) <= step


def test_unstable_loop_completes_and_says_so(tmp_path):
    cfg = compose_cfg("system.circuit.n_ratio=-300", f"store.root={tmp_path}", "recording=off")
    out = run(cfg)
    assert out["status"] in ("unstable", "overflow")
    runs = load_runs(tmp_path)
    assert runs.loc[0, "status"] == out["status"] and not runs.loc[0, "stable"]
    assert_no_nan_or_inf(tmp_path)


def assert_no_nan_or_inf(root):
    """Every float in every table is finite; "unknown" is stored as null, never NaN."""
    import pyarrow.compute as pc
    import pyarrow.types as pt

    from pipeline.io.store import Store

    store = Store(root)
    tables = store.existing_tables()
    assert {"runs", "ledger", "totals", "states"} <= set(tables)
    for name in tables:
        table = store.scan(name)
        assert table.num_rows > 0 or name not in ("runs", "ledger", "totals", "states"), name
        for column in table.column_names:
            col = table[column]
            if pt.is_floating(col.type):
                valid = pc.drop_null(col)
                assert pc.all(pc.is_finite(valid)).as_py() in (True, None), (name, column)


def test_stage_tables_and_stability_limits(tmp_path):
    out = run(compose_cfg(f"store.root={tmp_path}", "recording=off", "sim.samples=601",
                          "system.stages.root_locus=true"))
    assert_no_nan_or_inf(tmp_path)
    runs = load_runs(tmp_path)
    row = runs.iloc[0]
    assert row["stability_limit_positive"] == pytest.approx(25, rel=0.02)
    assert row["stability_limit_negative"] == pytest.approx(-249, rel=0.02)
    locus = load_root_locus(tmp_path)
    assert set(locus["run_id"]) == {out["run_id"]}
    assert locus["pole"].nunique() == 10 and (locus["n_ratio"] == -5.0).any()
    bode = load_frequency_response(tmp_path)
    assert len(bode) == 700 and bode["frequency_Hz"].between(10, 1000).all()
    # Resonance peak of the open-loop sensor response near the first natural frequency.
    peak = bode.loc[bode["magnitude_V_per_V"].idxmax(), "frequency_Hz"]
    assert abs(peak - 14.67) < 2.0 or abs(peak - 113.9) < 3.0


@pytest.mark.parametrize("n_modes", [6, 10])
def test_more_modes_run_and_close_the_balance(n_modes):
    result = execute_study(build_study(compose_cfg(f"system.n_modes={n_modes}", "sim.samples=801")))
    assert result.study.model.n_states == 2 * n_modes + 2
    assert result.ledger.max_relative_residual < 1e-9
    f1 = result.run_fields["natural_frequencies_Hz"][0]
    assert f1 == pytest.approx(14.67, rel=0.025)


def test_open_loop_run_has_damping_only_and_sensor_voltage():
    result = execute_study(build_study(compose_cfg("system.loop=open", "sim.samples=2001")))
    led = result.ledger
    assert set(led.names) == {"beam_kinetic", "beam_potential", "beam_damping"}
    # All of the initial energy leaves through the damping over the whole transient.
    assert led.total_J[led.index("beam_damping")] == pytest.approx(led.initial_energy_J, rel=1e-9)
    assert "sensor_open_circuit_voltage_V" in result.extra_states
    assert np.max(np.abs(result.extra_states["sensor_open_circuit_voltage_V"])) > 0


def test_response_that_overflows_completes_cut_short(tmp_path):
    """N = -300 over 60 s: the response leaves float64's useful range (about 23 s); the
    run completes with status overflow, cut short there, with no NaN or inf stored."""
    out = run(compose_cfg("system.circuit.n_ratio=-300", "sim.horizon=60", "sim.samples=3001",
                          f"store.root={tmp_path}", "recording=off"))
    assert out["status"] == "overflow"
    runs = load_runs(tmp_path)
    assert "overflowed at t = " in runs.loc[0, "status_detail"]
    assert 1 < runs.loc[0, "samples"] < 3001
    assert_no_nan_or_inf(tmp_path)


def test_fast_divergence_whose_current_never_changes_sign_completes(tmp_path):
    """N = -1e5 diverges so fast that the op-amp current never changes sign before the
    response overflows: its |i| integral has no crossing to cut at (it raised an
    IndexError); the run completes with status overflow."""
    out = run(compose_cfg("system.circuit.n_ratio=-100000", f"store.root={tmp_path}", "recording=off"))
    assert out["status"] == "overflow"
    assert "overflowed at t = " in load_runs(tmp_path).loc[0, "status_detail"]
    assert_no_nan_or_inf(tmp_path)


@pytest.mark.parametrize("samples", [61, 6001])
def test_residual_below_1e9_at_60_samples_as_at_6000(samples):
    result = execute_study(build_study(compose_cfg(f"sim.samples={samples}")))
    assert result.ledger.max_relative_residual < 1e-9
