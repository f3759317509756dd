"""The charge-amplifier loop of the BPE system, and the shorted open loop.

Thesis section 3.2.1 (Fig. 3.1, Fig. 3.4, Table 4.1), section 4.2, BEAM2.M, BEAM2O.M
and BEAM3.M. The sensor pair's voltage ``v2`` drives the inverting input (node A) of
a non-ideal op-amp: input resistance ``R_i`` from node A to ground, an internal
source ``-k v2`` behind the output resistance ``R_o`` to the output node B (voltage
``v``), and the feedback capacitor ``C_f`` and resistor ``R_f`` between A and B. An
ideal transformer (``N v = v1``, ``N qdot1 = qdot``) connects node B to the actuator
pair (voltage ``v1``). With ``q_p = Theta_p^T r + C_p v_p`` the current into patch
``p``, Kirchhoff's current law at A and B is

    A:  Theta_s^T r' + C_s v2' + v2 / R_i + (v2 - v) / R_f + C_f (v2' - v') = 0
    B:  N (Theta_a^T r' + C_a v1') = (-k v2 - v) / R_o + (v2 - v) / R_f + C_f (v2' - v')

which, with ``M r'' + D r' + K r = Theta v``, is assembled as a descriptor system
``E x' = F x`` and solved for ``x' = A x`` (:func:`assemble_loop_descriptor`), for any
number of modes. Every other patch is either shorted (``v = 0``, no state) or open
(``C_p v_p' = -Theta_p^T r'``, its voltage a state).

State order: ``r`` (n modal displacements [m]), ``r'`` (n modal velocities [m/s]),
``v1`` (actuator voltage [V]), ``v2`` (sensor voltage [V]), then the voltages of open
patches [V] in patch order.

Reproduced against the thesis (4 modes, ``stiffness_form="thesis"``, N = -5):
poles -1.642e9, -9.830, -7.050 +- 711.9i, -20.01 +- 1995i, -38.67 +- 3847i as
printed. The first pair comes out at -0.8808 +- 93.48i: the thesis prints
-8.808 +- 93.45i (reading note 3). The digits 8808 are those of the model's real
part, the printed value is ten times it, and the model's 5 % settling time, 3.363 s,
is the published one; the imaginary part differs from the print by 3e-4.
The loop goes unstable at N = +24.65 and N = -248.7 ("about 25" and "about -249").

Energy primitives (over ``s = x``; the loop is autonomous so ``B`` has no columns;
power positive into storage, dissipators and couplings, positive out of sources):

=====================  ==========  ===================================================
name                   kind        power
=====================  ==========  ===================================================
beam_kinetic           storage     d/dt 1/2 r'^T M r'
beam_potential         storage     d/dt 1/2 r^T K r
beam_damping           dissipator  r'^T sym(D) r'
piezo{p}_capacitance   storage     d/dt 1/2 C_p v_p^2 (zero for a shorted patch)
piezo{p}_port          coupling    v_p * (-Theta_p^T r'): mechanical -> electrical
feedback_capacitor     storage     d/dt 1/2 C_f (v2 - v1/N)^2 (reading note 5)
feedback_resistor      dissipator  (v2 - v)^2 / R_f
input_resistor         dissipator  v2^2 / R_i
output_resistor        dissipator  (-k v2 - v)^2 / R_o
opamp_source           source      (-k v2) * i_o, i_o = (-k v2 - v) / R_o out of it
transformer            coupling    v qdot - v1 qdot1 (identically zero)
opamp                  aggregate   output_resistor + input_resistor - opamp_source
opamp_output           coupling    v * i_o: v at the output terminal to ground, i_o
                                   out of the op-amp (Fig. 3.5's v and i)
=====================  ==========  ===================================================

``p`` is the 1-based patch number (``piezo1`` is pair #1, the actuator, in the
thesis). The mechanical half of the balance is ``beam_kinetic + beam_potential +
beam_damping + sum(piezo ports) = 0``.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import scipy.linalg

from pipeline.core.eigen import stack_eigvals
from pipeline.core.primitives import Kind, ModelError, PlantModel, Primitive, symmetrize
from pipeline.core.roots import brentq
from pipeline.systems.bpe.beam import BeamSpec, Piezostructure, mode_shapes
from pipeline.systems.bpe.piezo import PatchSpec, PiezoMaterial


logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class CircuitSpec:
    """The charge-amplifier circuit (Table 4.1) and how the patches are connected.

    The thesis' circuit is ``conf/system/circuit/charge_amp.yaml``; nothing here
    defaults to it.

    Parameters
    ----------
    k : float
        Op-amp open-loop gain [-].
    r_i : float
        Op-amp input resistance [ohm].
    r_o : float
        Op-amp output resistance [ohm].
    c_f : float
        Feedback capacitance [F].
    r_f : float
        Feedback resistance [ohm].
    n_ratio : float
        Transformer turns ratio ``N`` (``N v = v1``) [-], non-zero.
    sensor, actuator : int
        0-based indices of the sensor and actuator patches.
    open_patches : tuple of int
        0-based indices of other patches left open-circuit; the rest are shorted.
    """

    k: float
    r_i: float
    r_o: float
    c_f: float
    r_f: float
    n_ratio: float
    sensor: int
    actuator: int
    open_patches: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        for name in ("k", "r_i", "r_o", "c_f", "r_f"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ModelError(f"circuit {name} must be positive and finite, got {value!r}")
        if not np.isfinite(self.n_ratio) or self.n_ratio == 0:
            raise ModelError(f"transformer turns ratio n_ratio must be non-zero and finite, got {self.n_ratio!r}")
        if self.sensor == self.actuator:
            raise ModelError(f"sensor and actuator must be different patches, both are {self.sensor!r}")
        if self.sensor in self.open_patches or self.actuator in self.open_patches:
            raise ModelError("open_patches must not include the sensor or the actuator")
        if len(set(self.open_patches)) != len(self.open_patches):
            raise ModelError(f"open_patches lists a patch twice: {self.open_patches!r}")


@dataclass(frozen=True)
class LoopDescriptor:
    """Descriptor form ``E x' = F x`` of the closed loop.

    Parameters
    ----------
    e, f : ndarray, shape (n_states, n_states)
        Rows: ``n`` kinematic identities, ``n`` equations of motion, KCL at node B
        (transformer and actuator), KCL at node A (sensor), one charge balance per
        open patch.
    voltage_states : dict
        Patch index -> index of its voltage state (shorted patches are absent).
    """

    e: np.ndarray
    f: np.ndarray
    voltage_states: dict


@dataclass(frozen=True)
class StateSpace:
    """A linear system ``x' = a x + b u``, ``y = c x + d u``."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray


