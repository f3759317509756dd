"""A chain of n masses joined by springs and dampers, driven by forces at chosen masses.

Topology (the parametrisation of ``conf/system/chain.yaml``)::

    ground --[k_1, c_1]-- m_1 --[k_2, c_2]-- m_2 -- ... --[k_n, c_n]-- m_n --[k_end, c_end]-- ground

- ``masses``: ``m_1 .. m_n`` [kg], mass 1 next to the ground, n >= 1;
- ``stiffnesses``, ``dampings``: one value per mass; *element* ``i`` (spring ``k_i``
  [N/m], damper ``c_i`` [N s/m]) joins mass ``i`` to mass ``i - 1``, element 1 joins
  mass 1 to the ground;
- instead of ``dampings``, ``zeta``: every element's damping ratio against its own
  (outer) mass, ``c_i = 2 zeta sqrt(k_i / m_i) m_i`` (ENERGY1A.M's formula, element by
  element). For equal masses and springs this is stiffness-proportional damping,
  ``C = (2 zeta / omega_0) K`` with ``omega_0 = sqrt(k / m)``, and mode ``j`` has the
  damping ratio ``zeta omega_j / omega_0``;
- ``end_stiffness``, ``end_damping``: an optional spring and damper from the last mass
  to the ground (0 by default: a free end); present as primitives only when non-zero;
- ``actuators``: the masses (1-based) driven by a control force, one input each, in
  the order given (any number, none for an autonomous chain).

So ``M x'' + C x' + K x = B_f u`` with ``M = diag(m)`` and the tridiagonal ``K`` and
``C`` of the elements. States ``[x_1 .. x_n, v_1 .. v_n]`` (``position_<i>_m``,
``velocity_<i>_m_per_s``), inputs ``force_<a>_N`` for each actuated mass ``a``.
Primitives (docs/concepts.md "Conventions"): ``mass_<i>`` (storage, 1/2 m_i v_i^2),
``spring_<i>`` (storage, 1/2 k_i (x_i - x_{i-1})^2 with x_0 = 0 the ground),
``damper_<i>`` (dissipator, c_i (v_i - v_{i-1})^2), ``spring_end`` and ``damper_end``
when present, and ``force_<a>`` (source, F_a v_a out of the source), in this order.

The chain of one mass is the spring-mass-damper: ``masses=[m]``, ``stiffnesses=[k]``,
``dampings=[c]``, ``actuators=[1]`` builds the same matrices as
:func:`pipeline.systems.smd.build_smd`, bit for bit.

Controllers: every design of :mod:`pipeline.control.designs`, with one input per
actuator (``R = r I``). ``place`` needs ``2n`` poles; ``controller.poles=null`` gives the
default, every mode kept at its natural frequency and damped to a damping ratio of at
least 0.7 (:func:`pipeline.control.designs.place.default_poles`).

Initial conditions (:class:`ChainInitialConfig`, ``conf/ic/chain*.yaml``), released at
rest unless ``x0`` gives the velocities: ``mode`` and ``amplitude`` (undamped mode shape
of ``M``, ``K``, scaled so that its largest displacement is ``amplitude`` [m]),
``mass`` and ``displacement`` (one mass displaced [m], the others at 0), or ``x0`` (the
whole state).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

import numpy as np
import scipy.linalg
from omegaconf import MISSING

from pipeline.core.primitives import Kind, ModelError, PlantModel, Primitive
from pipeline.dynamics.simulate import SimulationError
from pipeline.energy.disturbance import DisturbanceConfig, DisturbanceInputs
from pipeline.systems.base import FieldType, RunField, SystemParts, float_list, recorded_ic_name
from pipeline.systems.smd import damping_coefficient


@dataclass
class ChainSystemConfig:
    """A chain of masses (module :mod:`pipeline.systems.chain`). Give ``dampings`` or
    ``zeta``; the values are in ``conf/system/chain.yaml``."""

    name: str = "chain"
    masses: list[float] = MISSING  # m_1 .. m_n [kg], mass 1 next to the ground
    stiffnesses: list[float] = MISSING  # element i joins mass i to mass i-1 (1: ground) [N/m]
    dampings: Optional[list[float]] = None  # same elements [N s/m]
    zeta: Optional[float] = None  # element damping ratio [-], c_i = 2 zeta sqrt(k_i/m_i) m_i
    end_stiffness: float = 0.0  # last mass to the ground [N/m] (0: free end)
    end_damping: float = 0.0  # last mass to the ground [N s/m]
    actuators: list[int] = field(default_factory=lambda: [1])  # masses with a control force (1-based)


@dataclass
class ChainInitialConfig:
    """Initial state of a chain: give exactly one of ``mode``, ``mass`` and ``x0``."""

    name: str = MISSING
    mode: Optional[int] = None  # undamped mode number, 1 = lowest frequency
    amplitude: Optional[float] = None  # largest displacement of the mode shape [m]
    mass: Optional[int] = None  # the one displaced mass (1-based)
    displacement: Optional[float] = None  # its displacement [m]
    x0: Optional[list[float]] = None  # [x_1 .. x_n m, v_1 .. v_n m/s]


#: The keys of which a chain initial condition gives exactly one.
IC_CHOICES = ("mode", "mass", "x0")

#: The shipped options (``conf/ic/chain_*.yaml``) and the choice each makes: a run of
#: one whose state another choice set records that choice's key as its ``ic``
#: (:func:`pipeline.systems.base.recorded_ic_name`).
IC_OPTION_CHOICES = {"chain_mode": "mode", "chain_mass": "mass"}


@dataclass(frozen=True)
class ChainSpec:
    """A validated chain (see the module docstring for the topology).

    Parameters
    ----------
    masses : ndarray, shape (n,)
        [kg], > 0.
    stiffnesses : ndarray, shape (n,)
        Element stiffnesses [N/m], >= 0.
    dampings : ndarray, shape (n,)
        Element damping coefficients [N s/m], >= 0.
    end_stiffness : float
        Last mass to the ground [N/m], >= 0.
    end_damping : float
        Last mass to the ground [N s/m], >= 0.
    actuators : tuple of int
        Actuated masses, 1-based, distinct.
    zeta : float or None
        The element damping ratio the dampings came from, if given [-].
    """

    masses: np.ndarray
    stiffnesses: np.ndarray
    dampings: np.ndarray
    end_stiffness: float = 0.0
    end_damping: float = 0.0
    actuators: tuple[int, ...] = (1,)
    zeta: float | None = None

    @property
    def n_masses(self) -> int:
        return int(self.masses.size)

    def _element_matrix(self, values: np.ndarray, end: float) -> np.ndarray:
        n = self.n_masses
        out = np.zeros((n, n))
        for i in range(n):
            out[i, i] += values[i]
            if i > 0:
                out[i - 1, i - 1] += values[i]
                out[i, i - 1] -= values[i]
                out[i - 1, i] -= values[i]
        if end != 0.0:
            out[n - 1, n - 1] += end
        return out

    @property
    def stiffness_matrix(self) -> np.ndarray:
        """``K``, shape (n, n) [N/m]: the springs pull the masses with ``-K x``."""
        return self._element_matrix(self.stiffnesses, self.end_stiffness)

    @property
    def damping_matrix(self) -> np.ndarray:
        """``C``, shape (n, n) [N s/m]."""
        return self._element_matrix(self.dampings, self.end_damping)


def _numbers(values: Any, *, label: str) -> np.ndarray:
    """``values`` as a finite float vector, or ModelError naming ``label``."""
    if isinstance(values, (str, bytes)) or not isinstance(values, Sequence) and not isinstance(values, np.ndarray):
        raise ModelError(f"{label} must be a list of numbers, got {values!r}")
    try:
        arr = np.asarray(list(values), dtype=float)
    except (TypeError, ValueError):
        raise ModelError(f"{label} must be a list of numbers, got {list(values)!r}") from None
    if arr.ndim != 1 or not np.all(np.isfinite(arr)):
        raise ModelError(f"{label} must be a list of finite numbers, got {arr.tolist()}")
    return arr


def _whole(value: Any, *, label: str) -> int:
    """``value`` as an int (a float with an integral value passes), or ModelError naming ``label``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not float(value).is_integer():
        raise ModelError(f"{label} must be a whole number, got {value!r}")
    return int(value)


