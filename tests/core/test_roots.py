"""Brent's root finder (:func:`pipeline.core.roots.brentq`) against scipy's: the same
float for the same function, bracket and tolerances, and the same refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.optimize

from pipeline.core.roots import RootError, brentq


def _cases():
    rng = np.random.default_rng(7)
    # Smooth, flat, steep, oscillating and piecewise functions, brackets on either side.
    yield (lambda x: x * x - 2.0), 0.0, 2.0, {}
    yield (lambda x: math.cos(x) + 1.0 / math.cosh(x)), 0.0, math.pi, {"xtol": 1e-15}
    yield (lambda x: math.cos(x) + 1.0 / math.cosh(x)), 4 * math.pi, 5 * math.pi, {"xtol": 1e-15}
    yield (lambda x: (x - 0.3) ** 3), -1.0, 2.0, {"xtol": 1e-6}
    yield (lambda x: math.exp(x) - 1e6), 0.0, 30.0, {"xtol": 1e-12, "rtol": 1e-10}
    yield (lambda x: math.tanh(50 * (x - 0.123456789))), 0.0, 1.0, {}
    yield (lambda x: -1.0 if x < 0.7 else 1.0), 0.0, 1.0, {}
    yield (lambda x: x), 0.0, 1.0, {}  # a root at the bracket's end
    for _ in range(40):
        c = rng.uniform(-3, 3, size=4)
        lo, hi = sorted(rng.uniform(-5, 5, size=2))

        def poly(x, c=c):
            return ((c[0] * x + c[1]) * x + c[2]) * x + c[3]

        if poly(lo) * poly(hi) <= 0:
            yield poly, lo, hi, {"xtol": 10.0 ** rng.uniform(-15, -6)}
    for h in (1e-3, 0.008, 0.5):  # the gross split's sub-steps: xtol relative to the step
        yield (lambda t, h=h: math.sin(2 * math.pi * t / h - 1.0)), 0.0, 0.3 * h, {"xtol": 1e-14 * h}


@pytest.mark.parametrize("case", list(_cases()), ids=lambda case: f"[{case[1]:.3g},{case[2]:.3g}]")
def test_the_same_root_as_scipy(case):
    f, a, b, options = case
    expected = scipy.optimize.brentq(f, a, b, **options)
    found = brentq(f, a, b, **options)
    assert found == expected or (math.isnan(found) and math.isnan(expected)), (found, expected)
    assert math.copysign(1.0, found) == math.copysign(1.0, expected)


def test_refusals_are_one_line():
    with pytest.raises(RootError, match="different signs"):
        brentq(lambda x: x * x + 1.0, -1.0, 1.0)
    with pytest.raises(RootError, match="NaN"):
        brentq(lambda x: math.nan, -1.0, 1.0)
    # A root so flat that neither converges within 100 iterations at the default xtol.
    with pytest.raises(RuntimeError, match="converge"):
        scipy.optimize.brentq(lambda x: (x - 0.3) ** 3, -1.0, 2.0)
    with pytest.raises(RootError, match="no convergence after 100 iterations"):
        brentq(lambda x: (x - 0.3) ** 3, -1.0, 2.0)
    with pytest.raises(RootError, match="xtol"):
        brentq(lambda x: x, -1.0, 1.0, xtol=0.0)
    assert issubclass(RootError, ValueError)