@dataclass(frozen=True)
class StabilityLimits:
    """Turns ratios at which the loop turns unstable.

    Parameters
    ----------
    positive : float
        Smallest ``N > 0`` with a pole on the imaginary axis (``inf`` if none found).
    negative : float
        Largest ``N < 0`` with a pole on the imaginary axis (``-inf`` if none found).
    """

    positive: float
    negative: float


@dataclass(frozen=True)
class SettlingTime:
    """5 % settling time as BEAM2.M reports it.

    Parameters
    ----------
    time_s : float
        Time of the last sample at which ``r1 >= 0.05 r1(0)`` [s].
    settled : bool
        ``False`` when that sample is one of the last two, which BEAM2.M prints as
        "settling time > ...": the signal has not settled within the horizon.
    """

    time_s: float
    settled: bool


def _voltage_states(*, n_modes: int, n_patches: int, circuit: CircuitSpec) -> dict[int, int]:
    for name, index in (("sensor", circuit.sensor), ("actuator", circuit.actuator)):
        if not 0 <= index < n_patches:
            raise ModelError(f"circuit {name} index {index!r} does not name one of the {n_patches} patches")
    for index in circuit.open_patches:
        if not 0 <= index < n_patches:
            raise ModelError(f"open patch index {index!r} does not name one of the {n_patches} patches")
    states = {circuit.actuator: 2 * n_modes, circuit.sensor: 2 * n_modes + 1}
    for offset, index in enumerate(sorted(circuit.open_patches)):
        states[index] = 2 * n_modes + 2 + offset
    return states


def _loop_size(structure: Piezostructure, circuit: CircuitSpec) -> int:
    # Modal displacements and velocities, the two op-amp nodes, the open patches' voltages.
    return 2 * structure.n_modes + 2 + len(circuit.open_patches)


def _branch_currents(*, structure: Piezostructure, circuit: CircuitSpec, states: dict[int, int],
                     n_ratio: float | np.ndarray) -> dict:
    """Currents as (rate, value) row pairs: ``i = rate @ x' + value @ x`` [A].

    ``n_ratio`` is the circuit's ``N`` or a column of them, shape (k, 1): rows that
    depend on ``N`` then have shape (k, size), each the float operations of one ``N``.
    """
    n = structure.n_modes
    size = _loop_size(structure, circuit)
    rdot = slice(n, 2 * n)

    def unit(index: int) -> np.ndarray:
        row = np.zeros(size)
        row[index] = 1.0
        return row

    zero = np.zeros(size)
    v1 = unit(states[circuit.actuator])
    v2 = unit(states[circuit.sensor])
    v_out = v1 / n_ratio
    currents = {}
    for patch, index in states.items():
        # q_p = Theta_p^T r + C_p v_p: current into the patch's terminal
        value = np.zeros(size)
        value[rdot] = structure.coupling[:, patch]
        currents[f"patch{patch}"] = (structure.capacitance[patch, patch] * unit(index), value)
    currents["input_resistor"] = (zero, v2 / circuit.r_i)  # node A to ground
    currents["feedback_resistor"] = (zero, (v2 - v_out) / circuit.r_f)  # node A to node B
    currents["feedback_capacitor"] = (circuit.c_f * (v2 - v_out), zero)  # node A to node B
    currents["output"] = (zero, (-circuit.k * v2 - v_out) / circuit.r_o)  # source to node B
    return currents