def chain_spec(
    *,
    masses: Sequence[float],
    stiffnesses: Sequence[float],
    dampings: Sequence[float] | None = None,
    zeta: float | None = None,
    end_stiffness: float = 0.0,
    end_damping: float = 0.0,
    actuators: Sequence[int] = (1,),
) -> ChainSpec:
    """Validate a chain's parameters (units and topology: the module docstring).

    Raises
    ------
    ModelError
        With one line: an empty chain, a non-positive mass, a negative stiffness or
        damping, lists of different lengths, both or neither of ``dampings`` and
        ``zeta``, an actuator index out of range or given twice.
    """
    m = _numbers(masses, label="system.masses")
    n = m.size
    if n == 0:
        raise ModelError("system.masses must list at least one mass [kg], got []")
    for i, value in enumerate(m, start=1):
        if value <= 0:
            raise ModelError(f"system.masses: mass {i} must be positive [kg], got {value}")
    k = _numbers(stiffnesses, label="system.stiffnesses")
    if k.size != n:
        raise ModelError(f"system.stiffnesses must hold one value per mass ({n} [N/m]), got {k.size}")
    for i, value in enumerate(k, start=1):
        if value < 0:
            raise ModelError(f"system.stiffnesses: element {i} must be non-negative [N/m], got {value}")
    if (zeta is None) == (dampings is None):
        raise ModelError("system: give exactly one of zeta (element damping ratio) and dampings [N s/m]")
    if zeta is not None:
        if isinstance(zeta, bool) or not isinstance(zeta, (int, float)) or not math.isfinite(zeta) or zeta < 0:
            raise ModelError(f"system.zeta must be a non-negative damping ratio, got {zeta}")
        if zeta > 0 and np.any(k == 0):
            element = int(np.argmax(k == 0)) + 1
            raise ModelError(f"system.zeta needs positive stiffnesses (element {element} has none); "
                             "give dampings [N s/m] instead")
        c = np.array([damping_coefficient(mass=float(mi), stiffness=float(ki), zeta=float(zeta))
                      for mi, ki in zip(m, k)])
    else:
        c = _numbers(dampings, label="system.dampings")
        if c.size != n:
            raise ModelError(f"system.dampings must hold one value per mass ({n} [N s/m]), got {c.size}")
        for i, value in enumerate(c, start=1):
            if value < 0:
                raise ModelError(f"system.dampings: element {i} must be non-negative [N s/m], got {value}")
    ends = {}
    for label, value, unit in (("end_stiffness", end_stiffness, "N/m"), ("end_damping", end_damping, "N s/m")):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise ModelError(f"system.{label} must be non-negative [{unit}], got {value}")
        ends[label] = float(value)
    if isinstance(actuators, (str, bytes)) or not isinstance(actuators, (Sequence, np.ndarray)):
        raise ModelError(f"system.actuators must be a list of mass numbers (1 to {n}), got {actuators!r}")
    chosen = []
    for value in actuators:
        index = _whole(value, label="system.actuators: each entry")
        if not 1 <= index <= n:
            raise ModelError(f"system.actuators: mass {index} is out of range (the chain has masses 1 to {n})")
        if index in chosen:
            raise ModelError(f"system.actuators lists mass {index} twice")
        chosen.append(index)
    return ChainSpec(masses=m, stiffnesses=k, dampings=c, end_stiffness=ends["end_stiffness"],
                     end_damping=ends["end_damping"], actuators=tuple(chosen),
                     zeta=None if zeta is None else float(zeta))


