"""Energy allocation: the split of many initial conditions against simulating them (make bench).

Printed: the time to allocate once and split 100,000 initial conditions of the thesis'
SMD loop, the time to simulate 100 of them one by one (:func:`execute_study`: exact
ledger at 501 samples and its whole-transient totals), both as a ratio of the two
batches and per initial condition, with the core count; and the largest relative
difference between the split and the simulated whole-transient totals.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from pipeline.energy.allocation import compute_allocation
from pipeline.study.build import build_study
from pipeline.study.result import execute_study
from tests.conftest import smd_config
from tests.benchmarks.timing import best_of

SPLIT_COUNT = 100_000
SIMULATED_COUNT = 100




def test_split_vs_simulation(benchmark):
    study = build_study(smd_config())
    rng = np.random.default_rng(2024)
    x0s = rng.normal(scale=[0.5, 0.5], size=(SPLIT_COUNT, 2))

    def split_all():
        return compute_allocation(loop_energy=study.loop_energy).split(x0s)

    def simulate_some():
        return [execute_study(dataclasses.replace(study, x0=x0)) for x0 in x0s[:SIMULATED_COUNT]]

    split = benchmark(split_all)
    t_split, _ = best_of(split_all, repeat=5)
    t_sim, results = best_of(simulate_some, repeat=2)
    simulated = np.stack([r.ledger.total_J for r in results])
    rel = np.abs(split[:SIMULATED_COUNT] - simulated) / np.abs(simulated)
    # The storage primitives' totals are -E_p; a state at rest stores (almost) nothing.
    big = np.abs(simulated) > 1e-12 * np.abs(simulated).max(axis=1, keepdims=True)
    worst = float(rel[big].max())
    batch_ratio = t_sim / t_split
    per_ic = (t_sim / SIMULATED_COUNT) / (t_split / SPLIT_COUNT)
    print(
        f"\n[SMD allocation, {os.cpu_count()} cores] simulating {SIMULATED_COUNT} ICs one by one / "
        f"allocating and splitting {SPLIT_COUNT} ICs: time ratio {batch_ratio:.1f} "
        f"(per IC {per_ic:.3g}x; absolute: split {t_split * 1e3:.2f} ms, "
        f"simulate {t_sim * 1e3:.1f} ms)\n"
        f"  split vs simulated whole-transient totals, {SIMULATED_COUNT} ICs: "
        f"largest relative difference {worst:.2e}"
    )
    assert worst <= 1e-9
    # Goals: 1000 times as many initial conditions split in a tenth of the time that
    # simulating them takes (measured: about 60 times less on 2 cores).
    assert batch_ratio > 10.0
    assert per_ic > 1e4
