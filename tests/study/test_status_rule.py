"""The status rule (issue 25, item 9; docs/concepts.md "Conventions", "Status").

A balance residual is judged against the magnitude of the terms whose sum is the balance
(the stored energies and the gross energy through every dissipator and source), not the
initial energy alone: the BPE loop at N = -200 sends some 439 J through R_o and out of the
op-amp source on 0.049 J stored, and balances to rounding of that flow. A genuinely
inexact ledger (a term perturbed) is still flagged. The status is the most severe
condition met (overflow, unstable, rating_exceeded, inexact, ok), and status_detail lists
every one, each prefixed by its word.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from pipeline.api import compose_config
from pipeline.core.primitives import Kind
from pipeline.study import result as result_module
from pipeline.study.build import build_study
from pipeline.study.disturbance import DisturbanceResult
from pipeline.study.result import RESIDUAL_TOLERANCE, execute_study
from pipeline.study.status import SEVERITY, Status, StatusReport, with_note


def _run(*overrides: str):
    return execute_study(build_study(compose_config(list(overrides))))


def _exceeds_rating(result) -> bool:
    """The run's own exact peaks against its ratings: a pair's voltage over its limit,
    or the configured op-amp model's peak dissipation over its power rating."""
    fields = result.run_fields
    voltages = np.asarray(fields["patch_peak_voltages_V"])
    limits = np.asarray(fields["patch_voltage_limits_V"])
    opamp = result.study.config["system"]["opamp"]
    peak = fields["opamp_cs_peak_power_W"] if opamp["model"] == "constant_source" else fields["opamp_peak_power_W"]
    return bool(np.any(voltages > limits)) or peak > opamp["power_rating"]


def _detail_words(detail: str) -> list[str]:
    """The status word (or ``note``) that begins each line of a status_detail."""
    return [line.split(":", 1)[0] for line in detail.split("; ")] if detail else []


#: Transformer ratios N whose loops circulate far more energy than they store.
FAR_GAINS = (-200.0, -240.0, 24.0)


@pytest.fixture(scope="module")
def far_gains():
    """The BPE loop at N = -200 and -240 (near the negative stability limit, -249) and
    24 (near the positive one, 25): the n_sweep experiment's end points and beyond."""
    return {n: _run(f"system.circuit.n_ratio={n}") for n in FAR_GAINS}


@pytest.mark.parametrize("n_ratio", FAR_GAINS)
def test_large_flows_balanced_to_rounding_are_not_inexact(far_gains, n_ratio):
    result = far_gains[n_ratio]
    led = result.ledger
    assert result.stable
    assert Status.INEXACT not in result.conditions and "inexact" not in result.status_detail
    # The balance's scale is what circulated, far above the initial energy.
    flows = [led.gross_supplied_J[i] + led.gross_absorbed_J[i] for i, p in enumerate(led.primitives)
             if p.kind in (Kind.DISSIPATOR, Kind.SOURCE)]
    assert led.balance_scale_J >= max(flows) > 50 * led.initial_energy_J
    assert led.residual_of_scale <= RESIDUAL_TOLERANCE
    assert led.residual_of_scale == pytest.approx(np.max(np.abs(led.residual_J)) / led.balance_scale_J, rel=1e-12)
    row = result.runs_row(run_id="r", meta={})
    assert row["residual_max_of_scale"] == led.residual_of_scale
    assert row["balance_scale_J"] == led.balance_scale_J
    assert row["residual_max_rel"] == led.max_relative_residual  # still of the initial energy


@pytest.mark.parametrize("n_ratio", FAR_GAINS)
def test_an_exceeded_rating_is_shown(far_gains, n_ratio):
    """rating_exceeded iff the run's own exact peaks exceed its ratings (computed here,
    not assumed); with nothing more severe, it is the status."""
    result = far_gains[n_ratio]
    exceeded = _exceeds_rating(result)
    assert (Status.RATING_EXCEEDED in result.conditions) == exceeded
    assert result.run_fields["rating_exceeded"] == exceeded
    assert result.status == (Status.RATING_EXCEEDED if exceeded else Status.OK)
    if exceeded:
        words = _detail_words(result.status_detail)
        assert words[0] == "rating_exceeded" and set(words) <= {"rating_exceeded", "note"}
        voltages = result.run_fields["patch_peak_voltages_V"]
        limits = result.run_fields["patch_voltage_limits_V"]
        lines = result.status_detail.split("; ")
        for peak, limit in zip(voltages, limits):
            said = f" peak voltage {peak:.4g} V exceeds its {limit:.4g} V limit"
            assert any(line.startswith("rating_exceeded: ") and said in line for line in lines) == (peak > limit)


def _perturbing(monkeypatch, *, pick, relative: float) -> None:
    """Make execute_study's ledger inexact: the energy of the primitive ``pick(ledger)``
    scaled by (1 + relative), and the balance residual moved by exactly that much."""
    original = result_module.compute_ledger

    def perturbed(**kwargs):
        led = original(**kwargs)
        i = pick(led)
        error = relative * led.energy_J[:, i]
        energy = led.energy_J.copy()
        energy[:, i] += error
        return dataclasses.replace(led, energy_J=energy,
                                   residual_J=led.residual_J + led.primitives[i].kind.balance_sign * error)

    monkeypatch.setattr(result_module, "compute_ledger", perturbed)


