"""Typed configuration of the BPE system (``conf/system/bpe.yaml`` and its groups).

The thesis' data (Table 3.1, Table 4.1, BEAM1.M, BEAM2.M) are written once, in the YAML
files under ``conf/system/``; these schemas only type them, so a physical value has no
default here (``MISSING``: the YAML must give it). Settings that are not physical data
(stage outputs, quadrature) keep their defaults. Units are SI and stated per field.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

from omegaconf import MISSING


@dataclass
class BeamConfig:
    """Host beam (``conf/system/beam/aluminium.yaml``: Table 3.1, BEAM1.M)."""

    length: float = MISSING  # clamp to tip [m]
    width: float = MISSING  # [m]
    thickness: float = MISSING  # [m]
    density: float = MISSING  # [kg/m^3]
    modulus: float = MISSING  # [Pa]
    poisson: float = MISSING  # [-]
    # Which modulus the beam bends with: thesis (BEAM1.M) | euler_bernoulli (E) |
    # plane_strain (E / (1 - nu^2)); pipeline.systems.bpe.beam.BendingModulus.
    bending_modulus: str = "thesis"


@dataclass
class PatchConfig:
    """One piezoceramic patch or pair, ends measured from the clamp."""

    start: float = MISSING  # [m]
    end: float = MISSING  # [m]
    thickness: float = MISSING  # of one patch [m]
    width: float = MISSING  # [m]
    faces: str = "pair"  # pair | top | bottom


@dataclass
class PiezoMaterialConfig:
    """Piezoceramic constants (``conf/system/material/g1195.yaml``: Table 3.1)."""

    density: float = MISSING  # [kg/m^3]
    poisson: float = MISSING  # [-]
    modulus_x: float = MISSING  # x and z [Pa]
    modulus_y: float = MISSING  # [Pa]
    d31: float = MISSING  # [m/V]
    d32: float = MISSING  # [m/V]
    d33: float = MISSING  # [m/V]
    relative_permittivity: float = MISSING  # [-]
    voltage_limit_per_thickness: float = MISSING  # section 4.2: 2 V per 0.001 in [V/m]


@dataclass
class CircuitConfig:
    """Charge amplifier and transformer (``conf/system/circuit/charge_amp.yaml``: Table 4.1)."""

    k: float = MISSING  # op-amp open-loop gain [-]
    r_i: float = MISSING  # op-amp input resistance [ohm]
    r_o: float = MISSING  # op-amp output resistance [ohm]
    c_f: float = MISSING  # feedback capacitance [F]
    r_f: float = MISSING  # feedback resistance [ohm]
    n_ratio: float = MISSING  # transformer turns ratio N [-]
    sensor: str = MISSING  # patch feeding the op-amp input (node A)
    actuator: str = MISSING  # patch driven through the transformer
    open_patches: list[str] = field(default_factory=list)  # others are shorted


@dataclass
class OpampConfig:
    """Op-amp power model and rating (``conf/system/opamp/*.yaml``: sections 3.2.2, 4.2)."""

    model: str = MISSING  # variable_source | constant_source (both are evaluated)
    vcc: Any = "auto"  # rail voltage [V] or "auto": BEAM4.M's peak output voltage
    iq: float = MISSING  # quiescent supply current [A]
    power_rating: float = MISSING  # maximum power dissipation [W]


@dataclass
class BPEStagesConfig:
    """Stage outputs written beside the run."""

    # The closed-loop poles over root_locus_points turns ratios: 292 eigenvalue problems
    # of the loop's size, a third of a 128-mode run. Off unless a study draws it
    # (Figs. 4.7/4.8 read a run with system.stages.root_locus=true; n_sweep turns it on).
    root_locus: bool = False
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
    n_modes: int = MISSING
    stiffness_form: str = "thesis"  # thesis (BEAM1.M) | rayleigh_ritz (section 3.2.1)
    zeta: float = MISSING  # modal damping ratio [-]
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