def state_names(n: int) -> tuple[str, ...]:
    """``position_1_m .. position_n_m, velocity_1_m_per_s .. velocity_n_m_per_s``."""
    return (*(f"position_{i}_m" for i in range(1, n + 1)),
            *(f"velocity_{i}_m_per_s" for i in range(1, n + 1)))


def chain_model(spec: ChainSpec) -> PlantModel:
    """The plant and its primitives for a validated chain.

    Parameters
    ----------
    spec : ChainSpec

    Returns
    -------
    PlantModel
        ``A`` of shape (2n, 2n), ``B`` of shape (2n, m) with ``m = len(actuators)``;
        states, inputs and primitives as in the module docstring. ``A``'s lower blocks
        are ``-K_ij / m_i`` and ``-C_ij / m_i`` element by element (the SMD's ``-k / m``,
        ``-c / m`` for one mass), ``B``'s entries ``1 / m_a``.
    """
    n = spec.n_masses
    m_in = len(spec.actuators)
    masses = spec.masses
    a = np.zeros((2 * n, 2 * n))
    a[:n, n:] = np.eye(n)
    a[n:, :n] = -spec.stiffness_matrix / masses[:, None]
    a[n:, n:] = -spec.damping_matrix / masses[:, None]
    b = np.zeros((2 * n, m_in))
    for j, mass_no in enumerate(spec.actuators):
        b[n + mass_no - 1, j] = 1.0 / masses[mass_no - 1]
    inputs = tuple(f"force_{mass_no}_N" for mass_no in spec.actuators)
    size = 2 * n + m_in
    eye = np.eye(size)
    generator = np.zeros((size, size))
    generator[:2 * n, :2 * n] = a
    generator[:2 * n, 2 * n:] = b

    def position(i: int) -> np.ndarray:  # mass i (1-based); 0 is the ground
        return eye[i - 1] if i > 0 else np.zeros(size)

    def velocity(i: int) -> np.ndarray:
        return eye[n + i - 1] if i > 0 else np.zeros(size)

    masses_prims, springs, dampers = [], [], []
    for i in range(1, n + 1):
        v = velocity(i)
        stretch = position(i) - position(i - 1)
        slide = velocity(i) - velocity(i - 1)
        outer = "the ground" if i == 1 else f"mass {i - 1}"
        masses_prims.append(Primitive.storage_element(
            name=f"mass_{i}", domain="mechanical", energy=masses[i - 1] * np.outer(v, v),
            generator=generator, description=f"inertia of mass {i}: kinetic energy 1/2 m_{i} v_{i}^2",
        ))
        springs.append(Primitive.storage_element(
            name=f"spring_{i}", domain="mechanical",
            energy=spec.stiffnesses[i - 1] * np.outer(stretch, stretch), generator=generator,
            description=f"capacitor between mass {i} and {outer}: 1/2 k_{i} (x_{i} - x_{i - 1})^2",
        ))
        dampers.append(Primitive.from_port(
            name=f"damper_{i}", kind=Kind.DISSIPATOR, domain="mechanical",
            effort=spec.dampings[i - 1] * slide, flow=slide,
            description=f"resistor between mass {i} and {outer}: dissipates c_{i} (v_{i} - v_{i - 1})^2",
        ))
    ends = []
    if spec.end_stiffness != 0.0:
        x_n = position(n)
        ends.append(Primitive.storage_element(
            name="spring_end", domain="mechanical", energy=spec.end_stiffness * np.outer(x_n, x_n),
            generator=generator, description=f"capacitor between mass {n} and the ground",
        ))
    if spec.end_damping != 0.0:
        v_n = velocity(n)
        ends.append(Primitive.from_port(
            name="damper_end", kind=Kind.DISSIPATOR, domain="mechanical",
            effort=spec.end_damping * v_n, flow=v_n, description=f"resistor between mass {n} and the ground",
        ))
    forces = [
        Primitive.from_port(
            name=f"force_{mass_no}", kind=Kind.SOURCE, domain="mechanical",
            effort=eye[2 * n + j], flow=velocity(mass_no),
            description=f"effort source on mass {mass_no}: F_{mass_no} v_{mass_no} out of the source",
        )
        for j, mass_no in enumerate(spec.actuators)
    ]
    return PlantModel(
        name="chain",
        a=a,
        b=b,
        state_names=state_names(n),
        input_names=inputs,
        primitives=(*masses_prims, *springs, *dampers, *ends, *forces),
        parameters={
            "n_masses": n,
            "masses_kg": masses.tolist(),
            "stiffnesses_N_per_m": spec.stiffnesses.tolist(),
            "dampings_N_s_per_m": spec.dampings.tolist(),
            "end_stiffness_N_per_m": spec.end_stiffness,
            "end_damping_N_s_per_m": spec.end_damping,
            "zeta": spec.zeta,
            "actuators": [int(i) for i in spec.actuators],
            "natural_frequencies_Hz": natural_frequencies_hz(spec).tolist(),
        },
    )


