"""The runs row's ``ic`` names what set the initial state (an explicit ``ic.x0`` is not a
chain mode), and a chain given both an ``ic.x0`` and a mode says which to null."""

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


# --------------------------------------------------------------------- the recorded ic
CHAIN_X0 = [0.1, 0.0, -0.05, 0.0, 0.0, 0.2]


@pytest.mark.parametrize("overrides, expected", [
    (["system=chain"], "chain_mode"),
    (["system=chain", "ic=chain_mass"], "chain_mass"),
    (["system=chain", "ic.mode=null", f"ic.x0={CHAIN_X0}"], "x0"),
    (["system=chain", "ic=chain_mass", "ic.mass=null", f"ic.x0={CHAIN_X0}"], "x0"),
    (["system=chain", "ic=chain_mass", "ic.mass=null", "ic.mode=2", "ic.amplitude=0.1"], "mode"),
    # A user's own name is theirs: kept whatever the choice.
    (["system=chain", "ic.name=my_state", "ic.mode=null", f"ic.x0={CHAIN_X0}"], "my_state"),
    (["system=bpe"], "bpe_section4_2"),
    (["system=bpe", "ic=bpe_beam2"], "bpe_beam2"),
    (["system=bpe", "ic.tip_displacement=null", "ic.modal_displacement=[0.0,0.001]"], "modal_displacement"),
    (["system=bpe", "ic=bpe_beam2", "ic.modal_displacement=[]", "ic.tip_displacement=0.01"], "tip_displacement"),
])
def test_the_recorded_ic_names_what_set_the_state(overrides, expected):
    study = build_study(compose_cfg(*overrides))
    assert study.ic_name == expected


def test_a_chain_run_given_x0_records_ic_x0_and_that_state():
    cfg = compose_cfg("system=chain", "ic.mode=null", f"ic.x0={CHAIN_X0}", "sim.samples=51", "sim.horizon=1.0")
    result = execute_study(build_study(cfg))
    row = result.runs_row(run_id="r", meta={})
    assert row["ic"] == "x0"
    assert row["x0"] == CHAIN_X0


def test_a_chain_given_x0_beside_its_mode_says_which_to_null():
    from pipeline.dynamics.simulate import SimulationError

    with pytest.raises(SimulationError) as err:
        build_study(compose_cfg("system=chain", f"ic.x0={CHAIN_X0}"))
    message = str(err.value)
    assert "\n" not in message and "ic.mode=null" in message
