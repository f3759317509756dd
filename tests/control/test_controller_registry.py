"""Controllers as plug-ins (issue 26, item 3): every design is one module of
``pipeline/control/designs`` with its settings schema and a YAML file, found by the
registry; the ``controller`` group's schema is built from what is registered."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml

from pipeline.control.base import ControllerError, Design, DesignOutcome
from pipeline.control.designs import (
    AUTO,
    SHARED_KEYS,
    design_controller,
    design_settings,
    get_design,
    registry,
    settings_schema,
)
from pipeline.systems.smd import build_smd

CONF = Path(__file__).resolve().parents[2] / "conf" / "controller"


def test_the_thesis_designs_are_registered_by_their_modules():
    designs = registry()
    assert {"dlqr", "place", "lqr", "energy_lqr", "none"} <= set(designs)
    for name, design in designs.items():
        assert isinstance(design, Design) and design.name == name
        assert design.settings is None or dataclasses.is_dataclass(design.settings)


def test_every_design_has_a_yaml_and_every_yaml_a_design():
    stems = {p.stem for p in CONF.glob("*.yaml")}
    assert stems == {AUTO, *registry()}
    for path in CONF.glob("*.yaml"):
        body = yaml.safe_load(path.read_text())
        assert body["design"] == path.stem
        assert body["defaults"] == ["controller_schema", "_self_"]
        if path.stem == AUTO:
            continue
        # A YAML sets only keys of its own design (and the shared ones).
        own = {f.name for f in dataclasses.fields(registry()[path.stem].settings or _Empty)}
        assert set(body) - {"defaults"} <= own | set(SHARED_KEYS), path.name


@dataclasses.dataclass
class _Empty:
    pass


def test_the_group_schema_holds_every_designs_settings_once():
    fields = {f.name: f for f in dataclasses.fields(settings_schema())}
    assert list(fields)[:2] == list(SHARED_KEYS)
    for design in registry().values():
        for spec in dataclasses.fields(design.settings or _Empty):
            assert spec.name in fields
            assert fields[spec.name].default == spec.default


def test_a_design_gets_only_its_own_settings_from_a_composed_block():
    block = {"design": "place", "q": [1.0, 2.0], "r": 3.0, "poles": [-1.0, -3.0], "discrete": False,
             "force_limit": None}
    place = design_settings(get_design("place"), block)
    assert dataclasses.asdict(place) == {"poles": [-1.0, -3.0]}
    dlqr = design_settings(get_design("dlqr"), block)
    assert dataclasses.asdict(dlqr) == {"q": [1.0, 2.0], "r": 3.0}
    assert design_settings(get_design("none"), block) is None
    # Missing keys take the schema's defaults.
    assert design_settings(get_design("dlqr"), {}).r == 1.0


def test_a_setting_no_design_declares_is_refused_in_one_line():
    model = build_smd(mass=1.0, stiffness=1.0, zeta=0.1)
    with pytest.raises(ControllerError) as info:
        design_controller(design="dlqr", model=model, period=0.01, settings={"rr": 2.0})
    assert "\n" not in str(info.value) and "'rr'" in str(info.value)


def test_the_typed_settings_and_the_block_give_the_same_law():
    model = build_smd(mass=1.0, stiffness=1.0, zeta=0.1)
    typed = get_design("dlqr").settings(q=[2.0, 1.0], r=0.5)
    a = design_controller(design="dlqr", model=model, period=0.01, settings=typed)
    b = design_controller(design="dlqr", model=model, period=0.01, settings={"q": [2.0, 1.0], "r": 0.5})
    assert np.array_equal(a.gain, b.gain) and a.info == b.info


def test_designs_declaring_one_key_differently_are_refused(monkeypatch):
    @dataclasses.dataclass
    class Clash:
        r: float = 2.0  # dlqr's r defaults to 1.0

    clash = Design(name="clash", design=lambda problem: DesignOutcome(gain=np.zeros((1, 2)), sampled=False),
                   settings=Clash)
    monkeypatch.setattr("pipeline.control.designs.registry", lambda: {**registry(), "clash": clash})
    settings_schema.cache_clear()
    try:
        with pytest.raises(ControllerError, match="declare controller.r differently"):
            settings_schema()
    finally:
        settings_schema.cache_clear()
