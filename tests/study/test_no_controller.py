"""With no controller the actuators' force sources are not listed (the structure and
the balance are all there), and a supply analysis of a force that is not there is refused."""

from __future__ import annotations

import pytest
from hydra import compose, initialize_config_dir

from pipeline.cli.app import CONF_DIR
from pipeline.config.schemas import register_configs
from pipeline.study.build import build_study
from pipeline.study.result import execute_study


def compose_cfg(*overrides: str):
    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


# --------------------------------------------------------------------- no controller, no force source
@pytest.mark.parametrize("overrides", [
    ["system=chain", "controller=none"],
    ["system=chain", "controller=none", "system.masses=[1,2,1,3]", "system.stiffnesses=[1,1,2,1]",
     "system.actuators=[2,4]", "ic.mode=2"],
    ["system=smd", "controller=none"],
    ["system=smd", "controller=none", "system.zeta=0"],
])
def test_no_controller_lists_no_force_source(overrides):
    result = execute_study(build_study(compose_cfg(*overrides, "sim.samples=41", "sim.horizon=2.0")))
    names = result.ledger.names
    assert not any(name.startswith("force") for name in names), names
    assert not any(p.kind.value == "source" for p in result.ledger.primitives), names
    # The structure is all there (a damper of coefficient 0 included) and the balance holds.
    assert any(name.startswith("damper") for name in names)
    totals = result.totals_columns(run_id="r")
    assert len(totals["primitive"].codes) == len(names)
    assert result.ledger.max_relative_residual < 1e-9


def test_no_controller_refuses_a_supply_analysis_of_its_force_before_running():
    from pipeline.energy.supply import SupplyError

    with pytest.raises(SupplyError) as err:
        build_study(compose_cfg("system=smd", "controller=none", "supply.enabled=true", "supply.channels=[force]"))
    assert "\n" not in str(err.value) and "'force'" in str(err.value)
    study = build_study(compose_cfg("system=smd", "controller=none"))
    assert [p.name for p in study.parts.model.primitives] == [p.name for p in study.model.primitives]


@pytest.mark.parametrize("overrides", [["system=chain"], ["system=smd"]])
def test_with_a_controller_the_force_source_is_listed(overrides):
    result = execute_study(build_study(compose_cfg(*overrides, "sim.samples=41", "sim.horizon=2.0")))
    sources = [p.name for p in result.ledger.primitives if p.kind.value == "source"]
    assert sources and all(name.startswith("force") for name in sources)


def test_the_bpe_without_controller_keeps_its_circuit_source():
    """The BPE's source is the op-amp's (the circuit's feedback), not a controller's."""
    study = build_study(compose_cfg("system=bpe", "controller=none"))
    assert "opamp_source" in [p.name for p in study.model.primitives]
