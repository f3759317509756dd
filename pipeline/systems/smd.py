"""Spring-mass-damper (SMD) plant: thesis section 3.1, Appendix A, ENERGY1A.M.

``m x'' + c x' + k x = F`` with states ``[x, x']`` and the control force ``F`` as the
only input. Its primitives are the mass (inertia), the spring (capacitor), the damper
(resistor) and the force (effort source); see "Conventions" in docs/concepts.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np
from omegaconf import MISSING

from pipeline.core.primitives import Kind, ModelError, PlantModel, Primitive
from pipeline.dynamics.simulate import SimulationError
from pipeline.energy.disturbance import DisturbanceConfig, DisturbanceInputs
from pipeline.systems.base import FieldType, PrimitiveDisplay, RunField, SystemParts, float_list

STATE_NAMES = ("position_m", "velocity_m_per_s")
INPUT_NAMES = ("force_N",)


@dataclass
class SMDSystemConfig:
    """Spring-mass-damper (thesis section 3.1). Give ``zeta`` or ``damping``; the values
    are in ``conf/system/smd.yaml``."""

    name: str = "smd"
    mass: float = MISSING  # [kg]
    stiffness: float = MISSING  # [N/m]
    zeta: Optional[float] = None  # damping ratio [-]
    damping: Optional[float] = None  # damping coefficient [N s/m]


@dataclass
class SMDInitialConfig:
    """Initial state of the SMD: ``[position_m, velocity_m_per_s]``."""

    name: str = MISSING
    x0: list[float] = field(default_factory=lambda: [0.1, 0.0])


def damping_coefficient(*, mass: float, stiffness: float, zeta: float) -> float:
    """Viscous damping coefficient from the damping ratio, as ENERGY1A.M forms it.

    Parameters
    ----------
    mass : float
        Mass [kg].
    stiffness : float
        Spring stiffness [N/m].
    zeta : float
        Damping ratio [-].

    Returns
    -------
    float
        ``c = 2 zeta sqrt(k/m) m`` [N s/m].
    """
    return 2.0 * zeta * math.sqrt(stiffness / mass) * mass


def build_smd(
    *,
    mass: float,
    stiffness: float,
    zeta: float | None = None,
    damping: float | None = None,
) -> PlantModel:
    """Build the SMD plant and its four primitives.

    Parameters
    ----------
    mass : float
        Mass ``m`` [kg], > 0.
    stiffness : float
        Spring stiffness ``k`` [N/m], >= 0.
    zeta : float, optional
        Damping ratio [-], >= 0 (needs ``k > 0``). Give either this or ``damping``.
    damping : float, optional
        Damping coefficient ``c`` [N s/m], >= 0.

    Returns
    -------
    PlantModel
        States ``[position_m, velocity_m_per_s]``, input ``force_N``; primitives
        ``mass`` (storage), ``spring`` (storage), ``damper`` (dissipator) and
        ``force`` (source, positive when it delivers power to the mass).

    Raises
    ------
    ModelError
        For a non-positive mass, negative stiffness or damping, or both/neither of
        ``zeta`` and ``damping``.
    """
    for label, value in (("mass", mass), ("stiffness", stiffness)):
        if not math.isfinite(value):
            raise ModelError(f"system.{label} must be finite, got {value}")
    if mass <= 0:
        raise ModelError(f"system.mass must be positive [kg], got {mass}")
    if stiffness < 0:
        raise ModelError(f"system.stiffness must be non-negative [N/m], got {stiffness}")
    if (zeta is None) == (damping is None):
        raise ModelError("system: give exactly one of zeta (damping ratio) and damping [N s/m]")
    if zeta is not None:
        if not math.isfinite(zeta) or zeta < 0:
            raise ModelError(f"system.zeta must be a non-negative damping ratio, got {zeta}")
        if zeta > 0 and stiffness == 0:
            raise ModelError("system.zeta needs a positive stiffness; give damping [N s/m] instead")
        damping = damping_coefficient(mass=mass, stiffness=stiffness, zeta=zeta)
    assert damping is not None
    if not math.isfinite(damping) or damping < 0:
        raise ModelError(f"system.damping must be non-negative [N s/m], got {damping}")

    a = np.array([[0.0, 1.0], [-stiffness / mass, -damping / mass]])
    b = np.array([[0.0], [1.0 / mass]])
    generator = np.zeros((3, 3))
    generator[:2, :2] = a
    generator[:2, 2:] = b

    # Rows over s = [x, v, F].
    position = np.array([1.0, 0.0, 0.0])
    velocity = np.array([0.0, 1.0, 0.0])
    force = np.array([0.0, 0.0, 1.0])
    primitives = (
        Primitive.storage_element(
            name="mass",
            domain="mechanical",
            energy=mass * np.outer(velocity, velocity),
            generator=generator,
            description="inertia: kinetic energy 1/2 m v^2",
        ),
        Primitive.storage_element(
            name="spring",
            domain="mechanical",
            energy=stiffness * np.outer(position, position),
            generator=generator,
            description="capacitor: potential energy 1/2 k x^2",
        ),
        Primitive.from_port(
            name="damper",
            kind=Kind.DISSIPATOR,
            domain="mechanical",
            effort=damping * velocity,
            flow=velocity,
            description="resistor: dissipates c v^2",
        ),
        Primitive.from_port(
            name="force",
            kind=Kind.SOURCE,
            domain="mechanical",
            effort=force,
            flow=velocity,
            description="effort source: the control force, F v out of the source",
        ),
    )
    # Undefined for a spring-less plant; None (not NaN) so that no NaN reaches a table.
    zeta_value = zeta if zeta is not None else (
        damping / (2.0 * math.sqrt(stiffness * mass)) if stiffness > 0 else None
    )
    return PlantModel(
        name="smd",
        a=a,
        b=b,
        state_names=STATE_NAMES,
        input_names=INPUT_NAMES,
        primitives=primitives,
        parameters={
            "mass_kg": float(mass),
            "stiffness_N_per_m": float(stiffness),
            "damping_N_s_per_m": float(damping),
            "zeta": None if zeta_value is None else float(zeta_value),
        },
    )


class SMDSystem:
    """The spring-mass-damper as a :class:`~pipeline.systems.base.System`."""

    name = "smd"
    config_schema = SMDSystemConfig
    ic_schema = SMDInitialConfig
    default_design = "dlqr"
    run_fields = (
        RunField("mass_kg", FieldType.FLOAT, "mass [kg]"),
        RunField("stiffness_N_per_m", FieldType.FLOAT, "spring stiffness [N/m]"),
        RunField("damping_N_s_per_m", FieldType.FLOAT, "damping coefficient [N s/m]"),
        RunField("zeta", FieldType.FLOAT, "damping ratio [-]"),
    )
    stage_tables: dict = {}
    #: Legend labels and colours of its primitives in every figure.
    display = {
        "mass": PrimitiveDisplay(label="mass", color="#9467bd"),
        "spring": PrimitiveDisplay(label="spring", color="#2ca02c"),
        "damper": PrimitiveDisplay(label="damper", color="#1f77b4"),
        "force": PrimitiveDisplay(label="control force", color="#d62728"),
    }

    def build(self, *, system: SMDSystemConfig, ic: SMDInitialConfig) -> SystemParts:
        model = build_smd(mass=system.mass, stiffness=system.stiffness, zeta=system.zeta, damping=system.damping)
        x0 = float_list(ic.x0, label="ic.x0")
        if x0.shape != (model.n_states,):
            raise SimulationError(
                f"ic.x0 must hold {model.n_states} values [position_m, velocity_m_per_s], got {x0.size}"
            )
        return SystemParts(model=model, x0=x0, ic_name=str(ic.name))

    def postprocess(self, *, parts: SystemParts, loop_energy: Any, trajectory: Any, ledger: Any) -> None:
        """The SMD adds nothing to the generic ledger."""
        return None

    def disturbance_inputs(self, *, disturbance: DisturbanceConfig, parts: SystemParts) -> DisturbanceInputs:
        """One external force on the mass, ``mass`` [N]: ``E = [0; 1/m]``, at the
        mass' velocity."""
        mass = parts.model.parameters["mass_kg"]
        return DisturbanceInputs(names=("mass",), matrix=np.array([[0.0], [1.0 / mass]]),
                                 velocity=np.array([[0.0, 1.0]]))


SYSTEM = SMDSystem()
