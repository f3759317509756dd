"""The golden stores' tolerance mode (``tests/golden/compare.py``, issue 28): what it lets
performance work move and what it refuses, on hand-made columns (no process)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.golden.compare import (ENERGY, ENERGY_TOLERANCE, EXACT, RELATIVE_TOLERANCE, SCALAR, SERIES, column_kind,
                                  compare_fingerprints, compare_tables, deviation, main)

SCALE_J = 2.0  # the run's gross energy flow [J]


def test_columns_are_compared_by_their_kind():
    floats, ints = np.zeros(3), np.zeros(3, dtype=np.int64)
    assert column_kind("ledger", "energy_J", floats) == ENERGY
    assert column_kind("allocation", "value", floats) == SERIES  # J per squared state unit
    assert column_kind("runs", "opamp_peak_power_W", floats) == SCALAR
    assert column_kind("ledger", "power_W", floats) == SERIES
    assert column_kind("ledger", "sample", ints) == EXACT
    assert column_kind("runs", "gain[len]", ints) == EXACT


@pytest.mark.parametrize("fraction, ok", [(0.5, True), (2.0, False)])
def test_an_energy_may_move_by_its_tolerance_of_the_gross_flow(fraction, ok):
    want = np.array([0.0, 1e-3, 1.5])
    have = want + np.array([0.0, fraction * ENERGY_TOLERANCE * SCALE_J, 0.0])
    assert deviation("ledger", "energy_J", want, have, scale_J=SCALE_J).ok is ok


@pytest.mark.parametrize("fraction, ok", [(0.5, True), (2.0, False)])
def test_a_peak_may_move_by_its_relative_tolerance_value_by_value(fraction, ok):
    # The small peak is judged by its own size, not the large one's.
    want = np.array([1e-6, 3.0])
    have = want * np.array([1.0 + fraction * RELATIVE_TOLERANCE, 1.0])
    assert deviation("runs", "settling_time_5pct_s", want, have, scale_J=SCALE_J).ok is ok


def test_a_series_is_judged_against_its_largest_magnitude():
    want = np.array([-4.0, 1e-14, 2.0])
    have = want + np.array([0.0, 3e-10, 0.0])  # huge relative to the sample, 7.5e-11 of the column
    assert deviation("states", "value", want, have, scale_J=SCALE_J).ok
    assert not deviation("states", "value", want, want + np.array([0.0, 5e-10, 0.0]), scale_J=SCALE_J).ok


def test_integers_nulls_lengths_and_missing_columns_are_exact():
    ints = np.array([1, 2, 3])
    assert not deviation("ledger", "sample", ints, ints + np.array([0, 0, 1]), scale_J=SCALE_J).ok
    with_null = np.array([1.0, np.nan])
    assert not deviation("runs", "vcc_V", with_null, np.array([1.0, 1.0]), scale_J=SCALE_J).ok
    assert deviation("runs", "vcc_V", with_null, with_null.copy(), scale_J=SCALE_J).ok
    assert not deviation("ledger", "power_W", np.zeros(3), np.zeros(4), scale_J=SCALE_J).ok
    gone = compare_tables({"runs": {"vcc_V": np.ones(1)}}, {"runs": {}}, scale_J=SCALE_J)
    assert [d.ok for d in gone] == [False]


def test_fingerprints_compare_row_counts_exactly_and_samples_by_tolerance():
    def fp(values, n):
        return {"ledger": {"energy_J": {"digest": "x", "n": n, "dtype": "float64", "sample": list(values)}}}

    base = fp([0.0, 1.0], 6001)
    close = fp([0.0, 1.0 + 0.1 * ENERGY_TOLERANCE * SCALE_J], 6001)
    assert all(d.ok for d in compare_fingerprints(base, close, scale_J=SCALE_J))
    assert not all(d.ok for d in compare_fingerprints(base, fp([0.0, 1.0], 6000), scale_J=SCALE_J))
    assert not all(d.ok for d in compare_fingerprints(base, fp([0.0, 1.1], 6001), scale_J=SCALE_J))


def test_unknown_case_names_are_refused(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--tolerance", "no_such_case"])
    assert exc.value.code == 2
    assert "no_such_case" in capsys.readouterr().err