def _largest_dissipator(led) -> int:
    dissipators = [i for i, p in enumerate(led.primitives) if p.kind is Kind.DISSIPATOR]
    return max(dissipators, key=lambda i: abs(led.energy_J[-1, i]))


def test_a_perturbed_ledger_is_still_inexact(monkeypatch):
    """An SMD ledger whose damper energy is off by 1e-6 of itself."""
    _perturbing(monkeypatch, pick=_largest_dissipator, relative=1e-6)
    result = _run("system=smd", "controller=dlqr")
    assert result.ledger.residual_of_scale > RESIDUAL_TOLERANCE
    assert result.status == Status.INEXACT and result.conditions == {Status.INEXACT}
    assert result.status_detail.startswith("inexact: balance residual ")
    row = result.runs_row(run_id="r", meta={})
    assert row["status"] == "inexact" and row["residual_max_of_scale"] > RESIDUAL_TOLERANCE


def test_an_error_far_above_rounding_of_the_largest_flow_is_flagged_under_an_exceeded_rating(monkeypatch):
    """At N = -200, R_o's energy off by 1e-8 of itself (some 4e-6 J, 1e5 times the
    rounding residual): inexact, listed after the exceeded rating that is the status."""
    _perturbing(monkeypatch, pick=_largest_dissipator, relative=1e-8)
    result = _run("system.circuit.n_ratio=-200")
    assert result.ledger.primitives[_largest_dissipator(result.ledger)].name == "output_resistor"
    assert Status.INEXACT in result.conditions
    exceeded = _exceeds_rating(result)
    assert result.status == (Status.RATING_EXCEEDED if exceeded else Status.INEXACT)
    words = [w for w in _detail_words(result.status_detail) if w != "note"]
    assert words == sorted(words, key=SEVERITY.index)
    assert words.count("inexact") == 1 and words[-1] == "inexact"


def test_the_mean_power_balance_is_judged_against_its_terms(monkeypatch):
    """White noise on the BPE tip at N = -200: the op-amp source supplies far more mean
    power than is injected. Its residual is judged against every term's magnitude; a
    perturbed mean power is still flagged."""
    cfg = ("system.circuit.n_ratio=-200", "sim.samples=301", "disturbance=white_noise", "disturbance.inputs=[tip]")
    result = _run(*cfg)
    row = result.disturbance.rows[0]
    assert row.balance_scale_W > 100 * abs(row.injected_W)
    assert result.disturbance.max_residual_of_scale <= RESIDUAL_TOLERANCE
    assert Status.INEXACT not in result.conditions
    assert result.runs_row(run_id="r", meta={})["mean_power_residual_of_scale"] == row.residual_of_scale

    original = result_module.mean_powers

    def perturbed(**kwargs):
        found = original(**kwargs)
        rows = []
        for r in found.rows:
            power = r.power_W.copy()
            i = int(np.argmax([abs(p) if k is Kind.DISSIPATOR else 0.0 for p, k in zip(power, r.kinds)]))
            power[i] *= 1 + 1e-6
            rows.append(dataclasses.replace(r, power_W=power))
        return DisturbanceResult(spec=found.spec, rows=rows, source_directions=found.source_directions)

    monkeypatch.setattr(result_module, "mean_powers", perturbed)
    flagged = _run(*cfg)
    assert Status.INEXACT in flagged.conditions
    assert "inexact: mean-power balance residual" in flagged.status_detail


def test_unstable_comes_before_an_exceeded_rating():
    """N = -300 is beyond the stability limit: unstable, and over its ratings too."""
    result = _run("system.circuit.n_ratio=-300", "sim.samples=401", "sim.horizon=1.0")
    assert Status.UNSTABLE in result.conditions and result.status == Status.UNSTABLE
    assert (Status.RATING_EXCEEDED in result.conditions) == _exceeds_rating(result)
    words = [w for w in _detail_words(result.status_detail) if w != "note"]
    assert words[0] == "unstable" and words == sorted(words, key=SEVERITY.index)


def test_the_order_names_the_most_severe_and_lists_every_condition():
    """Every set of conditions, found in every order."""
    assert [s.value for s in SEVERITY] == ["overflow", "unstable", "rating_exceeded", "inexact", "ok"]
    conditions = [s for s in SEVERITY if s is not Status.OK]
    assert StatusReport().status == Status.OK and StatusReport().detail == ""
    for size in range(1, len(conditions) + 1):
        for chosen in itertools.permutations(conditions, size):
            report = StatusReport()
            report.note("something to know")
            for status in chosen:
                report.add(status, f"why {status.value}")
            assert report.status == min(chosen, key=SEVERITY.index)
            assert report.met() == set(chosen)
            expected = [f"{s.value}: why {s.value}" for s in sorted(chosen, key=SEVERITY.index)]
            assert report.detail == "; ".join([*expected, "note: something to know"])
    with pytest.raises(ValueError):
        StatusReport().add(Status.OK, "ok is no condition")
    # A line never holds the separator, so status_detail splits into its lines.
    report = StatusReport()
    report.add(Status.INEXACT, "a; b")
    assert report.detail == "inexact: a, b"
    assert with_note(report.detail, "recording failed: x; y") == "inexact: a, b; note: recording failed: x, y"
    assert with_note("", "z") == "note: z"


def test_status_words_are_the_stored_text():
    result = _run("system=smd", "controller=dlqr", "sim.samples=201")
    row = result.runs_row(run_id="r", meta={})
    assert type(row["status"]) is str and row["status"] == result.status == "ok"
