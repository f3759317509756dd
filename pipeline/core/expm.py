"""Matrix exponentials of a loop's generator, accurate enough to be raised to thousands
of powers.

A run's states at the samples are one transition matrix ``Phi = exp(F T)`` applied
over and over (:mod:`pipeline.dynamics.simulate`), so its rounding compounds. Two things
keep it small: a diagonal balancing of ``F`` by powers of two (:func:`balance_generator`,
an exact similarity that evens out a stiff loop's scales), and a Taylor series with
squaring in extended precision (:func:`expm_extended`). See "How the ledger is
exact" in docs/concepts.md.
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.linalg


def balance_generator(generator: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Diagonal similarity ``F = D B D^-1`` that evens out the scales of a stiff loop.

    Parameters
    ----------
    generator : ndarray, shape (n, n)
        ``F`` [1/s].

    Returns
    -------
    scale : ndarray, shape (n,)
        ``diag(D)``, powers of two (so the similarity is exact).
    balanced : ndarray, shape (n, n)
        ``B = D^-1 F D`` [1/s].
    """
    balanced, (scale, _) = scipy.linalg.matrix_balance(generator, permute=False, separate=True)
    return scale, balanced


def balanced_expm(generator: np.ndarray, t: float, *,
                  balancing: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """``exp(F t)`` through a diagonal balancing ``F = D B D^-1``.

    A loop that mixes a ~-1.6e9 1/s electrical pole with ~1 1/s structural modes has
    entries spanning many decades; the exponential of the balanced matrix is more
    accurate (about 20 times for the thesis' BPE loop), and :func:`expm_extended` gains
    two more digits.

    Parameters
    ----------
    generator : ndarray, shape (n, n)
        ``F`` [1/s].
    t : float
        [s].
    balancing : tuple of ndarray, optional
        :func:`balance_generator` of ``generator``, when already at hand.

    Returns
    -------
    ndarray, shape (n, n)
    """
    scale, balanced = balance_generator(generator) if balancing is None else balancing
    return expm_extended(balanced * t) * scale[:, None] / scale[None, :]


#: Largest state count for which :func:`expm_extended` works in extended precision (its
#: products run outside BLAS).
EXTENDED_EXPM_MAX_STATES = 64


@functools.lru_cache(maxsize=4)
def _taylor_blocks(degree: int, step: int) -> np.ndarray:
    """``1/k!`` for k = 0..degree as (blocks, step): row b holds k = b step .. b step + step - 1
    (zero past ``degree``), extended precision."""
    coef = np.zeros(((degree // step + 1) * step,), dtype=np.longdouble)
    coef[0] = 1
    for k in range(1, degree + 1):
        coef[k] = coef[k - 1] / k
    out = coef.reshape(-1, step)
    out.setflags(write=False)
    return out


def expm_extended(matrix: np.ndarray) -> np.ndarray:
    """``exp(M)`` by Taylor series and squaring in extended precision, rounded to float64.

    A run's states are one transition matrix raised to thousands of powers, so its
    rounding compounds: scipy's float64 ``expm`` of the stiff BPE loop (``|M|`` about 1e6)
    is good to 2e-12, which after 6000 steps is the whole error of the exact ledger
    (1.5e-12 J on the beam damping at 4 s). Here the series runs on ``M / 2^s`` with
    ``|M / 2^s|_1 <= 4`` (its terms stay below ``e^4``, so cancellation costs little of
    the 64-bit mantissa) and the ``s`` squarings round at ``1e-19``: about 1e-14 on that
    loop. Where ``numpy.longdouble`` is plain double (some platforms), or the matrix is
    large, this is scipy's ``expm``.

    Parameters
    ----------
    matrix : ndarray, shape (n, n)

    Returns
    -------
    ndarray, shape (n, n)
    """
    n = matrix.shape[0]
    if n > EXTENDED_EXPM_MAX_STATES or np.finfo(np.longdouble).eps > 1e-18 or not np.all(np.isfinite(matrix)):
        return scipy.linalg.expm(matrix)
    norm = float(np.abs(matrix).sum(axis=0).max())
    squarings = max(0, int(np.ceil(np.log2(norm / 4.0)))) if norm > 4.0 else 0
    x = matrix.astype(np.longdouble) / np.longdouble(2.0) ** squarings
    # Degree 40 (|x| <= 4: the first term left out is below 1e-24) by Paterson and
    # Stockmeyer's scheme: powers up to x^7, then Horner in x^7 (11 products, not 40).
    degree, step = 40, 7
    powers = [np.eye(n, dtype=np.longdouble), x]
    for _ in range(2, step + 1):
        powers.append(powers[-1] @ x)
    # Every block's polynomial in x (degree < 7) in one contraction.
    parts = (_taylor_blocks(degree, step) @ np.array(powers[:step]).reshape(step, -1)).reshape(-1, n, n)
    out = parts[-1]
    for block in range(degree // step - 1, -1, -1):
        out = out @ powers[step] + parts[block]
    for _ in range(squarings):
        out = out @ out
    return np.asarray(out, dtype=float)
