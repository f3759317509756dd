"""Energy-aware design and trade-off fronts (issue 17, items 2-4): the optimiser against
a brute-force grid on the SMD with one free weight, the closed-form worst case, the
Pareto mask, the store's rows, and refused bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.loaders import load_design, load_runs
from pipeline.cli.app import main
from pipeline.study.build import build_study
from pipeline.study.design import DesignObjective, design_spec, objective_value, pareto_mask, run_design_study
from pipeline.study.result import execute_study
from pipeline.study.spec import spec_from_config
from tests.conftest import smd_config, snapshot


def _execute(cfg):
    return execute_study(build_study(cfg))


def _design_study(cfg, *, sweep_id):
    study = spec_from_config(cfg)
    return run_design_study(study=study, design=design_spec(cfg["design"], study=study), sweep_id=sweep_id,
                            execute=_execute)


def _design_config(**design):
    cfg = smd_config(ic__x0=[-1.0, -0.5])
    cfg["design"] = {"objective": "external_energy", "parameters": [{"key": "controller.r", "lower": 0.1,
                                                                     "upper": 10.0, "log": True}],
                     "method": "bounded", "constraints": {"settling_time_1pct_s": 3.0}, **design}
    return cfg


def test_the_bounded_search_finds_the_grid_minimum_of_one_free_weight():
    # External energy falls with R, the settling time rises: the optimum is the largest R
    # that settles within 3 s. A 61-point log grid brackets it to 10^(2/60) = 8 %.
    grid = _design_study(_design_config(method="grid", grid_points=61), sweep_id="g")
    found = _design_study(_design_config(xatol=1e-5), sweep_id="s")
    best_grid, best = grid.optimum, found.optimum
    assert best is not None and best_grid is not None and best.feasible
    r_grid, r_opt = best_grid.values[0], best.values[0]
    step = 2.0 / 60  # grid spacing in log10(R)
    # The optimiser's point lies between the grid's best and the next (infeasible) point,
    # and it is at least as good as the grid's best.
    assert 0.0 <= math.log10(r_opt) - math.log10(r_grid) <= step
    assert best.objective <= best_grid.objective * (1 + 1e-12)
    # Tolerance: the boundary located to xatol = 1e-5 in log10(R): the point just past it
    # (the smallest infeasible R evaluated) is within 3e-5 of the optimum.
    infeasible = [c.values[0] for c in found.candidates if not c.feasible and c.values[0] > r_opt]
    assert math.log10(min(infeasible)) - math.log10(r_opt) < 3e-5
    assert best.result.settling_time_s <= 3.0


def test_a_candidate_handed_over_as_evaluated_is_kept_without_its_result():
    """With ``on_result`` (the CLI writes each run then), every new candidate is handed
    over once, with its result, in evaluation order; the outcome keeps the same figures
    without the results, so a study of many candidates holds only figures."""
    handed = []
    cfg = _design_config(method="grid", grid_points=5, reference=[1.0])
    study = spec_from_config(cfg)
    streamed = run_design_study(study=study, design=design_spec(cfg["design"], study=study), sweep_id="g",
                                execute=_execute, on_result=handed.append)
    kept = _design_study(cfg, sweep_id="g")
    assert [c.index for c in handed] == list(range(6)) and all(c.result is not None for c in handed)
    assert all(c.result is None for c in streamed.candidates)
    for a, b, c in zip(handed, streamed.candidates, kept.candidates):
        assert (a.values, a.objective, a.violation, a.reference) == (b.values, b.objective, b.violation, b.reference)
        assert (b.values, b.objective, b.violation, b.reference) == (c.values, c.objective, c.violation, c.reference)
    assert streamed.optimum.index == kept.optimum.index and streamed.candidates[-1].reference


def test_the_worst_absorbed_share_is_the_closed_form_extreme_over_every_unit_energy_state():
    result = _execute(smd_config())
    worst = objective_value(result, DesignObjective.WORST_ABSORBED_SHARE)
    alloc = result.allocation
    # Brute force over the unit-energy ellipse of the 2-state SMD (1 deg steps).
    theta = np.radians(np.arange(0.0, 180.0, 0.25))
    states = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    states /= np.sqrt(alloc.initial_energy(states))[:, None]
    absorbed = -alloc.split(states)[:, alloc.index("force")]
    assert absorbed.max() <= worst * (1 + 1e-12)
    assert absorbed.max() == pytest.approx(worst, rel=1e-5)
    assert 0.78 < worst < 0.79  # 0.7834 for dlqr Q = I, R = 1, zeta = 0.15 (a run's own figure)


def test_pareto_mask_keeps_the_non_dominated_points_and_ties():
    x = np.array([1.0, 2.0, 3.0, 2.0, 1.0, np.nan, 0.5])
    y = np.array([5.0, 3.0, 1.0, 4.0, 5.0, 0.0, 9.0])
    feasible = np.array([True, True, True, True, True, True, False])
    np.testing.assert_array_equal(pareto_mask(x, y, feasible), [True, True, True, False, True, False, False])


def test_a_design_study_writes_every_candidate_as_a_run_of_one_sweep(tmp_path, capsys):
    root = tmp_path / "store"
    main(["+experiment=design_smd_lqr", "design.xatol=0.01", f"store.root={root}",
          f"hydra.run.dir={tmp_path / 'hydra'}"])
    out = capsys.readouterr().out
    assert "optimum:" in out and "reference design:" in out
    design = load_design(root)
    runs = load_runs(root)
    assert len(design) == len(runs) and set(design["run_id"]) == set(runs["run_id"])
    assert runs["sweep_id"].nunique() == 1 and design["design_id"].iloc[0] == runs["sweep_id"].iloc[0]
    assert design["optimum"].sum() == 1 and design["reference"].sum() == 1
    best = design[design["optimum"]].iloc[0]
    feasible = design[design["feasible"]]
    assert best["objective_value"] == feasible["objective_value"].min()
    optimum_run = runs.set_index("run_id").loc[best["run_id"]]
    assert optimum_run["settling_time_1pct_s"] <= 3.0
    assert optimum_run["controller.r"] == pytest.approx(best["values"][0])
    # The reference design says whether it meets the constraints, and which it violates.
    ref = design[design["reference"]].iloc[0]
    ref_run = runs.set_index("run_id").loc[ref["run_id"]]
    line = next(t for t in out.splitlines() if "reference design:" in t)
    if ref["feasible"]:
        assert "infeasible" not in line
    else:
        assert ref_run["settling_time_1pct_s"] > 3.0
        assert f"infeasible: settling_time_1pct_s {ref_run['settling_time_1pct_s']:.3g} > 3" in line, line


def test_violated_constraints_name_each_bound_a_run_exceeds():
    from pipeline.cli.design import reference_text
    from pipeline.study.design import violated_constraints

    result = _execute(smd_config(ic__x0=[-1.0, -0.5]))
    settle, peak = result.settling_time_s, result.runs_row(run_id="", meta={})["peak_input"]
    loose = {"settling_time_1pct_s": settle * 1.01, "peak_input": peak * 1.01}
    assert violated_constraints(result, constraints=loose, rating=False) == []
    tight = {"settling_time_1pct_s": settle * 0.99, "peak_input": peak * 1.01}
    said = violated_constraints(result, constraints=tight, rating=False)
    assert said == [f"settling_time_1pct_s {settle:.3g} > {settle * 0.99:g}"]
    both = violated_constraints(result, constraints={"settling_time_1pct_s": settle * 0.99,
                                                     "peak_input": peak * 0.5}, rating=False)
    assert [s.split()[0] for s in both] == ["settling_time_1pct_s", "peak_input"]
    out = {"objective": "external_energy", "reference": {"run_id": "x", "objective": 1.0, "pareto": None,
                                                         "feasible": False, "violated": both}}
    assert reference_text(out).endswith(f"infeasible: {'; '.join(both)} (run x)")
    out["reference"] |= {"feasible": True, "violated": []}
    assert "infeasible" not in reference_text(out)


@pytest.mark.parametrize("override, says", [
    ("design.objective=cheapest", "design.objective must be one of external_energy"),
    ("design.method=annealing", "design.method must be one of bounded"),
    ("+design.constraints.nosuch_s=1.0", "design.constraints.nosuch_s: not a runs-table column"),
])
def test_bad_design_input_is_one_line_and_writes_nothing(override, says, tmp_path, capsys):
    root = tmp_path / "store"
    with pytest.raises(SystemExit) as exit_info:
        main(["+experiment=design_smd_lqr", override, f"store.root={root}", f"hydra.run.dir={tmp_path / 'h'}"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and says in err, err
    assert snapshot(root) == {}


def test_a_front_marks_the_pareto_set_and_places_the_reference(tmp_path, capsys):
    from analysis.figures import draw_front_smd_lqr
    from analysis.loaders import load_front

    root = tmp_path / "store"
    main(["+experiment=front_smd_lqr", "design.grid_points=3", f"store.root={root}",
          f"hydra.run.dir={tmp_path / 'hydra'}"])
    assert "Pareto-optimal" in capsys.readouterr().out
    front = load_front(root)
    assert len(front) == 4 and front["reference"].sum() == 1
    ref = front[front["reference"]].iloc[0]
    assert ref["values"][0] == 1.0 and ref["objective_x"] == "settling_time"
    # R = 1 is a grid point too: the reference and it are the same design, both on the front.
    twin = front[(~front["reference"]) & front["values"].map(lambda v: v[0] == 1.0)].iloc[0]
    assert ref["pareto"] and twin["pareto"] and ref["y_value"] == twin["y_value"]
    expected = pareto_mask(front["x_value"].to_numpy(float), front["y_value"].to_numpy(float),
                           front["feasible"].to_numpy(bool))
    np.testing.assert_array_equal(front["pareto"].to_numpy(bool), expected)
    fig = draw_front_smd_lqr(root=root)
    assert "on the front" in " ".join(t.get_text() for t in fig.texts)
    # R from 0.01 to 100 on a log-spaced grid: its colours on a log scale.
    from matplotlib.colors import LogNorm

    (candidates,) = [c for c in fig.axes[0].collections if c.get_label() == "candidates"]
    assert isinstance(candidates.norm, LogNorm)
    # (the candidates drawn: R = 100 settles past the horizon, and has no point)
    assert candidates.norm.vmin == pytest.approx(0.01) and candidates.norm.vmax >= 10 * candidates.norm.vmin




def test_candidates_are_derived_from_the_typed_study_without_a_spec_per_candidate(monkeypatch):
    from pipeline.study import build as build_module
    from pipeline.study import spec as spec_module
    from pipeline.study.design import Evaluator

    def configuration():
        return _design_config(objective="buffered_external_energy", method="grid",
                              parameters=[{"key": "controller.r", "lower": 0.1, "upper": 10.0},
                                          {"key": "system.zeta", "lower": 0.0, "upper": 1.0}])

    cfg = configuration()
    study = spec_from_config(cfg)
    design = design_spec(cfg["design"], study=study)

    def never(cfg):
        raise AssertionError("a candidate was validated from a configuration again")

    monkeypatch.setattr(spec_module, "spec_from_config", never)
    monkeypatch.setattr(build_module, "spec_from_config", never)
    evaluator = Evaluator(study=study, spec=design, sweep_id="sweep-x", execute=_execute)
    candidate = evaluator.evaluate([2.0, 0.4])
    derived = candidate.result.study.spec
    assert derived.controller.settings["r"] == 2.0 and derived.system_config.zeta == 0.4
    assert derived.supply is not None  # the buffered objective needs the supply analysis
    # The record says what ran: the values, the sweep, a plain run (not another design study).
    record = derived.config
    assert (record["controller"]["r"], record["system"]["zeta"], record["sweep_id"]) == (2.0, 0.4, "sweep-x")
    assert record["design"]["objective"] is None and record["supply"]["enabled"] is True
    # The same study as the configuration edited by hand makes.
    monkeypatch.undo()
    edited = configuration()
    edited["controller"]["r"], edited["system"]["zeta"], edited["sweep_id"] = 2.0, 0.4, "sweep-x"
    edited["design"]["objective"], edited["supply"] = None, {"enabled": True}
    by_hand = _execute(spec_from_config(edited))
    assert np.array_equal(by_hand.ledger.energy_J, candidate.result.ledger.energy_J)
    assert by_hand.runs_row(run_id="x", meta={})["config_json"] == candidate.result.runs_row(run_id="x",
                                                                                            meta={})["config_json"]
    assert study.controller.settings["r"] == 1.0 and study.config["sweep_id"] is None  # the base is untouched


def test_a_parameter_the_study_lacks_is_refused():
    from pipeline.study.design import DesignError

    cfg = _design_config(parameters=[{"key": "controller.rr", "lower": 0.1, "upper": 1.0}])
    with pytest.raises(DesignError, match=r"^design parameter 'controller.rr' is not a key of the configuration$"):
        design_spec(cfg["design"], study=spec_from_config(cfg))
