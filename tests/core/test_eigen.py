"""Eigenvalues of a stack spread over the cores (pipeline.core.eigen)."""

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from pipeline.core.eigen import SIDE_BY_SIDE_STATES, map_side_by_side, stack_eigvals


@pytest.mark.parametrize("count", [1, 2, 7])
@pytest.mark.parametrize("states", [SIDE_BY_SIDE_STATES, SIDE_BY_SIDE_STATES + 1, 40])
def test_a_stack_has_the_eigenvalues_of_the_batched_calls_on_one_thread(count, states):
    rng = np.random.default_rng(states * 10 + count)
    # Widely spread scales, as a stiff loop's generator has.
    matrices = rng.standard_normal((count, states, states)) * np.logspace(0, 6, states)
    masses = matrices[::-1] + states * np.eye(states)
    with threadpool_limits(limits=1, user_api="blas"):
        expected = np.linalg.eigvals(matrices)
        expected_pairs = np.linalg.eigvals(np.linalg.solve(masses, matrices))
    got = stack_eigvals(f=matrices)
    assert got.shape == (count, states)
    assert np.array_equal(got, expected)
    assert np.array_equal(stack_eigvals(f=matrices, e=masses), expected_pairs)


def test_a_stack_of_real_spectra_stays_real_as_numpy_returns_it():
    diagonal = np.stack([np.diag(np.arange(1.0, SIDE_BY_SIDE_STATES + 3) * (k + 1)) for k in range(3)])
    got = stack_eigvals(f=diagonal)
    assert got.dtype == np.linalg.eigvals(diagonal).dtype
    assert np.array_equal(np.sort(got, axis=1), np.sort(np.linalg.eigvals(diagonal), axis=1))


def test_map_side_by_side_keeps_the_order_and_raises_the_first_failure():
    assert map_side_by_side(lambda a, b: a * b, [1, 2, 3], [4, 5, 6], states=SIDE_BY_SIDE_STATES + 1) == [4, 10, 18]

    def fail_on_odd(k):
        if k % 2:
            raise ValueError(f"odd {k}")
        return k

    with pytest.raises(ValueError, match="odd 1"):
        map_side_by_side(fail_on_odd, [0, 1, 2, 3], states=SIDE_BY_SIDE_STATES + 1)


def test_a_large_loops_root_locus_equals_the_one_thread_serial_one(monkeypatch):
    from pipeline.core import eigen
    from pipeline.systems.bpe import beam as bm
    from pipeline.systems.bpe import circuit as cc
    from tests import thesis_data

    settings = {**thesis_data.structure_settings(), "n_modes": 12}  # 26 states
    structure = bm.assemble_piezostructure(beam=thesis_data.beam(), patches=thesis_data.patches(),
                                           material=thesis_data.material(), **settings)
    circuit = thesis_data.circuit()
    grid = np.linspace(-260.0, 30.0, 29)
    grid = grid[grid != 0]
    side_by_side = cc.root_locus(structure=structure, circuit=circuit, n_ratios=grid)
    monkeypatch.setattr(eigen, "SIDE_BY_SIDE_STATES", 10**6)
    with threadpool_limits(limits=1, user_api="blas"):
        serial = cc.root_locus(structure=structure, circuit=circuit, n_ratios=grid)
    assert side_by_side.shape == (grid.size, 26)
    assert np.array_equal(side_by_side, serial)
