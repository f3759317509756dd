"""A sweep's combinations are validated without composing each one (issue 14, goal 1),
and still as strictly: a bad value anywhere in the sweep is refused in one line."""

from __future__ import annotations

import hydra
import pytest

from pipeline.cli import app


@pytest.fixture
def composes(monkeypatch):
    count = {"n": 0}
    original = hydra.compose

    def counted(*args, **kwargs):
        count["n"] += 1
        return original(*args, **kwargs)

    monkeypatch.setattr(hydra, "compose", counted)
    return count


def test_a_sweep_of_many_values_composes_once_or_twice(composes):
    values = ",".join(str(v / 10) for v in range(12))
    app.validate(["system=smd", f"system.zeta={values}", "sim.samples=51,101"], multirun=True)
    assert composes["n"] <= 2


def test_group_choices_are_still_composed(composes):
    app.validate(["system=smd,chain", "sim.samples=51"], multirun=True)
    assert composes["n"] >= 2


@pytest.mark.parametrize(("sweep", "message"), [
    ("system.zeta=0.1,0.5,x", "could not be converted to Float"),
    ("system.zeta=0.1,-3", "non-negative damping ratio"),
    ("sim.samples=51,2.5", "could not be converted to Integer"),
    ("system.nokey=1,2", "nokey"),
])
def test_a_bad_value_anywhere_in_the_sweep_is_refused(sweep, message):
    with pytest.raises(app.BadInput, match=message):
        app.validate(["system=smd", sweep], multirun=True)
