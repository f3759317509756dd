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


INCH = 0.0254  # [m]


@dataclass
class BeamConfig:
    """Host beam (Table 3.1, BEAM1.M: aluminium, 12 x 1 x 1/16 in)."""

    length: float = 12 * INCH  # clamp to tip [m]
    width: float = 1 * INCH  # [m]
    thickness: float = INCH / 16  # [m]
    density: float = 0.1 * 12**3 * 16.02  # [kg/m^3]
    modulus: float = 1.4832e9 / 12**2 * 6895  # [Pa]
    poisson: float = 0.334  # [-]


@dataclass
class PatchConfig:
    """One piezoceramic patch or pair, ends measured from the clamp."""

    start: float = MISSING  # [m]
    end: float = MISSING  # [m]
    thickness: float = MISSING  # of one patch [m]
    width: float = 1 * INCH  # [m]
    faces: str = "pair"  # pair | top | bottom


@dataclass
class PiezoMaterialConfig:
    """Piezoceramic constants (Table 3.1: G-1195)."""

    density: float = 7.6e3  # [kg/m^3]
    poisson: float = 0.4  # [-]
    modulus_x: float = 5.292e10  # x and z [Pa]
    modulus_y: float = 4.8e10  # [Pa]
    d31: float = 180e-12  # [m/V]
    d32: float = 180e-12  # [m/V]
    d33: float = 360e-12  # [m/V]
    relative_permittivity: float = 1700.0  # [-]
    # Section 4.2: 2 to 3 V per 0.001 in of thickness; the lower value, as the thesis uses.
    voltage_limit_per_thickness: float = 2.0 / (0.001 * INCH)  # [V/m]


@dataclass
class CircuitConfig:
    """Charge amplifier and transformer (Table 4.1, BEAM2.M)."""

    k: float = 2.0e5  # op-amp open-loop gain [-]
    r_i: float = 2.0e6  # op-amp input resistance [ohm]
    r_o: float = 75.0  # op-amp output resistance [ohm]
    c_f: float = 1.0e-6  # feedback capacitance [F]
    r_f: float = 1.0e5  # feedback resistance [ohm]
    n_ratio: float = -5.0  # transformer turns ratio N [-]
    sensor: str = "pair2"  # patch feeding the op-amp input (node A)
    actuator: str = "pair1"  # patch driven through the transformer
    open_patches: list[str] = field(default_factory=list)  # others are shorted


@dataclass
class OpampConfig:
    """Op-amp power model and rating (sections 3.2.2 and 4.2)."""

    model: str = "variable_source"  # variable_source | constant_source (both are evaluated)
    vcc: Any = "auto"  # rail voltage [V] or "auto": BEAM4.M's peak output voltage
    iq: float = 1.0e-6  # quiescent supply current [A] (BEAM4.M; the text gives 1.7e-3)
    power_rating: float = 0.57  # 741 maximum power dissipation [W]


@dataclass
class BPEStagesConfig:
    """Stage outputs written beside the run."""

    root_locus: bool = True
    root_locus_n: list[float] = field(default_factory=lambda: [-260.0, 30.0])  # N range [-]
    root_locus_points: int = 291
    bode: bool = True
    bode_hz: list[float] = field(default_factory=lambda: [10.0, 1000.0])  # [Hz] (BEAM2O.M)
    bode_points: int = 700


@dataclass
class BPESystemConfig:
    """Beam-piezoelectrics-electronics (thesis section 3.2)."""

    name: str = "bpe"
    loop: str = "closed"  # closed (charge-amplifier loop) | open (electrodes shorted, BEAM2O.M)
    n_modes: int = 4
    stiffness_form: str = "thesis"  # thesis (BEAM1.M) | rayleigh_ritz (section 3.2.1)
    zeta: float = 0.01  # modal damping ratio [-]
    quadrature_points: Optional[int] = None  # Gauss-Legendre points per segment; null: default
    beam: BeamConfig = field(default_factory=BeamConfig)
    patches: dict[str, PatchConfig] = field(default_factory=dict)
    material: PiezoMaterialConfig = field(default_factory=PiezoMaterialConfig)
    circuit: CircuitConfig = field(default_factory=CircuitConfig)
    opamp: OpampConfig = field(default_factory=OpampConfig)
    stages: BPEStagesConfig = field(default_factory=BPEStagesConfig)


@dataclass
class BPEInitialConfig:
    """Initial state of the BPE: modal displacements/velocities or a first-mode tip."""

    name: str = MISSING
    tip_displacement: Optional[float] = None  # first mode, r1 = tip / psi_1(l) [m]
    modal_displacement: list[float] = field(default_factory=list)  # leading r_i [m]
    modal_velocity: list[float] = field(default_factory=list)  # leading r_i' [m/s]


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
class SMDInitialConfig:
    """Initial state of the SMD: ``[position_m, velocity_m_per_s]``."""

    name: str = MISSING
    x0: list[float] = field(default_factory=lambda: [0.1, 0.0])


@dataclass
class SimConfig:
    """Time grid: ``samples`` instants from 0 to ``horizon`` inclusive."""

    horizon: float = 4.0  # [s]
    samples: int = 501  # [-], >= 2; any count, odd or even
    ledger_stride: int = 1  # keep every k-th sample in the ledger/states tables (totals stay exact)


@dataclass
class StoreConfig:
    root: str = "outputs/store"  # relative paths are taken from the working directory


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
    """Register the schemas with Hydra's ConfigStore (idempotent)."""
    from hydra.core.config_store import ConfigStore

    cs = ConfigStore.instance()
    cs.store(name="config_schema", node=Config)
    cs.store(group="system", name="smd_schema", node=SMDSystemConfig)
    cs.store(group="system", name="bpe_schema", node=BPESystemConfig)
    cs.store(group="ic", name="bpe_ic_schema", node=BPEInitialConfig)
    cs.store(group="controller", name="controller_schema", node=ControllerConfig)
    cs.store(group="ic", name="smd_ic_schema", node=SMDInitialConfig)
    cs.store(group="sim", name="sim_schema", node=SimConfig)
    cs.store(group="store", name="store_schema", node=StoreConfig)
    cs.store(group="recording", name="recording_schema", node=RecordingConfig)
