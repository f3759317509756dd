"""One study: a model, a controller and an initial condition, simulated and accounted.

:func:`build_study` turns a resolved configuration into plain objects and validates
all of it (it raises on bad input before any work); :func:`execute_study` simulates
and computes the ledger; :class:`StudyResult` knows how to become the store's tables.
Nothing here touches the file system.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from pipeline.control.designs import ControllerError, FeedbackLaw, design_controller
from pipeline.core.primitives import ModelError, PlantModel, check_conservation
from pipeline.dynamics.loop import Loop, build_loop
from pipeline.dynamics.simulate import SimulationError
from pipeline.energy.integrator import IntegratorError
from pipeline.energy.loop_energy import LoopEnergy
from pipeline.systems import get_system
from pipeline.systems.base import SystemParts


InputError = (ModelError, ControllerError, SimulationError)


@dataclass(frozen=True)
class Study:
    """Everything needed to simulate one run (no results yet)."""

    system: str
    model: PlantModel
    law: FeedbackLaw
    loop: Loop
    #: What the energy layer derives from ``loop`` (shared by every run of it).
    loop_energy: LoopEnergy
    x0: np.ndarray
    horizon: float
    samples: int
    ic_name: str
    config: dict = field(default_factory=dict)
    parts: SystemParts | None = None


def _to_plain(cfg: Any) -> dict:
    try:
        from omegaconf import DictConfig, OmegaConf

        if isinstance(cfg, DictConfig):
            return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]
    except ImportError:  # pragma: no cover - omegaconf is a dependency
        pass
    # A plain mapping is used read-only below; no copy needed.
    return dict(cfg)


def _check_sim(sim: Mapping) -> tuple[float, int]:
    horizon, samples = sim["horizon"], sim["samples"]
    if not (isinstance(horizon, (int, float)) and math.isfinite(horizon) and horizon > 0):
        raise SimulationError(f"sim.horizon must be a positive time [s], got {horizon}")
    if not isinstance(samples, int) or samples < 2:
        raise SimulationError(f"sim.samples must be an integer >= 2 (t = 0 and the horizon), got {samples}")
    stride = sim.get("ledger_stride", 1)
    if not isinstance(stride, int) or stride < 1:
        raise SimulationError(f"sim.ledger_stride must be an integer >= 1, got {stride}")
    return float(horizon), int(samples)


def build_study(cfg: Any) -> Study:
    """Validate a configuration and build its model, controller and loop.

    Parameters
    ----------
    cfg : DictConfig or mapping
        A resolved configuration shaped like :class:`pipeline.config.Config`.

    Raises
    ------
    ModelError, ControllerError, SimulationError
        With one line that names what is wrong.
    """
    plain = _to_plain(cfg)
    horizon, samples = _check_sim(plain["sim"])
    system = plain["system"]["name"]
    try:
        plugin = get_system(system)
    except KeyError as exc:
        raise ModelError(exc.args[0]) from None
    parts = plugin.build(plain)
    model, x0, ic_name = parts.model, parts.x0, parts.ic_name
    report = check_conservation(model)
    if not report.ok:
        raise ModelError(
            f"model {model.name!r} violates its conservation identity "
            f"(balance error {report.balance_error:.2e}, storage {report.storage_errors})"
        )
    period = horizon / (samples - 1)
    ctl = plain["controller"]
    design = plugin.default_design if ctl["design"] == "auto" else ctl["design"]
    law = design_controller(
        design=design,
        model=model,
        period=period,
        q=ctl.get("q"),
        r=ctl.get("r", 1.0),
        poles=ctl.get("poles"),
        discrete=ctl.get("discrete", True),
        force_limit=ctl.get("force_limit"),
    )
    loop = build_loop(model=model, law=law, period=period)
    loop_energy = LoopEnergy(loop)
    try:
        # Fails here, before any work, rather than after the simulation.
        loop_energy.integrator
    except IntegratorError as exc:
        raise SimulationError(f"sim: {exc}") from None
    return Study(system=system, model=model, law=law, loop=loop, loop_energy=loop_energy, x0=x0, horizon=horizon,
                 samples=samples, ic_name=ic_name, config=plain, parts=parts)
