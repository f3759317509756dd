"""Dense eigenvalue problems spread over the cores.

The QR iterations of a dense nonsymmetric eigenvalue problem run on one core whatever
BLAS's thread count (only the Hessenberg reduction uses it), so a stack of large problems
(a root locus of a reduced finite-element model: hundreds of turns ratios at hundreds of
states) is solved fastest one problem per core, with BLAS held to one thread meanwhile.
Small stacks keep the single batched call: threads would cost more than they save.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from typing import Callable, Iterable, TypeVar

import numpy as np

T = TypeVar("T")

#: Stacks of matrices with more states than this are solved side by side over the cores.
#: From about 18 states on, two threads beat one batched call on this 2-core machine
#: (291 problems of 18 states: 40 ms against 65 ms; of 258 states: 9.5 s against 18 s).
SIDE_BY_SIDE_STATES = 16


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def map_side_by_side(func: Callable[..., T], *iterables: Iterable, states: int) -> list[T]:
    """``list(map(func, *iterables))``, one call per core at a time for large problems.

    Parameters
    ----------
    func : callable
        Dense linear algebra on ``states``-sized matrices, thread-safe.
    *iterables
        Its arguments, as for :func:`map`.
    states : int
        The problems' size: above :data:`SIDE_BY_SIDE_STATES` the calls run in a thread
        per core with BLAS held to one thread (so their results do not depend on BLAS's
        thread setting), else one after another as they are.

    Returns
    -------
    list
        ``func``'s results in the order of the arguments.
    """
    calls = list(zip(*iterables))
    workers = min(_cores(), len(calls))
    if states <= SIDE_BY_SIDE_STATES or workers < 2:
        return [func(*args) for args in calls]
    # A large-model dependency only: its import and first use cost a few milliseconds.
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"), ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(func, *zip(*calls)))


def _eigvals(f: np.ndarray, e: np.ndarray | None) -> np.ndarray:
    return np.linalg.eigvals(f if e is None else np.linalg.solve(e, f))


def stack_eigvals(*, f: np.ndarray, e: np.ndarray | None = None) -> np.ndarray:
    """Eigenvalues of each matrix of a stack, or of each ``E^-1 F`` of a stack of pairs
    (:func:`numpy.linalg.solve`, then :func:`numpy.linalg.eigvals`).

    Above :data:`SIDE_BY_SIDE_STATES` states the stack is split over the cores
    (:func:`map_side_by_side`), so the eigenvalues do not depend on the machine's core
    count or BLAS's thread setting: they are those of the batched calls on one thread,
    bit for bit.

    Parameters
    ----------
    f : ndarray, shape (k, n, n)
    e : ndarray, shape (k, n, n), optional
        Nonsingular; the identity when not given.

    Returns
    -------
    ndarray of complex, shape (k, n)
        In LAPACK's order per matrix (real when every eigenvalue of the stack is, as
        :func:`numpy.linalg.eigvals` returns them).
    """
    n = f.shape[-1]
    if n <= SIDE_BY_SIDE_STATES:
        return _eigvals(f, e)
    chunks = min(_cores(), f.shape[0])
    f_parts = np.array_split(f, chunks)
    e_parts = [None] * chunks if e is None else np.array_split(e, chunks)
    return np.concatenate(map_side_by_side(_eigvals, f_parts, e_parts, states=n))