def build_chain(
    *,
    masses: Sequence[float],
    stiffnesses: Sequence[float],
    dampings: Sequence[float] | None = None,
    zeta: float | None = None,
    end_stiffness: float = 0.0,
    end_damping: float = 0.0,
    actuators: Sequence[int] = (1,),
) -> PlantModel:
    """Build a chain's plant from its parameters (:func:`chain_spec`, :func:`chain_model`).

    Parameters
    ----------
    masses : sequence of float, length n
        [kg], > 0.
    stiffnesses : sequence of float, length n
        Element ``i`` joins mass ``i`` to mass ``i - 1`` (element 1: the ground) [N/m].
    dampings : sequence of float, length n, optional
        The same elements [N s/m]; give this or ``zeta``.
    zeta : float, optional
        Element damping ratio [-]: ``c_i = 2 zeta sqrt(k_i / m_i) m_i``.
    end_stiffness, end_damping : float
        Last mass to the ground [N/m], [N s/m].
    actuators : sequence of int
        Masses (1-based) driven by a control force, one input each.

    Returns
    -------
    PlantModel
    """
    return chain_model(chain_spec(masses=masses, stiffnesses=stiffnesses, dampings=dampings, zeta=zeta,
                                  end_stiffness=end_stiffness, end_damping=end_damping, actuators=actuators))


