"""Thesis Fig. 4.3: the damping ratio where the force source's net energy changes sign."""

from __future__ import annotations

import pandas as pd
import pytest

from analysis.crossover import crossover_from_sweep
from analysis.frames import sweep_frame
from analysis.loaders import load_runs, load_totals
from pipeline.study.crossover import Crossover, compute_energy, crossover_by_root
from tests.conftest import smd_config
from tests.analysis.test_analysis_support import SWEEP_ID, ZETAS, analysis_store  # noqa: F401  (fixture)

#: Spacing of the 31-point sweep over 0 .. 1.5.
RESOLUTION = ZETAS[1] - ZETAS[0]


@pytest.fixture(scope="module")
def sweep(analysis_store):  # noqa: F811
    root, _ = analysis_store
    runs = load_runs(root, sweep_id=SWEEP_ID)
    totals = load_totals(root, run_ids=runs["run_id"], primitives=["force", "damper"])
    return runs, totals


@pytest.mark.parametrize("measure, column", [("horizon", "energy_end_J"), ("transient", "energy_total_J")])
def test_sweep_and_root_agree_on_the_thesis_crossover(sweep, measure, column):
    runs, totals = sweep
    frame = sweep_frame(runs, totals, parameter="zeta", primitive="force", value=column)
    assert len(frame) == len(ZETAS)
    from_sweep = crossover_from_sweep(frame, parameter="zeta", value="force")
    assert from_sweep.measure == measure
    assert from_sweep.direction == "rising"  # absorbs at low damping, adds at high
    assert 0.6 < from_sweep.estimate < 0.8
    assert from_sweep.lower < from_sweep.estimate < from_sweep.upper
    assert from_sweep.width == pytest.approx(RESOLUTION)

    by_root = crossover_by_root(config=smd_config(), parameter="system.zeta", primitive="force",
                                measure=measure, bracket=(0.0, 1.5))
    assert by_root.method == "brentq" and by_root.measure == measure
    # One result type for the store's reading and the pipeline's computation.
    assert type(from_sweep) is Crossover and type(by_root) is Crossover
    assert 0.6 < by_root.estimate < 0.8
    assert abs(from_sweep.estimate - by_root.estimate) < RESOLUTION
    assert compute_energy(config=smd_config(), parameter="system.zeta", value=by_root.estimate,
                          primitive="force", measure=measure) == pytest.approx(0.0, abs=1e-12)


def test_root_inside_the_sweep_bracket_matches_the_full_bracket(sweep):
    runs, totals = sweep
    frame = sweep_frame(runs, totals, parameter="zeta", primitive="force", value="energy_end_J")
    coarse = crossover_from_sweep(frame, parameter="zeta", value="force")
    narrow = crossover_by_root(config=smd_config(), bracket=(coarse.lower, coarse.upper))
    wide = crossover_by_root(config=smd_config(), bracket=(0.0, 1.5))
    assert narrow.estimate == pytest.approx(wide.estimate, abs=1e-8)
    assert narrow.evaluations < wide.evaluations


def test_sweep_point_on_the_zero_and_no_sign_change():
    frame = pd.DataFrame({"zeta": [0.0, 0.5, 1.0, 1.5], "force": [-2.0, 0.0, 1.0, 3.0]})
    exact = crossover_from_sweep(frame, parameter="zeta", value="force")
    assert exact.estimate == 0.5 and exact.width == 0.0
    between = crossover_from_sweep(frame.drop(index=1), parameter="zeta", value="force")
    assert between.estimate == pytest.approx(2.0 / 3.0)
    with pytest.raises(ValueError, match="does not change sign"):
        crossover_from_sweep(frame.assign(force=[1.0, 2.0, 3.0, 4.0]), parameter="zeta", value="force")


def test_root_needs_a_bracket_around_the_sign_change():
    with pytest.raises(ValueError, match="same sign"):
        crossover_by_root(config=smd_config(), bracket=(0.0, 0.5))
    with pytest.raises(ValueError, match="measure"):
        compute_energy(config=smd_config(), parameter="system.zeta", value=0.1, primitive="force",
                       measure="forever")
