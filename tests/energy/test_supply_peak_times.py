"""Every supply row with a peak power says when it occurs, and the power there is that
peak (recomputed from the loop state at that time)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from hydra import compose, initialize_config_dir

from pipeline.cli.app import CONF_DIR
from pipeline.config.schemas import register_configs
from pipeline.energy.signals import QuadraticSignal
from pipeline.energy.supply import supply_columns
from pipeline.study.build import build_study
from pipeline.study.result import execute_study
from tests.conftest import smd_config


def compose_cfg(*overrides: str):
    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


# --------------------------------------------------------------------- supply peak times
def _power_at(result, *, primitive: str, time_s: float) -> list[float]:
    """A channel's power at ``time_s`` [W], recomputed from the loop state there
    (propagated exactly from the sample that starts the interval; at a sample instant
    of a loop with resets, the nearer of the value and the left limit)."""
    study, traj, led = result.study, result.trajectory, result.ledger
    c = led.index(primitive)
    powers = study.loop_energy.powers
    signal = QuadraticSignal(powers[c]) if c < len(powers) else led.primitives[c].peak_signal
    t = traj.time_s
    k = int(np.clip(np.searchsorted(t, time_s, side="right") - 1, 0, t.size - 2))
    z = scipy.linalg.expm(study.loop.generator * (time_s - t[k])) @ traj.z[k]
    values = [float(signal.values(z[None, :])[0])]
    if k > 0 and math.isclose(time_s, t[k], rel_tol=0.0, abs_tol=1e-12 * t[-1]):
        values.append(float(signal.values(traj.z_end[k - 1][None, :])[0]))
    return values


def _supply_runs():
    smd = smd_config(ic__x0=[-1.0, -0.5])
    smd["supply"] = {"enabled": True, "buffer": {"kind": "energy", "capacity_J": 2e-3}, "efficiency": 0.81,
                     "channels": None}
    yield "smd", smd
    for opamp in ("variable_source", "constant_source"):
        yield f"bpe_{opamp}", compose_cfg("experiment=supply_bpe", f"system/opamp={opamp}")


@pytest.mark.parametrize("name, cfg", list(_supply_runs()), ids=lambda v: v if isinstance(v, str) else "")
def test_every_supply_peak_has_its_time_and_the_power_there_is_the_peak(name, cfg):
    result = execute_study(build_study(cfg))
    assert result.supply, f"{name}: no supply rows"
    table = supply_columns(result.supply, run_id="r")
    for row, s in enumerate(result.supply):
        peak = s.peak_external_power_W
        if not peak > 0:  # the external supply never delivers: no time to give
            continue
        t = table["peak_external_time_s"].values[row]
        assert np.isfinite(t), f"{name}: {s.primitive} has a peak {peak} W but no time"
        assert result.trajectory.time_s[0] <= t <= result.trajectory.time_s[-1]
        at = _power_at(result, primitive=s.primitive, time_s=float(t))
        assert min(abs(v - peak) for v in at) <= 1e-9 * peak, (name, s.primitive, peak, at)
    if name.startswith("bpe"):
        assert {s.primitive for s in result.supply} >= {"opamp_rails"}