def mode_shapes(spec: ChainSpec) -> tuple[np.ndarray, np.ndarray]:
    """Undamped modes of the chain: ``K phi = omega^2 M phi``.

    Returns
    -------
    omega_sq : ndarray, shape (n,)
        ``omega_j^2`` [rad^2/s^2], ascending (mode 1 first), clipped at 0.
    shapes : ndarray, shape (n, n)
        Column ``j`` is mode ``j + 1``'s shape, scaled so that its largest displacement
        is +1 (the first of equal largest ones) [-].
    """
    omega_sq, shapes = scipy.linalg.eigh(spec.stiffness_matrix, np.diag(spec.masses))
    lead = np.argmax(np.abs(shapes) > (1 - 1e-12) * np.abs(shapes).max(axis=0), axis=0)
    shapes = shapes / shapes[lead, np.arange(shapes.shape[1])]
    return np.clip(omega_sq, 0.0, None), shapes


def natural_frequencies_hz(spec: ChainSpec) -> np.ndarray:
    """Undamped natural frequencies ``omega_j / (2 pi)``, shape (n,) [Hz], ascending."""
    omega_sq, _ = mode_shapes(spec)
    return np.sqrt(omega_sq) / (2.0 * math.pi)


def initial_state(*, spec: ChainSpec, ic: ChainInitialConfig) -> np.ndarray:
    """The plant state ``[x_1 .. x_n, v_1 .. v_n]`` named by a chain initial condition.

    Parameters
    ----------
    spec : ChainSpec
    ic : ChainInitialConfig
        Exactly one of ``mode`` (with ``amplitude`` [m]), ``mass`` (with
        ``displacement`` [m]) and ``x0``.

    Returns
    -------
    ndarray, shape (2n,)
        [m] then [m/s]; at rest for ``mode`` and ``mass``.

    Raises
    ------
    SimulationError
        With one line: several or missing choices, a mode or mass number out of range,
        a wrong ``x0`` length (an ``ic`` of another system is refused by its keys,
        :func:`pipeline.study.spec.ic_block`).
    """
    n = spec.n_masses
    given = [key for key in IC_CHOICES if getattr(ic, key) is not None]
    if not given:
        raise SimulationError("ic: give one of mode (with amplitude [m]), mass (with displacement [m]) and x0")
    if len(given) > 1:
        raise SimulationError(f"ic: give only one of mode, mass and x0 (got {' and '.join(given)}; "
                              f"set the others to null, e.g. ic.{given[0]}=null)")
    x0 = np.zeros(2 * n)
    choice = given[0]
    if choice == "x0":
        x0 = float_list(ic.x0, label="ic.x0")
        if x0.shape != (2 * n,):
            raise SimulationError(f"ic.x0 must hold {2 * n} values [x_1..x_{n} m, v_1..v_{n} m/s], got {x0.size}")
        return x0
    number_key, size_key, unit_word = (("mode", "amplitude", "amplitude") if choice == "mode"
                                       else ("mass", "displacement", "displacement"))
    try:
        number = _whole(getattr(ic, number_key), label=f"ic.{number_key}")
    except ModelError as exc:
        raise SimulationError(str(exc)) from None
    if not 1 <= number <= n:
        raise SimulationError(f"ic.{number_key} must be between 1 and {n} (the chain has {n} masses), got {number}")
    size = getattr(ic, size_key)
    if size is None or isinstance(size, bool) or not isinstance(size, (int, float)) or not math.isfinite(size):
        raise SimulationError(f"ic.{size_key} must be a finite {unit_word} [m] with ic.{number_key}, got {size}")
    if choice == "mode":
        _, shapes = mode_shapes(spec)
        x0[:n] = float(size) * shapes[:, number - 1]
    else:
        x0[number - 1] = float(size)
    return x0


