"""Typed configuration schemas, registered with Hydra's ConfigStore.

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

from pipeline.io.schema import DEFAULT_STORE_ROOT



@dataclass
class SimConfig:
    """Time grid: ``samples`` instants from 0 to ``horizon`` inclusive."""

    horizon: float = 4.0  # [s]
    samples: int = 501  # [-], >= 2; any count, odd or even
    ledger_stride: int = 1  # keep every k-th sample in the ledger/states tables (totals stay exact)


@dataclass
class StoreConfig:
    """Where runs are written: a folder or an object-storage URI (``s3://bucket/prefix``)."""

    root: str = DEFAULT_STORE_ROOT  # relative paths are taken from the working directory
    # delta-rs storage options (AWS_ENDPOINT_URL, AWS_ACCESS_KEY_ID, ...); the environment
    # gives what is not here. Never recorded in a run's config (they can be credentials).
    storage_options: dict[str, str] = field(default_factory=dict)
    # Compact every table when a multirun ends (a failure is a warning, never the sweep's).
    compact_after_multirun: bool = True


@dataclass
class RecordingConfig:
    """Rerun recordings: one per single run, one per sweep (multirun or batch) with a
    subtree per point (pipeline/io/recording.py)."""

    enabled: bool = True
    spawn: bool = False  # start a rerun viewer and stream to it live (never unless asked)
    # A rerun gRPC URL to stream to live as well, e.g. rerun+http://127.0.0.1:9876/proxy
    connect: Optional[str] = None
    sweep_samples: int = 128  # instants per series and point in a sweep's recording (size: README)
    application_id: str = "energyflow"


@dataclass
class BatchConfig:
    """An in-process sweep over one parameter: every point in one process, one file per
    table for the whole batch (Hydra multirun stays the way to fan out across machines)."""

    parameter: Optional[str] = None  # dotted config key, e.g. system.zeta
    # Explicit points, each converted to the swept key's own type (integers stay integers).
    values: Optional[list[Any]] = None
    linspace: Optional[list[float]] = None  # [start, stop, count], ends included
    progress: bool = True  # progress on stderr: a bar on a terminal, else a line every few seconds


@dataclass
class BufferConfig:
    """The storage element beside each source (pipeline/energy/supply.py)."""

    kind: str = "energy"  # capacitor | energy (pipeline.energy.supply.BufferKind)
    capacitance_F: Optional[float] = None  # capacitor: capacitance [F]
    voltage_V: Optional[float] = None  # capacitor: nominal voltage [V]; usable 1/2 C V^2
    capacity_J: Optional[float] = None  # energy buffer: usable capacity [J]; null: unbounded


@dataclass
class SupplyConfig:
    """Supply analysis of a run's sources: external energy with and without a buffer,
    the smallest buffer, the peak external power (README "Supply analysis"). Off by
    default: a run without it writes exactly what it wrote before."""

    enabled: bool = False
    buffer: BufferConfig = field(default_factory=BufferConfig)
    efficiency: float = 1.0  # round trip, in (0, 1]; sqrt(efficiency) each way
    # Ledger channels to analyse; null: every source primitive and the system's supply
    # channels (the BPE's opamp_rails).
    channels: Optional[list[str]] = None


@dataclass
class DesignParameter:
    """One config key a design study searches (pipeline/study/design.py)."""

    key: str = MISSING  # dotted config key, a list item as key[i]: controller.r, controller.q[1]
    lower: float = MISSING  # [the key's unit]
    upper: float = MISSING
    log: bool = False  # search log10 of the value (weights, resistances)


@dataclass
class DesignConfig:
    """An energy-aware design study or trade-off front (README "Energy-aware design");
    off while ``objective`` is null."""

    # external_energy | buffered_external_energy | peak_source_power |
    # worst_absorbed_share | settling_time (pipeline.study.design.DesignObjective)
    objective: Optional[str] = None
    second_objective: Optional[str] = None  # set: a Pareto front of objective against it
    parameters: list[DesignParameter] = field(default_factory=list)
    method: str = "bounded"  # bounded | differential_evolution | minimize | grid
    grid_points: int = 41  # per parameter: the grid method and fronts
    max_evaluations: int = 200  # the optimisers' budget of candidate runs
    xatol: float = 1e-4  # bounded / minimize: tolerance in the search coordinate
    seed: int = 0  # differential_evolution
    # Upper bounds on runs-table columns, e.g. {settling_time_1pct_s: 2.0, peak_input: 0.5}
    constraints: dict[str, float] = field(default_factory=dict)
    rating: bool = False  # a candidate whose op-amp exceeds its rating is infeasible
    reference: Optional[list[float]] = None  # a reference design's values (the thesis'), evaluated and marked


@dataclass
class FrequencyGridConfig:
    """A harmonic disturbance's frequency grid: ``count`` frequencies from ``start_Hz`` to
    ``stop_Hz``, both included."""

    start_Hz: Optional[float] = None  # [Hz], > 0
    stop_Hz: Optional[float] = None  # [Hz], >= start_Hz
    count: Optional[int] = None  # [-], >= 2 for a range
    spacing: str = "log"  # log | linear (pipeline.energy.disturbance.FrequencySpacing)


@dataclass
class DisturbanceConfig:
    """What drives the structure besides its initial condition
    (:mod:`pipeline.energy.disturbance`; README "Disturbances: mean power").

    ``kind``: ``none`` (the initial-condition study alone), ``white_noise`` or
    ``harmonic`` (:class:`pipeline.energy.disturbance.DisturbanceKind`). ``inputs`` names
    the forces, as the system offers them: ``mass`` (SMD), ``mass_<i>`` (chain, 1-based),
    ``tip`` and ``point`` (BPE; ``point`` at ``position_m`` from the clamp).
    """

    kind: str = "none"  # none | white_noise | harmonic
    inputs: list[str] = field(default_factory=list)
    position_m: Optional[float] = None  # BPE ``point`` force: distance from the clamp [m]
    # white_noise: two-sided spectral density over angular frequency [N^2 s/rad] of each
    # input (independent inputs), autocorrelation 2 pi S0 delta(tau) ...
    s0_N2_s_per_rad: Optional[float] = None
    # ... or the whole density matrix, one row and column per input [N^2 s/rad]
    density_N2_s_per_rad: Optional[list[Any]] = None  # rows of numbers (checked by the study)
    amplitude_N: Optional[float] = None  # harmonic: every input's amplitude, in phase [N]
    frequency_Hz: Optional[float] = None  # harmonic: one frequency [Hz] ...
    grid: FrequencyGridConfig = field(default_factory=FrequencyGridConfig)  # ... or a grid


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
