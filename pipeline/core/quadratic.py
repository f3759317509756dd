"""Quadratic forms ``z^T M z`` of many states at once.

A port's power, an interval's energy and a stored energy are each ``z^T M z`` of the
loop state (docs/concepts.md "How the ledger is exact"): :func:`quadratic_forms` evaluates every
sample of a run against every channel's matrix in one matrix product.
"""

from __future__ import annotations

import functools

import numpy as np


def quadratic_form(zs: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """``z^T M z`` for every state in ``zs`` (shape (..., n)), through one matrix product."""
    flat = np.ascontiguousarray(zs).reshape(-1, zs.shape[-1])
    return np.einsum("ij,ij->i", flat @ matrix, flat).reshape(zs.shape[:-1])


@functools.lru_cache(maxsize=64)
def _pair_indices(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(i, j, weight)`` over ``i <= j``: the off-diagonal pairs count twice."""
    rows_i, rows_j = np.triu_indices(n)
    weights = np.where(rows_i == rows_j, 1.0, 2.0)
    for a in (rows_i, rows_j, weights):
        a.setflags(write=False)
    return rows_i, rows_j, weights


def pair_coefficients(matrices: np.ndarray) -> np.ndarray:
    """Coefficients of ``z_i z_j`` (i <= j) in ``z^T M_p z``: shape (P, n(n+1)/2), for
    :func:`quadratic_forms` (a caller that evaluates the same matrices often keeps them)."""
    rows_i, rows_j, weights = _pair_indices(matrices.shape[-1])
    return np.ascontiguousarray(matrices[:, rows_i, rows_j] * weights[None, :])


def quadratic_forms(zs: np.ndarray, matrices: np.ndarray | None = None, *,
                    coefficients: np.ndarray | None = None) -> np.ndarray:
    """``z_k^T M_p z_k`` for states (K, n) and symmetric matrices (P, n, n): shape (K, P).

    Through the products ``z_i z_j`` (i <= j) once per state, then one (P, n(n+1)/2) x
    (n(n+1)/2, K) product for every matrix at once: half the multiplications of
    ``z^T (M z)`` and a single BLAS call, in row chunks so the intermediate stays small
    for long runs. The result is column-major (each matrix's values contiguous, the
    layout of the ledger's per-channel columns); ``coefficients`` from
    :func:`pair_coefficients` may stand in for ``matrices``.
    """
    k, n = zs.shape
    flat = pair_coefficients(matrices) if coefficients is None else coefficients
    p = flat.shape[0]
    out = np.empty((p, k))
    if p == 0 or k == 0:
        return out.T
    rows_i = _pair_indices(n)[0]
    # About 4 MiB of pair products per chunk: few enough calls for a 6000-sample run to
    # be one chunk, and bounded for long runs.
    chunk = max(1, 2**19 // rows_i.size)
    pairs = np.empty((rows_i.size, min(chunk, k)))
    for lo in range(0, k, chunk):
        hi = min(lo + chunk, k)
        # State-major rows make each product z_i * z_{i..n} one contiguous operation.
        part = np.ascontiguousarray(zs[lo:hi].T)
        col = 0
        for i in range(n):
            np.multiply(part[i], part[i:], out=pairs[col:col + n - i, : hi - lo])
            col += n - i
        np.matmul(flat, pairs[:, : hi - lo], out=out[:, lo:hi])
    return out.T