class ChainSystem:
    """The chain of masses as a :class:`~pipeline.systems.base.System`."""

    name = "chain"
    config_schema = ChainSystemConfig
    ic_schema = ChainInitialConfig
    default_design = "dlqr"
    run_fields = (
        RunField("n_masses", FieldType.INT, "number of masses in the chain"),
        RunField("masses_kg", FieldType.FLOAT_LIST, "masses m_1 .. m_n [kg]"),
        RunField("stiffnesses_N_per_m", FieldType.FLOAT_LIST, "element stiffnesses k_1 .. k_n [N/m]"),
        RunField("dampings_N_s_per_m", FieldType.FLOAT_LIST, "element damping coefficients c_1 .. c_n [N s/m]"),
        RunField("end_stiffness_N_per_m", FieldType.FLOAT, "spring from the last mass to the ground [N/m]"),
        RunField("end_damping_N_s_per_m", FieldType.FLOAT, "damper from the last mass to the ground [N s/m]"),
        RunField("zeta", FieldType.FLOAT, "element damping ratio, when the dampings come from it [-]"),
        RunField("actuators", FieldType.INT_LIST, "actuated masses (1-based), in input order"),
        RunField("natural_frequencies_Hz", FieldType.FLOAT_LIST, "undamped natural frequencies [Hz]"),
    )
    # No stage outputs: the generic ledger, totals, states and allocation say it all.
    stage_tables: dict = {}

    def build(self, *, system: ChainSystemConfig, ic: ChainInitialConfig) -> SystemParts:
        spec = chain_spec(
            masses=system.masses,
            stiffnesses=system.stiffnesses,
            dampings=system.dampings,
            zeta=system.zeta,
            end_stiffness=system.end_stiffness,
            end_damping=system.end_damping,
            actuators=system.actuators,
        )
        x0 = initial_state(spec=spec, ic=ic)
        (choice,) = [key for key in IC_CHOICES if getattr(ic, key) is not None]  # one: initial_state checked
        ic_name = recorded_ic_name(name=ic.name, choice=choice, option_choices=IC_OPTION_CHOICES)
        return SystemParts(model=chain_model(spec), x0=x0, ic_name=ic_name, context=spec)

    def postprocess(self, *, parts: SystemParts, loop_energy: Any, trajectory: Any, ledger: Any) -> None:
        """The chain adds nothing to the generic ledger."""
        return None

    def disturbance_inputs(self, *, disturbance: DisturbanceConfig, parts: SystemParts) -> DisturbanceInputs:
        """An external force on each mass, ``mass_<i>`` [N] (1-based): column ``i`` of
        ``E`` is ``1/m_i`` in mass ``i``'s velocity row, at that mass' velocity."""
        spec: ChainSpec = parts.context
        n = spec.n_masses
        matrix = np.zeros((2 * n, n))
        velocity = np.zeros((n, 2 * n))
        for i in range(n):
            matrix[n + i, i] = 1.0 / spec.masses[i]
            velocity[i, n + i] = 1.0
        return DisturbanceInputs(names=tuple(f"mass_{i + 1}" for i in range(n)), matrix=matrix, velocity=velocity)


SYSTEM = ChainSystem()
