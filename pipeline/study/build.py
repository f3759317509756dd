"""One study: a model, a controller and an initial condition, simulated and accounted.

:func:`build_study` turns a resolved configuration into plain objects and validates
all of it (it raises on bad input before any work); :func:`execute_study` simulates
and computes the ledger; :class:`StudyResult` knows how to become the store's tables.
Nothing here touches the file system.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from pipeline.control.designs import ControllerError, FeedbackLaw, design_controller
from pipeline.core.primitives import ModelError, PlantModel, check_conservation
from pipeline.dynamics.loop import Loop, build_loop
from pipeline.dynamics.simulate import SimulationError
from pipeline.energy.integrator import IntegratorError


InputError = (ModelError, ControllerError, SimulationError)


@dataclass(frozen=True)
class Study:
    """Everything needed to simulate one run (no results yet)."""

    system: str
    model: PlantModel
    law: FeedbackLaw
    loop: Loop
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


def _float_list(values: Any, *, label: str) -> np.ndarray:
    try:
        arr = np.asarray(list(values), dtype=float)
    except (TypeError, ValueError):
        raise SimulationError(f"{label} must be a list of numbers, got {values!r}") from None
    if not np.all(np.isfinite(arr)):
        raise SimulationError(f"{label} must be finite, got {values!r}")
    return arr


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


@dataclass(frozen=True)
class SystemParts:
    """A system's contribution to a study: its model, initial state and extras."""

    model: PlantModel
    x0: np.ndarray
    ic_name: str
    default_design: str
    context: Any = None
    postprocess: Callable[..., Any] | None = None


def _smd_parts(cfg: Mapping) -> SystemParts:
    from pipeline.systems.smd import build_smd

    sys_cfg = cfg["system"]
    model = build_smd(
        mass=sys_cfg["mass"],
        stiffness=sys_cfg["stiffness"],
        zeta=sys_cfg.get("zeta"),
        damping=sys_cfg.get("damping"),
    )
    ic = cfg["ic"]
    if "x0" not in ic:
        raise SimulationError(f"ic {ic.get('name')!r} is not an SMD initial condition (use ic=smd_...)")
    x0 = _float_list(ic["x0"], label="ic.x0")
    if x0.shape != (model.n_states,):
        raise SimulationError(
            f"ic.x0 must hold {model.n_states} values [position_m, velocity_m_per_s], got {x0.size}"
        )
    return SystemParts(model=model, x0=x0, ic_name=str(ic.get("name")), default_design="dlqr")


def _bpe_parts(cfg: Mapping) -> SystemParts:
    from pipeline.systems.bpe.study import build_bpe_parts, postprocess_bpe

    parts = build_bpe_parts(cfg)
    return SystemParts(model=parts.model, x0=parts.x0, ic_name=parts.ic_name, default_design="none",
                       context=parts, postprocess=postprocess_bpe)


#: Builders of each system's part of a study, by system name.
SYSTEM_BUILDERS: dict[str, Callable[[Mapping], SystemParts]] = {
    "smd": _smd_parts,
    "bpe": _bpe_parts,
}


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
    if system not in SYSTEM_BUILDERS:
        raise ModelError(f"unknown system {system!r} (known: {', '.join(sorted(SYSTEM_BUILDERS))})")
    parts = SYSTEM_BUILDERS[system](plain)
    model, x0, ic_name = parts.model, parts.x0, parts.ic_name
    report = check_conservation(model)
    if not report.ok:
        raise ModelError(
            f"model {model.name!r} violates its conservation identity "
            f"(balance error {report.balance_error:.2e}, storage {report.storage_errors})"
        )
    period = horizon / (samples - 1)
    ctl = plain["controller"]
    design = parts.default_design if ctl["design"] == "auto" else ctl["design"]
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
    try:
        # Fails here, before any work, rather than after the simulation.
        loop.integrator
    except IntegratorError as exc:
        raise SimulationError(f"sim: {exc}") from None
    return Study(system=system, model=model, law=law, loop=loop, x0=x0, horizon=horizon,
                 samples=samples, ic_name=ic_name, config=plain, parts=parts)
