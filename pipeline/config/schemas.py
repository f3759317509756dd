"""The typed configuration, composed from the schemas that live beside what they
configure, and registered with Hydra's ConfigStore.

Each block's schema is where its meaning is: ``sim`` in :mod:`pipeline.study.spec`,
``supply`` in :mod:`pipeline.energy.supply`, ``disturbance`` in
:mod:`pipeline.energy.disturbance`, ``design`` in :mod:`pipeline.study.design`,
``store`` in :mod:`pipeline.io.schema`, ``recording`` in :mod:`pipeline.io.recording`, a
system's in its plug-in, a controller design's beside its design; the batch's (a CLI
feature) is here.

The YAML files under ``conf/`` mirror these dataclasses: every option of a group starts
from its schema (``defaults: [<group>_schema, _self_]``), so a misspelt key, a wrong
type or an unknown option is refused before any work is done. Units are SI and stated
per field.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field
from typing import Any, Optional

from omegaconf import MISSING

from pipeline.energy.disturbance import DisturbanceConfig
from pipeline.energy.supply import SupplyConfig
from pipeline.io.recording import RecordingConfig
from pipeline.io.schema import StoreConfig
from pipeline.study.design import DesignConfig
from pipeline.study.spec import SimConfig



@dataclass
class BatchConfig:
    """An in-process sweep over one parameter: every point in one process, one file per
    table for the whole batch (Hydra multirun stays the way to fan out across machines)."""

    parameter: Optional[str] = None  # dotted config key, e.g. system.zeta
    # Explicit points, each converted to the swept key's own type (integers stay integers).
    values: Optional[list[Any]] = None
    linspace: Optional[list[float]] = None  # [start, stop, count], ends included
    progress: bool = True  # progress on stderr: a bar on a terminal, else a line every few seconds
    # A sweep too large for one process, as parts of one batch (pipeline.cli.chunks): the
    # points split into `chunks` contiguous parts, this job computing part `chunk` (0 to
    # chunks - 1) of its sweep, only those of its points the sweep does not hold yet.
    chunks: int = 1  # [-], >= 1
    chunk: Optional[int] = None  # [-], 0 to chunks - 1; None: the whole batch, as before


@dataclass
class Config:
    system: Any = MISSING
    # Typed by the group's controller_schema (pipeline.control.designs.settings_schema).
    controller: Any = MISSING
    ic: Any = MISSING
    sim: SimConfig = field(default_factory=SimConfig)
    store: StoreConfig = field(default_factory=StoreConfig)
    recording: RecordingConfig = field(default_factory=RecordingConfig)
    experiment: Optional[str] = None  # set by conf/experiment/*.yaml
    sweep_id: Optional[str] = None  # set by the app for every job of one multirun
    batch: BatchConfig = field(default_factory=BatchConfig)
    supply: SupplyConfig = field(default_factory=SupplyConfig)
    design: DesignConfig = field(default_factory=DesignConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)


def register_configs() -> None:
    """Register the schemas with Hydra's ConfigStore (idempotent): the study's own,
    every registered system's ``<name>_schema`` and ``<name>_ic_schema``, and the
    ``controller_schema`` of the registered designs."""
    from hydra.core.config_store import ConfigStore

    from pipeline.control.designs import settings_schema
    from pipeline.systems import registry

    cs = ConfigStore.instance()
    cs.store(name="config_schema", node=Config)
    for name, system in registry().items():
        cs.store(group="system", name=f"{name}_schema", node=system.config_schema)
        cs.store(group="ic", name=f"{name}_ic_schema", node=system.ic_schema)
    cs.store(group="controller", name="controller_schema", node=settings_schema())
    cs.store(group="sim", name="sim_schema", node=SimConfig)
    cs.store(group="store", name="store_schema", node=StoreConfig)
    cs.store(group="recording", name="recording_schema", node=RecordingConfig)
    cs.store(group="disturbance", name="disturbance_schema", node=DisturbanceConfig)


def unknown_keys(cfg: Any) -> list[str]:
    """Keys of a composed configuration that its typed schemas do not declare, each as
    OmegaConf words it (``Key 'zetaa' not in 'SMDSystemConfig' (key system.zetaa)``).

    Hydra's ``+key=value`` adds a key even to a typed node (the misspelt
    ``+system.zetaa=1`` would be silently ignored); every node typed by a dataclass may
    hold only that dataclass' fields. Nodes typed as dicts (``system.patches``) take any
    name, and their entries are checked against their own schema.
    """
    from omegaconf import DictConfig, ListConfig, OmegaConf

    found: list[str] = []

    def walk(node: Any, prefix: str) -> None:
        if isinstance(node, ListConfig):
            for i, item in enumerate(node):
                if isinstance(item, (DictConfig, ListConfig)):
                    walk(item, f"{prefix.rstrip('.')}[{i}].")
            return
        kind = OmegaConf.get_type(node)
        declared = {f.name for f in dataclasses.fields(kind)} if dataclasses.is_dataclass(kind) else None
        for key in node.keys():
            if declared is not None and key not in declared:
                found.append(f"Key {key!r} not in {kind.__name__!r} (key {prefix}{key})")
            if OmegaConf.is_missing(node, key) or OmegaConf.is_interpolation(node, key):
                continue
            child = node[key]
            if isinstance(child, (DictConfig, ListConfig)):
                walk(child, f"{prefix}{key}.")

    walk(cfg, "")
    return found


def declared_type(cfg: Any, key: str) -> type | None:
    """``int`` or ``float``: what the typed schema declares for the dotted ``key`` of a
    composed configuration; None when it declares neither (Any, a text, no schema)."""
    from omegaconf import DictConfig, OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    parent_key, _, leaf = key.rpartition(".")
    try:
        parent = OmegaConf.select(cfg, parent_key) if parent_key else cfg
    except OmegaConfBaseException:  # an unresolvable path: the batch's own check names the key
        return None
    if not isinstance(parent, DictConfig):
        return None
    kind = OmegaConf.get_type(parent)
    if not dataclasses.is_dataclass(kind):
        return None
    hint = typing.get_type_hints(kind).get(leaf)
    options = [a for a in typing.get_args(hint) if a is not type(None)] if typing.get_origin(hint) is typing.Union else [hint]
    return options[0] if len(options) == 1 and options[0] in (int, float) else None
