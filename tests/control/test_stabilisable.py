"""The stabilisability test LQR designs run first (:func:`pipeline.control.base.unstabilisable_mode`)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.control.base import ControllerError, unstabilisable_mode
from pipeline.control.designs import design_controller
from pipeline.systems.smd import build_smd


def _two_masses(*, k2: float, c2: float, b: list[float]):
    a = np.zeros((4, 4))
    a[:2, 2:] = np.eye(2)
    a[2:, :2] = -np.diag([1.0, k2])
    a[2:, 2:] = -np.diag([0.0, c2])
    return a, np.array([[0.0], [0.0], *([v] for v in b)])


@pytest.mark.parametrize("k2, c2, b, want", [
    (4.0, 0.0, [1.0, 1.0], None),  # both modes reached
    (4.0, 0.1, [1.0, 0.0], None),  # the unreached mode decays: stabilisable
    (4.0, 0.0, [1.0, 0.0], 2j),  # undamped and unreached (either of the pair)
    (0.0, 0.0, [1.0, 0.0], 0j),  # a rigid-body mode no force moves (a double pole at 0)
])
def test_unstabilisable_mode_by_the_pbh_test(k2, c2, b, want):
    a, bm = _two_masses(k2=k2, c2=c2, b=b)
    got = unstabilisable_mode(a=a, b=bm, discrete=False)
    if want is None:
        assert got is None, got
    else:
        assert got is not None and min(abs(got - want), abs(got - np.conj(want))) < 1e-9, got


def test_the_designs_still_run_on_a_controllable_plant():
    law = design_controller(design="lqr", model=build_smd(mass=1.0, stiffness=1.0, zeta=0.0), period=0.01)
    assert law.gain.shape == (1, 2)
    with pytest.raises(ControllerError, match="stabilisable"):
        from dataclasses import replace

        model = build_smd(mass=1.0, stiffness=1.0, zeta=0.0)
        design_controller(design="dlqr", model=replace(model, b=np.zeros((2, 1))), period=0.01)
