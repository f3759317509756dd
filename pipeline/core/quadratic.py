"""The exact energy ledger: power and energy of every primitive from quadratic forms.

Every port power is ``P = s^T Q s`` and the loop is linear between samples
(:mod:`pipeline.simulate`), so in loop coordinates ``P = z^T Q_z z`` with
``Q_z = L^T Q L``. The energy through a port over one sample interval that starts at
``z_k`` is exactly

    E_k = z_k^T G z_k,   G = integral_0^T exp(F^T t) Q_z exp(F t) dt,

computed once per primitive, either from the Lyapunov equation ``F^T X + X F = -Q_z``
(``G = X - Phi^T X Phi``; used whenever the Sylvester operator is well conditioned,
which includes stiff loops) or, where that is singular (held inputs, undamped modes),
from Van Loan's block exponential of ``[[-F^T, Q_z], [0, F]]``. No quadrature is
involved, so the balance closes to rounding at any sample count. The thesis' Simpson's
rule is evaluated beside it for comparison.

Gross energies (supplied and absorbed separately) are split where the power changes
sign: for a port, where its effort or its flow does (:func:`find_crossings`,
:func:`split_factored`); for any other quadratic channel, on the power itself
(:func:`gross_energies`). The README's "How the ledger is exact" says why each is exact
and where a fixed sub-step can still miss a pair of crossings.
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
