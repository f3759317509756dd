"""Timing helper shared by the benchmarks."""

from __future__ import annotations

import time


def best_of(fn, repeat: int = 3):
    """Shortest wall time of ``repeat`` calls of ``fn`` [s], and the last result."""
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def best_of_interleaved(fns: dict, repeat: int = 30, run_length: int = 1) -> tuple[dict, dict]:
    """Shortest wall time [s] of each of ``fns`` (name -> callable) over ``repeat``
    rounds in which each takes a turn of ``run_length`` calls, and each one's last
    result.

    Taking turns puts every contender through the same phases of a machine whose speed
    wanders (a virtual machine's neighbours), so their ratio does not depend on which
    ran during a slow spell. What ran just before leaves the caches to the next, so two
    contenders simply alternate; three or more take each round in a new order
    (shuffled, fixed seed), so that each follows every other about equally often. With
    ``run_length`` 1 each call follows another contender's; longer turns time each one
    mostly right after itself, as in a sweep that calls it over and over.
    """
    import random

    best = {name: float("inf") for name in fns}
    out = {}
    names = list(fns)
    shuffle = random.Random(0).shuffle if len(names) > 2 else (lambda _names: None)
    for _ in range(repeat):
        shuffle(names)
        for name in names:
            fn = fns[name]
            for _ in range(run_length):
                t0 = time.perf_counter()
                out[name] = fn()
                best[name] = min(best[name], time.perf_counter() - t0)
    return best, out
