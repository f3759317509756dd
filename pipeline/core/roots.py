"""Roots of many scalar functions at once, each in its own bracket.

The energy layer locates where a channel's power, or the integral of a channel up to an
instant, changes sign inside thousands of sub-steps at once
(:mod:`pipeline.energy.gross_split`); each root is bracketed (the function's signs at
the bracket's ends differ), and all brackets advance together, one vectorised evaluation
of the function per step (:func:`bracketed_roots`).

One root in one bracket (the BPE's beam modes and its circuit's limits, a crossing time
of the gross split) is :func:`brentq`: the steps of scipy's C routine
(``scipy/optimize/Zeros/brentq.c``, Charles Harris' version of Brent's method: inverse
quadratic extrapolation, secant, bisection) in the same order of floating-point
operations, so the root is the float :func:`scipy.optimize.brentq` gives
(``tests/core/test_roots.py`` compares them). Importing :mod:`scipy.optimize` for it took
0.2 to 0.3 s (it imports scipy.sparse, scipy.special, scipy.spatial and scipy.fft), a
tenth of a default run's wall time.
"""

from __future__ import annotations

import math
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


#: scipy's defaults for :func:`scipy.optimize.brentq`.
XTOL = 2e-12
RTOL = 4 * 2.220446049250313e-16
MAXITER = 100


class RootError(ValueError):
    """No root found: the bracket holds no sign change, a value is NaN, or the
    iteration did not converge."""


def brentq(f: Callable[[float], float], a: float, b: float, *, xtol: float = XTOL, rtol: float = RTOL,
           maxiter: int = MAXITER) -> float:
    """A root of ``f`` in ``[a, b]`` (``f(a)`` and ``f(b)`` of opposite signs).

    Parameters
    ----------
    f : callable
        ``f(x) -> float``.
    a, b : float
        The bracket [x's unit].
    xtol, rtol : float
        The root is found to within ``xtol + rtol * |x|`` [x's unit, -].
    maxiter : int
        Most iterations.

    Returns
    -------
    float
        The root, the float :func:`scipy.optimize.brentq` returns for the same inputs.

    Raises
    ------
    RootError
        When ``f(a)`` and ``f(b)`` have the same sign, ``f`` gives NaN, or it does not
        converge within ``maxiter`` iterations.
    """
    if xtol <= 0 or rtol < RTOL:
        raise RootError(f"brentq: xtol must be > 0 and rtol >= {RTOL:g}, got {xtol:g} and {rtol:g}")

    def value(x: float) -> float:
        fx = float(f(x))
        if math.isnan(fx):
            raise RootError(f"brentq: the function value at x={x} is NaN")
        return fx

    xpre, xcur = float(a), float(b)
    xblk = fblk = spre = scur = 0.0
    fpre, fcur = value(xpre), value(xcur)
    if fpre * fcur > 0:
        raise RootError("brentq: f(a) and f(b) must have different signs")
    if fpre == 0:
        return xpre
    if fcur == 0:
        return xcur
    for _ in range(maxiter):
        if fpre != 0 and fcur != 0 and math.copysign(1.0, fpre) != math.copysign(1.0, fcur):
            xblk, fblk = xpre, fpre
            spre = scur = xcur - xpre
        if abs(fblk) < abs(fcur):
            xpre, xcur, xblk = xcur, xblk, xcur
            fpre, fcur, fblk = fcur, fblk, fcur
        delta = (xtol + rtol * abs(xcur)) / 2
        sbis = (xblk - xcur) / 2
        if fcur == 0 or abs(sbis) < delta:
            return xcur
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            if xpre == xblk:
                stry = -fcur * (xcur - xpre) / (fcur - fpre)  # interpolate
            else:
                dpre = (fpre - fcur) / (xpre - xcur)  # extrapolate
                dblk = (fblk - fcur) / (xblk - xcur)
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
            if 2 * abs(stry) < min(abs(spre), 3 * abs(sbis) - delta):
                spre, scur = scur, stry  # a good short step
            else:
                spre = scur = sbis
        else:
            spre = scur = sbis
        xpre, fpre = xcur, fcur
        xcur += scur if abs(scur) > delta else (delta if sbis > 0 else -delta)
        fcur = value(xcur)
    raise RootError(f"brentq: no convergence after {maxiter} iterations, value is {xcur}")


__all__ = ["bracketed_roots", "brentq", "RootError", "XTOL", "RTOL", "MAXITER"]
