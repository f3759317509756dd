"""The thesis' quadrature: Simpson's rule on the sampled power (ENERGY1A.M's ``integral.m``).

The exact ledger needs no quadrature; this is the comparison figure stored beside it
(``energy_simpson_J``).
"""

from __future__ import annotations

import numpy as np


def simpson_cumulative(power: np.ndarray, period: float) -> np.ndarray:
    """Cumulative Simpson's 1/3 rule of sampled power, as the thesis' ``integral.m``.

    Parameters
    ----------
    power : ndarray, shape (N, ...)
        Power at equally spaced samples [W].
    period : float
        Sample spacing [s].

    Returns
    -------
    ndarray, shape (N, ...)
        Energy from ``t = 0`` [J]. At even sample indices (0, 2, 4, ...) it is the
        composite Simpson rule; at odd indices, the rule of
        :func:`scipy.integrate.cumulative_simpson` (each interval from the parabola
        through it and a neighbour; the thesis' script leaves those points unusable,
        "ignore every other point"). The same arithmetic as scipy's, along axis 0 and
        without its copies.
    """
    n = power.shape[0]
    if n < 3:
        # Imported here: scipy.integrate is a quarter of a second of every process's
        # start, and only a run of one or two samples needs it.
        import scipy.integrate

        return scipy.integrate.cumulative_trapezoid(power, dx=period, axis=0, initial=0.0)
    d = period / 3
    pieces = np.empty((n,) + power.shape[1:])
    pieces[0] = 0.0
    # Interval [x_i, x_i+1] for even i from the parabola through x_i..x_i+2, for odd i
    # from the one through x_i-1..x_i+1; the last interval always from the latter.
    # Scaling by 5/4 is 5 then /4 to the bit (powers of two commute with rounding), so
    # each piece is scipy's d * ((5 f1 / 4 + 2 f2) - f3 / 4), computed in place.
    f1, f2, f3 = power[0:-2:2], power[1:-1:2], power[2::2]
    for out, near, far in ((pieces[1:-1:2], f1, f3), (pieces[2::2], f3, f1)):
        np.multiply(near, 1.25, out=out)
        out += 2.0 * f2
        out -= 0.25 * far
        out *= d
    if n % 2 == 0:
        pieces[-1] = d * (5 * power[-1] / 4 + 2 * power[-2] - power[-3] / 4)
    np.cumsum(pieces, axis=0, out=pieces)
    return pieces
