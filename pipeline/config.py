"""Typed configuration schemas, registered with Hydra's ConfigStore.

The YAML files under ``conf/`` mirror these dataclasses: every option of a group starts
from its schema (``defaults: [<group>_schema, _self_]``), so a misspelt key, a wrong
type or an unknown option is refused before any work is done. Units are SI and stated
per field.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

from omegaconf import MISSING


@dataclass
class SMDSystemConfig:
    """Spring-mass-damper (thesis section 3.1). Give ``zeta`` or ``damping``."""

    name: str = "smd"
    mass: float = 1.0  # [kg]
    stiffness: float = 1.0  # [N/m]
    zeta: Optional[float] = 0.15  # damping ratio [-]
    damping: Optional[float] = None  # damping coefficient [N s/m]


@dataclass
class ControllerConfig:
    """Full-state feedback design (see :mod:`pipeline.controllers`)."""

    design: str = MISSING  # dlqr | place | lqr | energy_lqr | none
    q: Optional[list[float]] = None  # diagonal state weight; identity when null
    r: float = 1.0  # input weight [1/N^2]
    poles: Optional[list[float]] = None  # s-plane poles for place [1/s]
    discrete: bool = True  # energy_lqr: sampled (dlqr) or continuous (lqr)
    force_limit: Optional[float] = None  # saturation of the held force [N]


@dataclass
class SMDInitialConfig:
    """Initial state of the SMD: ``[position_m, velocity_m_per_s]``."""

    name: str = MISSING
    x0: list[float] = field(default_factory=lambda: [0.1, 0.0])


@dataclass
class SimConfig:
    """Time grid: ``samples`` instants from 0 to ``horizon`` inclusive."""

    horizon: float = 4.0  # [s]
    samples: int = 501  # [-], >= 2; any count, odd or even


@dataclass
class StoreConfig:
    root: str = "outputs/store"  # relative paths are taken from the working directory


@dataclass
class RecordingConfig:
    enabled: bool = True
    spawn: bool = False  # open a rerun viewer (never unless asked)
    application_id: str = "energyflow"


@dataclass
class Config:
    system: Any = MISSING
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    ic: Any = MISSING
    sim: SimConfig = field(default_factory=SimConfig)
    store: StoreConfig = field(default_factory=StoreConfig)
    recording: RecordingConfig = field(default_factory=RecordingConfig)
    experiment: Optional[str] = None  # set by conf/experiment/*.yaml
    sweep_id: Optional[str] = None  # set by the app for every job of one multirun


def register_configs() -> None:
    """Register the schemas with Hydra's ConfigStore (idempotent)."""
    from hydra.core.config_store import ConfigStore

    cs = ConfigStore.instance()
    cs.store(name="config_schema", node=Config)
    cs.store(group="system", name="smd_schema", node=SMDSystemConfig)
    cs.store(group="controller", name="controller_schema", node=ControllerConfig)
    cs.store(group="ic", name="smd_ic_schema", node=SMDInitialConfig)
    cs.store(group="sim", name="sim_schema", node=SimConfig)
    cs.store(group="store", name="store_schema", node=StoreConfig)
    cs.store(group="recording", name="recording_schema", node=RecordingConfig)
