"""Roots of many scalar functions at once, each in its own bracket.

The energy layer locates where a channel's power, or the integral of a channel up to an
instant, changes sign inside thousands of sub-steps at once
(:mod:`pipeline.energy.gross_split`); each root is bracketed (the function's signs at
the bracket's ends differ), and all brackets advance together, one vectorised evaluation
of the function per step.
"""

from __future__ import annotations

from typing import Callable

import numpy as np


def bracketed_roots(f: Callable[[np.ndarray], np.ndarray], lo: np.ndarray, hi: np.ndarray, *,
                    rtol: float = 1e-14) -> np.ndarray:
    """Roots of ``f`` in many brackets ``[lo, hi]`` (``f(lo) f(hi) < 0``) at once.

    The Illinois variant of regula falsi: superlinear for smooth functions (about ten
    evaluations instead of bisection's 47), and it never leaves its bracket.

    Parameters
    ----------
    f : callable
        Evaluated elementwise: ``f(x)[k]`` is the ``k``-th function at ``x[k]``.
    lo, hi : ndarray, shape (K,)
        The brackets' ends [the argument's unit]; ``f(lo)`` and ``f(hi)`` of opposite signs.
    rtol : float
        Stop once every bracket is at most ``rtol`` of its starting width (or a root is
        hit exactly); at most 100 steps.

    Returns
    -------
    ndarray, shape (K,)
        The last estimate of each root, inside its bracket [the argument's unit].
    """
    f_lo, f_hi = f(lo), f(hi)
    width = hi - lo
    side = np.zeros(lo.shape, dtype=np.int8)
    x = 0.5 * (lo + hi)
    for _ in range(100):
        denom = f_hi - f_lo
        x = np.where(denom != 0, hi - f_hi * (hi - lo) / np.where(denom != 0, denom, 1.0), 0.5 * (lo + hi))
        x = np.clip(x, lo, hi)
        f_x = f(x)
        left = np.sign(f_x) == np.sign(f_lo)
        # Move the bracket end on the root's side; halve the stale end's value when the
        # same end is kept twice (Illinois), which restores superlinear convergence.
        lo = np.where(left, x, lo)
        f_lo = np.where(left, f_x, np.where(side == -1, 0.5 * f_lo, f_lo))
        hi = np.where(left, hi, x)
        f_hi = np.where(left, np.where(side == 1, 0.5 * f_hi, f_hi), f_x)
        side = np.where(left, 1, -1).astype(np.int8)
        if np.all((hi - lo <= rtol * width) | (f_x == 0)):
            break
    return x
