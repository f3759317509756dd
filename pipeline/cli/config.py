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

from pipeline.io.schema import DEFAULT_STORE_ROOT



@dataclass
class ControllerConfig:
    """Full-state feedback design (see :mod:`pipeline.controllers`)."""

    design: str = MISSING  # auto | dlqr | place | lqr | energy_lqr | none
    q: Optional[list[float]] = None  # diagonal state weight; identity when null
    r: float = 1.0  # input weight [1/N^2]
    poles: Optional[list[float]] = None  # s-plane poles for place [1/s]
    discrete: bool = True  # energy_lqr: sampled (dlqr) or continuous (lqr)
    force_limit: Optional[float] = None  # saturation of the held force [N]


@dataclass
class SimConfig:
    """Time grid: ``samples`` instants from 0 to ``horizon`` inclusive."""

    horizon: float = 4.0  # [s]
    samples: int = 501  # [-], >= 2; any count, odd or even
    ledger_stride: int = 1  # keep every k-th sample in the ledger/states tables (totals stay exact)


@dataclass
class StoreConfig:
    root: str = DEFAULT_STORE_ROOT  # relative paths are taken from the working directory


@dataclass
class RecordingConfig:
    enabled: bool = True
    spawn: bool = False  # open a rerun viewer (never unless asked)
    application_id: str = "energyflow"


@dataclass
class BatchConfig:
    """An in-process sweep over one parameter: every point in one process, one file per
    table for the whole batch (Hydra multirun stays the way to fan out across machines)."""

    parameter: Optional[str] = None  # dotted config key, e.g. system.zeta
    values: Optional[list[float]] = None  # explicit points
    linspace: Optional[list[float]] = None  # [start, stop, count], ends included
    progress: bool = True  # progress bar on stderr (off when not a terminal)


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
    batch: BatchConfig = field(default_factory=BatchConfig)


def register_configs() -> None:
    """Register the schemas with Hydra's ConfigStore (idempotent): the study's own, and
    every registered system's ``<name>_schema`` and ``<name>_ic_schema``."""
    from hydra.core.config_store import ConfigStore

    from pipeline.systems import registry

    cs = ConfigStore.instance()
    cs.store(name="config_schema", node=Config)
    for name, system in registry().items():
        cs.store(group="system", name=f"{name}_schema", node=system.config_schema)
        cs.store(group="ic", name=f"{name}_ic_schema", node=system.ic_schema)
    cs.store(group="controller", name="controller_schema", node=ControllerConfig)
    cs.store(group="sim", name="sim_schema", node=SimConfig)
    cs.store(group="store", name="store_schema", node=StoreConfig)
    cs.store(group="recording", name="recording_schema", node=RecordingConfig)