def assemble_loop_descriptor(*, structure: Piezostructure, circuit: CircuitSpec) -> LoopDescriptor:
    """Assemble the closed loop's equations as ``E x' = F x`` (section 3.2.1).

    Parameters
    ----------
    structure : Piezostructure
    circuit : CircuitSpec

    Returns
    -------
    LoopDescriptor
    """
    e, f, states = _assemble(structure=structure, circuit=circuit, n_ratio=circuit.n_ratio)
    return LoopDescriptor(e=e, f=f, voltage_states=states)


def _assemble(*, structure: Piezostructure, circuit: CircuitSpec,
              n_ratio: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, dict[int, int]]:
    # E and F for one N (shape (size, size)) or for a column of them (n_ratio shape (k, 1),
    # E and F shape (k, size, size)): the same float operations either way, so a root locus
    # assembled at once equals one assembled N by N bit for bit.
    n = structure.n_modes
    states = _voltage_states(n_modes=n, n_patches=structure.n_patches, circuit=circuit)
    size = _loop_size(structure, circuit)
    stack = np.shape(n_ratio)[:1]  # () for one N, (k,) for a column of them
    e = np.zeros(stack + (size, size))
    f = np.zeros(stack + (size, size))
    e[..., :n, :n] = np.eye(n)
    f[..., :n, n : 2 * n] = np.eye(n)
    e[..., n : 2 * n, n : 2 * n] = structure.mass
    f[..., n : 2 * n, :n] = -structure.stiffness
    f[..., n : 2 * n, n : 2 * n] = -structure.damping
    for patch, index in states.items():
        f[..., n : 2 * n, index] = structure.coupling[:, patch]
    i = _branch_currents(structure=structure, circuit=circuit, states=states, n_ratio=n_ratio)

    def put(row: int, terms: Sequence[tuple[float, str]]) -> None:
        # sum of signed currents = 0  ->  (rates) x' = -(values) x
        e[..., row, :] = sum(sign * i[name][0] for sign, name in terms)
        f[..., row, :] = -sum(sign * i[name][1] for sign, name in terms)

    # node B: what the op-amp side delivers equals N times the actuator current
    put(
        2 * n,
        [
            (n_ratio, f"patch{circuit.actuator}"),
            (-1.0, "output"),
            (-1.0, "feedback_resistor"),
            (-1.0, "feedback_capacitor"),
        ],
    )
    # node A: the sensor, R_i, R_f and C_f currents leaving the node sum to zero
    put(
        2 * n + 1,
        [
            (1.0, f"patch{circuit.sensor}"),
            (1.0, "input_resistor"),
            (1.0, "feedback_resistor"),
            (1.0, "feedback_capacitor"),
        ],
    )
    for patch in sorted(circuit.open_patches):
        put(states[patch], [(1.0, f"patch{patch}")])
    return e, f, states


def closed_loop_matrix(*, structure: Piezostructure, circuit: CircuitSpec) -> np.ndarray:
    """State matrix of the closed loop, ``A = E^-1 F``.

    Parameters
    ----------
    structure : Piezostructure
    circuit : CircuitSpec

    Returns
    -------
    a : ndarray, shape (n_states, n_states)
        [1/s] over the states in the module's order.
    """
    desc = assemble_loop_descriptor(structure=structure, circuit=circuit)
    return np.linalg.solve(desc.e, desc.f)


def _sort_poles(poles: np.ndarray) -> np.ndarray:
    # MATLAB's sort of complex numbers (magnitude, then angle), as BEAM2.M's root locus;
    # along the last axis, so a stack of pole sets is sorted set by set.
    order = np.lexsort((np.angle(poles), np.abs(poles)), axis=-1)
    return np.take_along_axis(poles, order, axis=-1)


