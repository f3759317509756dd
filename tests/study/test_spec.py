"""The study spec (pipeline/study/spec.py): a configuration validated once, typed, and
carried through build and execute; the supply block parsed once into a SupplySpec."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pipeline.control.base import ControllerError
from pipeline.dynamics.simulate import SimulationError
from pipeline.energy.supply import BufferKind, SupplyError, SupplySpec, supply_spec
from pipeline.study.build import build_study
from pipeline.study.result import execute_study
from pipeline.study.spec import ControllerSpec, SimSpec, StudySpec, spec_from_config
from tests.conftest import smd_config


def test_spec_types_the_blocks_the_layers_below_read():
    cfg = smd_config(sim__samples=301, controller__r=2.5, controller__force_limit=3.0)
    cfg["sim"]["ledger_stride"] = 4
    cfg["supply"] = {"enabled": True, "buffer": {"kind": "capacitor", "capacitance_F": 2.0, "voltage_V": 3.0},
                     "efficiency": 0.81, "channels": ["force"]}
    spec = spec_from_config(cfg)
    assert spec.system == "smd"
    assert spec.sim == SimSpec(horizon_s=4.0, samples=301, ledger_stride=4)
    assert spec.sim.period_s == 4.0 / 300
    assert spec.controller == ControllerSpec(design="dlqr", settings={"q": None, "r": 2.5, "poles": None,
                                                                       "discrete": True}, force_limit=3.0)
    assert spec.supply.buffer.kind is BufferKind.CAPACITOR
    assert spec.supply.buffer.capacity_J == 0.5 * 2.0 * 3.0 ** 2
    assert spec.supply.buffer.efficiency == 0.81
    assert spec.supply.channels == ("force",)
    assert spec.recording is False
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.system = "chain"  # type: ignore[misc]


def test_the_study_carries_its_spec_and_the_result_reads_it():
    cfg = smd_config(sim__samples=101)
    cfg["sim"]["ledger_stride"] = 7
    cfg["supply"] = {"enabled": True, "buffer": {"kind": "energy", "capacity_J": 1e-3}, "efficiency": 0.9,
                     "channels": None}
    spec = spec_from_config(cfg)
    study = build_study(spec)
    assert study.spec is spec
    assert study.supply is spec.supply and study.ledger_stride == 7
    assert (study.horizon, study.samples) == (spec.sim.horizon_s, spec.sim.samples)
    assert study.loop.period == spec.sim.period_s
    result = execute_study(study)
    # Every 7th sample and the last one.
    assert result.kept_samples.tolist() == [*range(0, 101, 7), 100]
    assert [s.primitive for s in result.supply] == ["force"]
    assert result.supply[0].buffer is spec.supply.buffer  # parsed once, not again after the build


def test_a_spec_and_its_configuration_build_the_same_study():
    cfg = smd_config(controller__design="place")
    from_cfg = execute_study(build_study(cfg))
    from_spec = execute_study(build_study(spec_from_config(cfg)))
    assert np.array_equal(from_cfg.ledger.energy_J, from_spec.ledger.energy_J)
    assert from_cfg.runs_row(run_id="x", meta={})["config_json"] == from_spec.runs_row(run_id="x",
                                                                                       meta={})["config_json"]


def test_a_spec_refuses_bad_input_with_one_line():
    cases = [
        (smd_config(sim__horizon=-1.0), SimulationError, "sim.horizon must be a positive time"),
        (smd_config(sim__samples=1), SimulationError, "sim.samples must be an integer >= 2"),
        (smd_config(controller__q=[1.0, math.inf]), ControllerError, "controller.q must hold finite numbers"),
    ]
    bad_supply = smd_config()
    bad_supply["supply"] = {"enabled": True, "buffer": {"kind": "flywheel"}, "efficiency": 1.0}
    cases.append((bad_supply, SupplyError, "supply.buffer.kind must be one of"))
    for cfg, error, text in cases:
        with pytest.raises(error) as info:
            spec_from_config(cfg)
        message = str(info.value)
        assert text in message and "\n" not in message


def test_supply_spec_is_none_unless_enabled():
    assert supply_spec(None) is None
    assert supply_spec({"enabled": False, "buffer": {"kind": "flywheel"}}) is None
    spec = supply_spec({"enabled": True})
    assert isinstance(spec, SupplySpec) and spec.channels is None
    assert spec.buffer.kind is BufferKind.ENERGY and math.isinf(spec.buffer.capacity_J)


def test_a_channel_the_model_lacks_is_refused_by_the_build():
    cfg = smd_config()
    cfg["supply"] = {"enabled": True, "channels": ["opamp_rails"]}
    spec = spec_from_config(cfg)  # the spec cannot know the model's channels ...
    assert isinstance(spec, StudySpec)
    with pytest.raises(SupplyError, match="supply.channels: no channel 'opamp_rails' in the smd model"):
        build_study(spec)  # ... the build does