def closed_loop_poles(*, structure: Piezostructure, circuit: CircuitSpec) -> np.ndarray:
    """Eigenvalues of the closed loop, sorted by magnitude then angle.

    Parameters
    ----------
    structure : Piezostructure
    circuit : CircuitSpec

    Returns
    -------
    poles : ndarray of complex, shape (n_states,)
        [1/s].
    """
    return _sort_poles(np.linalg.eigvals(closed_loop_matrix(structure=structure, circuit=circuit)))


def root_locus(*, structure: Piezostructure, circuit: CircuitSpec, n_ratios: Sequence[float]) -> np.ndarray:
    """Closed-loop poles for each turns ratio (BEAM2.M's root locus over N).

    Parameters
    ----------
    structure : Piezostructure
    circuit : CircuitSpec
        Everything but ``n_ratio``.
    n_ratios : sequence of float
        Turns ratios ``N``, none zero.

    Returns
    -------
    poles : ndarray of complex, shape (len(n_ratios), n_states)
        Each row sorted by magnitude then angle [1/s].
    """
    ratios = np.asarray(n_ratios, dtype=float).ravel()
    if not np.all(np.isfinite(ratios)) or np.any(ratios == 0):
        raise ModelError("root locus turns ratios must be non-zero and finite")
    # One assembly and batched solves and eigenvalue calls for the whole grid, instead of
    # one of each per N (the same LAPACK calls, so the same poles); a large loop's are
    # spread over the cores.
    e, f, _ = _assemble(structure=structure, circuit=circuit, n_ratio=ratios[:, None])
    return _sort_poles(stack_eigvals(f=f, e=e))


def _max_real_part(structure: Piezostructure, circuit: CircuitSpec, ratio: float) -> float:
    a = closed_loop_matrix(structure=structure, circuit=dataclasses.replace(circuit, n_ratio=ratio))
    return float(np.linalg.eigvals(a).real.max())


def stability_limits(
    *,
    structure: Piezostructure,
    circuit: CircuitSpec,
    n_start: float = 1.0,
    n_max: float = 1.0e5,
    growth: float = 1.25,
) -> StabilityLimits:
    """Turns ratios at which the loop turns unstable, by root-finding.

    On each side, ``|N|`` grows geometrically from ``n_start`` until the largest real
    part of the closed-loop poles turns non-negative; Brent's method then finds the
    crossing inside that bracket to ``1e-10`` relative.

    Parameters
    ----------
    structure : Piezostructure
    circuit : CircuitSpec
        Everything but ``n_ratio``.
    n_start : float
        ``|N|`` at which the search starts; the loop must be stable at ``+-n_start``.
    n_max : float
        Largest ``|N|`` searched.
    growth : float
        Factor between successive bracket ends (> 1).

    Returns
    -------
    StabilityLimits
    """
    if not n_start > 0 or not n_max > n_start or not growth > 1:
        raise ModelError("stability search needs 0 < n_start < n_max and growth > 1")
    limits = []
    for sign in (1.0, -1.0):
        low = n_start
        if _max_real_part(structure, circuit, sign * low) >= 0:
            raise ModelError(f"loop is already unstable at N = {sign * low:g}; lower n_start")
        found = np.inf
        while low < n_max:
            high = min(low * growth, n_max)
            if _max_real_part(structure, circuit, sign * high) >= 0:
                found = brentq(
                    lambda m: _max_real_part(structure, circuit, sign * m),
                    low,
                    high,
                    xtol=1e-12,
                    rtol=1e-10,
                )
                break
            low = high
        limits.append(sign * found)
    return StabilityLimits(positive=float(limits[0]), negative=float(limits[1]))


def _open_loop_matrix(structure: Piezostructure) -> np.ndarray:
    n = structure.n_modes
    m = structure.mass
    return np.block(
        [
            [np.zeros((n, n)), np.eye(n)],
            [-np.linalg.solve(m, structure.stiffness), -np.linalg.solve(m, structure.damping)],
        ]
    )


def open_loop_state_space(*, structure: Piezostructure, sensor: int) -> StateSpace:
    """BEAM2O.M's open loop: electrodes driven by (shorted to) given voltages.

    Parameters
    ----------
    structure : Piezostructure
    sensor : int
        0-based index of the patch whose open-circuit voltage is the output.

    Returns
    -------
    StateSpace
        ``a = [[0, I], [-M^-1 K, -M^-1 D]]`` [1/s], ``b = [0; M^-1 Theta]`` (inputs:
        patch voltages [V]), ``c = [-Theta_s^T / C_s, 0]`` (output: sensor voltage
        [V]), ``d = 0``. The output is the sensor's open-circuit voltage while its
        electrodes enter the mechanics at zero voltage, as in BEAM2O.M.
    """
    n = structure.n_modes
    if not 0 <= sensor < structure.n_patches:
        raise ModelError(f"sensor index {sensor!r} does not name one of the {structure.n_patches} patches")
    m = structure.mass
    a = _open_loop_matrix(structure)
    b = np.vstack([np.zeros((n, structure.n_patches)), np.linalg.solve(m, structure.coupling)])
    c = np.hstack([-structure.coupling[:, sensor] / structure.capacitance[sensor, sensor], np.zeros(n)])[None, :]
    return StateSpace(a=a, b=b, c=c, d=np.zeros((1, structure.n_patches)))


def open_loop_poles(*, structure: Piezostructure) -> np.ndarray:
    """Eigenvalues of BEAM2O.M's ``A_o``, sorted by magnitude then angle [1/s]."""
    return _sort_poles(np.linalg.eigvals(_open_loop_matrix(structure)))


def natural_frequencies_hz(*, structure: Piezostructure) -> np.ndarray:
    """Natural frequencies as section 4.2 defines them: ``|eig(A_o)| / 2 pi``.

    Returns
    -------
    f : ndarray, shape (n_underdamped,)
        One per complex pole pair, ascending [Hz]; overdamped modes (real poles) are
        left out.
    """
    poles = open_loop_poles(structure=structure)
    pairs = poles[poles.imag > 0]
    if pairs.size < structure.n_modes:
        logger.warning("%d of %d modes are overdamped", structure.n_modes - pairs.size, structure.n_modes)
    return np.sort(np.abs(pairs)) / (2.0 * np.pi)


def sensor_bode_magnitude(
    *,
    structure: Piezostructure,
    sensor: int,
    actuator: int,
    frequency_hz: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Magnitude of the open-loop sensor voltage per actuator voltage (BEAM2O.M).

    Parameters
    ----------
    structure : Piezostructure
    sensor, actuator : int
        0-based patch indices.
    frequency_hz : array_like, shape (k,)
        Frequencies [Hz] (BEAM2O.M: 700 points from 10 to 1000 Hz, the run's
        ``system.stages.bode_*``).

    Returns
    -------
    frequency_hz : ndarray, shape (k,)
        [Hz].
    magnitude : ndarray, shape (k,)
        ``|C (j w I - A)^-1 B_a|`` [V/V].
    """
    frequency_hz = np.asarray(frequency_hz, dtype=float).ravel()
    if not 0 <= actuator < structure.n_patches:
        raise ModelError(f"actuator index {actuator!r} does not name one of the {structure.n_patches} patches")
    sys = open_loop_state_space(structure=structure, sensor=sensor)
    n = structure.n_modes
    # The open loop is second order: (j w I - A) x = B_a with x = [r; j w r] is
    # (K - w^2 M + j w D) r = Theta_a, one n x n solve per frequency instead of a 2n x 2n
    # one (eight times fewer operations), and the output reads r alone. Frequencies are
    # solved in batches of BODE_BATCH (a batch of 700 pencils of 128 modes is 180 MB).
    magnitude = np.empty(frequency_hz.size)
    for lo in range(0, frequency_hz.size, BODE_BATCH):
        omega = 2.0 * np.pi * frequency_hz[lo:lo + BODE_BATCH, None, None]
        pencils = structure.stiffness - omega ** 2 * structure.mass + 1j * omega * structure.damping
        rhs = np.broadcast_to(structure.coupling[:, actuator, None], (omega.shape[0], n, 1))
        magnitude[lo:lo + BODE_BATCH] = np.abs(np.linalg.solve(pencils, rhs)[..., 0] @ sys.c[0, :n])
    return frequency_hz, magnitude


#: Frequencies solved together by :func:`sensor_bode_magnitude`.
BODE_BATCH = 64


def structure_parameters(
    *,
    beam: BeamSpec,
    patches: Sequence[PatchSpec],
    material: PiezoMaterial,
    structure: Piezostructure,
) -> dict:
    params = {
        "beam_length_m": beam.length,
        "beam_width_m": beam.width,
        "beam_thickness_m": beam.thickness,
        "beam_density_kg_per_m3": beam.density,
        "beam_modulus_Pa": beam.modulus,
        "beam_poisson": beam.poisson,
        "n_patches": len(patches),
        # One entry per patch, in the model's patch order (piezo 1, 2, ...).
        "patch_start_m": [patch.start for patch in patches],
        "patch_end_m": [patch.end for patch in patches],
        "patch_thickness_m": [patch.thickness for patch in patches],
        "patch_width_m": [patch.width for patch in patches],
        "patch_faces": [patch.faces for patch in patches],
    }
    params.update(
        {
            "piezo_density_kg_per_m3": material.density,
            "piezo_poisson": material.poisson,
            "piezo_modulus_x_Pa": material.modulus_x,
            "piezo_modulus_y_Pa": material.modulus_y,
            "piezo_d31_m_per_V": material.d31,
            "piezo_d32_m_per_V": material.d32,
            "piezo_d33_m_per_V": material.d33,
            "piezo_relative_permittivity": material.relative_permittivity,
            "n_modes": structure.n_modes,
            "stiffness_form": structure.stiffness_form,
            "zeta": structure.zeta,
            "quadrature_points": structure.quadrature_points,
        }
    )
    def plain(value):
        if isinstance(value, list):
            return [plain(v) for v in value]
        return float(value) if isinstance(value, (float, np.floating)) else value

    return {key: plain(v) for key, v in params.items()}


def _block_energy(size: int, block: slice, matrix: np.ndarray) -> np.ndarray:
    energy = np.zeros((size, size))
    energy[block, block] = matrix
    return energy


def _mechanical_primitives(*, structure: Piezostructure, generator: np.ndarray) -> list[Primitive]:
    n = structure.n_modes
    size = generator.shape[0]
    r, rdot = slice(0, n), slice(n, 2 * n)
    return [
        Primitive.storage_element(
            name="beam_kinetic",
            domain="mechanical",
            energy=_block_energy(size, rdot, structure.mass),
            generator=generator,
            description="kinetic energy 1/2 r'^T M r' of the beam with its patches",
        ),
        Primitive.storage_element(
            name="beam_potential",
            domain="mechanical",
            energy=_block_energy(size, r, structure.stiffness),
            generator=generator,
            description="strain energy 1/2 r^T K r of the beam with its patches",
        ),
        # a multiport (n velocities): its power is not one effort times one flow
        Primitive(
            name="beam_damping",
            kind=Kind.DISSIPATOR,
            domain="mechanical",
            power=_block_energy(size, rdot, symmetrize(structure.damping)),
            description="modal viscous damping r'^T D r' (only sym(D) dissipates)",
        ),
    ]


def build_open_loop_model(*, structure: Piezostructure) -> PlantModel:
    """The piezostructure with every electrode shorted (BEAM2O.M with zero inputs).

    Parameters
    ----------
    structure : Piezostructure

    Returns
    -------
    PlantModel
        ``bpe_open_loop``: states ``[r; r']``, no inputs, primitives
        ``beam_kinetic``, ``beam_potential``, ``beam_damping``; no parameters.
    """
    n = structure.n_modes
    a = _open_loop_matrix(structure)
    return PlantModel(
        name="bpe_open_loop",
        a=a,
        b=np.zeros((2 * n, 0)),
        state_names=_mechanical_state_names(n),
        input_names=(),
        primitives=tuple(_mechanical_primitives(structure=structure, generator=a)),
        parameters={},
    )


def _mechanical_state_names(n: int) -> tuple[str, ...]:
    return tuple(f"modal_displacement_{i}_m" for i in range(1, n + 1)) + tuple(
        f"modal_velocity_{i}_m_per_s" for i in range(1, n + 1)
    )


def build_loop_model(*, structure: Piezostructure, circuit: CircuitSpec) -> PlantModel:
    """The closed beam-piezoelectrics-electronics loop as a :class:`PlantModel`.

    Parameters
    ----------
    structure : Piezostructure
    circuit : CircuitSpec

    Returns
    -------
    PlantModel
        ``bpe``: states in the module's order, no inputs, the primitives of the
        module docstring; ``parameters`` holds the circuit's values only.
    """
    desc = assemble_loop_descriptor(structure=structure, circuit=circuit)
    a = np.linalg.solve(desc.e, desc.f)
    size = a.shape[0]
    states = desc.voltage_states
    currents = _branch_currents(structure=structure, circuit=circuit, states=states, n_ratio=circuit.n_ratio)

    def flow(name: str) -> np.ndarray:
        rate, value = currents[name]
        return rate @ a + value

    prims = _mechanical_primitives(structure=structure, generator=a)
    prims += _patch_primitives(structure=structure, states=states, generator=a)
    prims += _circuit_primitives(circuit=circuit, states=states, generator=a, flow=flow)
    state_names = _mechanical_state_names(structure.n_modes) + ("actuator_voltage_v1_V", "sensor_voltage_v2_V")
    state_names += tuple(f"piezo{p + 1}_voltage_V" for p in sorted(circuit.open_patches))
    return PlantModel(
        name="bpe",
        a=a,
        b=np.zeros((size, 0)),
        state_names=state_names,
        input_names=(),
        primitives=tuple(prims),
        parameters=_circuit_parameters(circuit),
    )


def _unit_row(size: int, index: int) -> np.ndarray:
    row = np.zeros(size)
    row[index] = 1.0
    return row


def _patch_primitives(*, structure: Piezostructure, states: dict[int, int], generator: np.ndarray) -> list[Primitive]:
    """Each patch's capacitance (storage) and its electromechanical port (coupling)."""
    n, size = structure.n_modes, generator.shape[0]
    prims = []
    for p in range(structure.n_patches):
        voltage = _unit_row(size, states[p]) if p in states else np.zeros(size)
        prims.append(
            Primitive.storage_element(
                name=f"piezo{p + 1}_capacitance",
                domain="electrical",
                energy=structure.capacitance[p, p] * np.outer(voltage, voltage),
                generator=generator,
                description=f"electrical energy 1/2 C_p v^2 of patch {p + 1}" + ("" if p in states else " (shorted)"),
            )
        )
    for p in range(structure.n_patches):
        voltage = _unit_row(size, states[p]) if p in states else np.zeros(size)
        motional = np.zeros(size)
        motional[n : 2 * n] = -structure.coupling[:, p]
        prims.append(
            Primitive.from_port(
                name=f"piezo{p + 1}_port",
                kind=Kind.COUPLING,
                domain="electromechanical",
                effort=voltage,
                flow=motional,
                description=f"power from the beam into patch {p + 1}'s electrical side, v_p (-Theta_p^T r')",
            )
        )
    return prims


def _circuit_primitives(*, circuit: CircuitSpec, states: dict[int, int], generator: np.ndarray,
                        flow) -> list[Primitive]:
    """The charge amplifier's primitives: C_f, R_f, R_i, R_o, the op-amp's internal source,
    the transformer, and the op-amp seen as a whole (aggregate) and at its output (coupling).
    ``flow(name)`` is a branch current's row over the state."""
    size = generator.shape[0]
    v1 = _unit_row(size, states[circuit.actuator])
    v2 = _unit_row(size, states[circuit.sensor])
    v_out = v1 / circuit.n_ratio
    source_effort = -circuit.k * v2
    i_out = flow("output")
    cf_voltage = v2 - v_out
    prims = [
        Primitive.storage_element(
            name="feedback_capacitor",
            domain="electrical",
            energy=circuit.c_f * np.outer(cf_voltage, cf_voltage),
            generator=generator,
            description="feedback capacitor C_f, voltage v2 - v1/N",
        ),
        Primitive.from_port(
            name="feedback_resistor",
            kind=Kind.DISSIPATOR,
            domain="electrical",
            effort=v2 - v_out,
            flow=flow("feedback_resistor"),
            description="feedback resistor R_f between node A and the op-amp output",
        ),
        Primitive.from_port(
            name="input_resistor",
            kind=Kind.DISSIPATOR,
            domain="electrical",
            effort=v2,
            flow=flow("input_resistor"),
            description="op-amp input resistance R_i",
        ),
        Primitive.from_port(
            name="output_resistor",
            kind=Kind.DISSIPATOR,
            domain="electrical",
            effort=source_effort - v_out,
            flow=i_out,
            description="op-amp output resistance R_o",
        ),
        Primitive.from_port(
            name="opamp_source",
            kind=Kind.SOURCE,
            domain="electrical",
            effort=source_effort,
            flow=i_out,
            description="op-amp internal source -k v2, current out of it through R_o",
        ),
        Primitive.from_port(
            name="transformer",
            kind=Kind.COUPLING,
            domain="electrical",
            # v (qdot - N qdot1) = v qdot - v1 qdot1 since v1 = N v
            effort=v_out,
            flow=(i_out + flow("feedback_resistor") + flow("feedback_capacitor"))
            - circuit.n_ratio * flow(f"patch{circuit.actuator}"),
            description="ideal transformer: power in on the op-amp side minus power out to the actuator",
        ),
    ]
    by_name = {prim.name: prim for prim in prims}
    prims += [
        Primitive(
            name="opamp",
            kind=Kind.AGGREGATE,
            domain="electrical",
            power=by_name["output_resistor"].power + by_name["input_resistor"].power - by_name["opamp_source"].power,
            description="op-amp dissipation R_o + R_i - source (BEAM3.M's Po + Pi - Pv)",
        ),
        Primitive.from_port(
            name="opamp_output",
            kind=Kind.COUPLING,
            domain="electrical",
            effort=v_out,
            flow=i_out,
            description="op-amp output terminal: voltage v to ground, current i out of the op-amp (Fig. 3.5)",
        ),
    ]
    return prims


def _circuit_parameters(circuit: CircuitSpec) -> dict:
    """The circuit's values for the runs table (:attr:`PlantModel.parameters`)."""
    return {
        "opamp_gain_k": float(circuit.k),
        "r_i_ohm": float(circuit.r_i),
        "r_o_ohm": float(circuit.r_o),
        "c_f_F": float(circuit.c_f),
        "r_f_ohm": float(circuit.r_f),
        "n_ratio": float(circuit.n_ratio),
        "sensor_patch": int(circuit.sensor) + 1,
        "actuator_patch": int(circuit.actuator) + 1,
        "open_patches": ",".join(str(p + 1) for p in sorted(circuit.open_patches)),
    }


def tip_to_modal_displacement(*, tip_displacement: float, structure: Piezostructure) -> float:
    """First-mode modal displacement giving a tip displacement: ``r1 = tip / psi_1(l)``.

    Parameters
    ----------
    tip_displacement : float
        [m].
    structure : Piezostructure

    Returns
    -------
    r1 : float
        [m] (``psi_1(l) = 2``, so half the tip displacement).
    """
    psi, _ = mode_shapes(x=np.array([structure.length]), wavenumbers=structure.wavenumbers[:1], length=structure.length)
    return float(tip_displacement / psi[0, 0])


def initial_state(
    *,
    n_states: int,
    n_modes: int,
    modal_displacement: Sequence[float] = (),
    modal_velocity: Sequence[float] = (),
) -> np.ndarray:
    """State vector with the given modal displacements and velocities, the rest zero.

    Parameters
    ----------
    n_states : int
        Length of the state vector.
    n_modes : int
    modal_displacement, modal_velocity : sequence of float, length <= n_modes
        Leading entries of ``r`` [m] and ``r'`` [m/s].

    Returns
    -------
    x0 : ndarray, shape (n_states,)
    """
    r = np.asarray(modal_displacement, dtype=float).ravel()
    rdot = np.asarray(modal_velocity, dtype=float).ravel()
    if r.size > n_modes or rdot.size > n_modes or n_states < 2 * n_modes:
        raise ModelError(f"initial state: more modal values than the {n_modes} modes, or too few states")
    x0 = np.zeros(n_states)
    x0[: r.size] = r
    x0[n_modes : n_modes + rdot.size] = rdot
    return x0


def simulate_free_response(*, a: np.ndarray, x0: np.ndarray, time_s: np.ndarray) -> np.ndarray:
    """Exact free response on a uniform grid: ``x_{k+1} = expm(A T) x_k``.

    The matrix exponential is taken of the balanced matrix ``S^-1 A S`` (diagonal
    ``S``) and the iteration runs in the balanced coordinates.

    Parameters
    ----------
    a : ndarray, shape (n, n)
        [1/s].
    x0 : ndarray, shape (n,)
    time_s : ndarray, shape (k,)
        Uniformly spaced, starting at the time of ``x0`` [s].

    Returns
    -------
    x : ndarray, shape (k, n)
    """
    time_s = np.asarray(time_s, dtype=float).ravel()
    steps = np.diff(time_s)
    if steps.size and not np.allclose(steps, steps[0], rtol=1e-9, atol=0):
        raise ModelError("time_s must be uniformly spaced")
    x = np.empty((time_s.size, np.asarray(x0).size))
    x[0] = x0
    if steps.size:
        # the loop mixes a -1.6e9 1/s pole with ~1 1/s modes; balancing the matrix
        # first cuts the propagator's rounding error by more than an order of magnitude
        balanced, scale = scipy.linalg.matrix_balance(np.asarray(a, dtype=float), permute=False, separate=True)[:2]
        scale = scale[0]
        phi = scipy.linalg.expm(balanced * steps[0])
        z = np.empty_like(x)
        z[0] = np.asarray(x0, dtype=float) / scale
        for k in range(1, time_s.size):
            z[k] = phi @ z[k - 1]
        x = z * scale
    return x


def settling_time_5pct(*, time_s: np.ndarray, r1: np.ndarray) -> SettlingTime:
    """BEAM2.M's 5 % settling time of a modal displacement.

    The time of the last sample after the first at which ``r1 >= 0.05 r1(0)``; the
    comparison is signed, as in the script, so only excursions on the side of the
    initial value count.

    Parameters
    ----------
    time_s : ndarray, shape (k,)
        [s].
    r1 : ndarray, shape (k,)
        [m].

    Returns
    -------
    SettlingTime
    """
    time_s = np.asarray(time_s, dtype=float).ravel()
    r1 = np.asarray(r1, dtype=float).ravel()
    if time_s.size != r1.size or time_s.size < 3:
        raise ModelError("settling time needs time_s and r1 of equal length, at least 3 samples")
    hits = np.nonzero(r1[1:] >= 0.05 * r1[0])[0]
    last = int(hits[-1]) + 1 if hits.size else 0
    return SettlingTime(time_s=float(time_s[last]), settled=last < time_s.size - 2)
