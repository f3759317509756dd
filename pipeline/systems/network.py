"""Lumped networks from a netlist: masses, springs, dampers, inerters, resistors,
capacitors, inductors, transformers, gyrators, voice coils, piezo stacks and sources,
joined at named nodes (``system=network``; docs/own-structure.md, "From a netlist").

The netlist (``system.elements``, one entry per element, keyed by its name)::

    elements:
      m:  {kind: mass,   nodes: [a],         value: 1.0}   # [kg]
      k:  {kind: spring, nodes: [a, ground], value: 1.0}   # [N/m]
      c:  {kind: damper, nodes: [a, ground], value: 0.3}   # [N s/m]
      f:  {kind: force,  nodes: [a, ground]}               # the controller's input [N]

``ground`` is the reference node of both domains (the inertial frame, the electrical
ground). Two-terminal elements take ``nodes: [p, n]``; a mass takes its one node (its
other terminal is the inertial frame); a force or current source given one node acts
between it and ground. Two-ports take named ports: ``transformer`` and ``gyrator``
``primary: [p, n]`` and ``secondary: [p, n]``, ``voice_coil`` and ``piezo``
``electrical: [p, n]`` and ``mechanical: [a, b]``. :data:`KINDS` lists every kind, its
parameter ``value`` and its unit.

Formulation (the mobility analogy, a port-Hamiltonian network). Every terminal pair is a
*branch* with an across variable ``e`` (a node velocity difference [m/s], a voltage [V])
and a through variable ``f`` (a force [N], a current [A]) flowing from its first node to
its second inside the element, so ``e f`` is the power into the element. Nodes carry
potentials (velocities, voltages; ground 0; one node of each part of the network that
does not reach ground is its own reference). KVL (``e = phi_p - phi_n``), KCL at every
node and each element's law are one linear system over potentials and branch variables,
with the storages' *energy variables* ``xi`` and the inputs ``u`` on the right:

- capacitor-like storages (mass, inerter, capacitor; a piezo's capacitance) hold their
  across variable, ``e = xi`` (a velocity or a voltage), and ``C xi' = f``;
- inductor-like storages (spring, inductor; a piezo's stiffness) hold a through-type
  state: a spring its displacement ``x = X_p - X_n`` [m] (``f = k x``, ``x' = e``), an
  inductor its current ``i`` (``f = i``, ``L i' = e``);
- dampers ``f = c e``, resistors ``e = R f``; through sources (force, current)
  ``f = -u`` (the source pushes ``u`` into its first node), across sources (velocity,
  voltage) ``e = u``;
- transformer (ratio ``n``): ``e1 = n e2``, ``f2 = -n f1``; gyrator (``r``):
  ``e1 = -r f2``, ``e2 = r f1``; voice coil (``Bl`` [N/A]; a transformer in this
  analogy): ``e_el = Bl e_mech`` (the back emf), ``f_mech = -Bl f_el`` (the force
  ``Bl i`` on its first mechanical node); piezo coupling (``Theta`` [N/V]; a gyrator
  here): ``f_el = Theta e_mech`` (the current ``Theta x'``), ``f_mech = -Theta e_el``
  (the force ``Theta V`` on its first mechanical node).

With every storage independent this is the standard normal-tree choice (capacitor-like
storages on the tree, inductor-like in the cotree) and the linear system is regular.
Dependent storages are handled, not refused: a loop of capacitor-like storages (an
inerter between two masses, capacitors in parallel) or a cut-set of inductor-like ones
(springs in series at a massless node) makes the system singular; its left null space
gives the constraints ``N xi = 0``, their derivative ``N xi' = 0`` fixes the otherwise
undetermined branch variables (the index reduction), and a loop of inductor-like
storages alone (springs closing a loop through the ground) gets its compatibility
``sum +-x = 0`` (no prestress; for inductors, no trapped flux). The state is the
independent energy variables, ``xi = T x``: the *last* storages of the state order that
a constraint ties are the dependent ones, their energies still exact through ``T``. A
constraint that ties an input to the states (a voltage source across a capacitor, a
force source at a massless node held by springs) or inputs alone (a loop of across
sources, a cut-set of through sources) would need the input's derivative: refused,
naming the elements.

States, in this order: the inductor-like storages' (``displacement_<k>_m``,
``current_<L>_A``), then the capacitor-like (``velocity_<m>_m_per_s``,
``voltage_<C>_V``), each in netlist order, without the dependent ones. Inputs, one per
source in netlist order: ``force_<f>_N``, ``velocity_<s>_m_per_s``, ``current_<s>_A``,
``voltage_<s>_V``. The SMD as ``m, k, c, f`` has the states ``[x, v]`` of
``system=smd``.

Primitives, one per element (named as the element), derived from the branch rows over
``s = [x; u]``: storages (mass, inerter: kinetic; spring: strain; capacitor: electric;
inductor: magnetic; ``1/2 C e^2``, ``1/2 k x^2``, ``1/2 L i^2``), dissipators (damper,
resistor: ``e f``), sources (``-e f``: power out of the source) and, for every two-port,
one coupling per port with the power into it: ``<name>_primary``/``_secondary``
(transformer, gyrator), ``<name>_electrical``/``_mechanical`` (voice coil),
``<name>_coupling_electrical``/``_coupling_mechanical`` plus ``<name>_capacitance``
and ``<name>_stiffness`` (piezo). A two-port's port powers sum to zero at every
instant.

Initial state (:class:`NetworkInitialConfig`): ``initial``, a value per storage
primitive (a mass' or inerter's velocity [m/s], a spring's displacement [m], a
capacitor's voltage [V], an inductor's current [A]), unnamed ones at the smallest
state the named ones allow (0 unless tied to a named one); or ``x0``, the whole state.

Disturbances (:meth:`NetworkSystem.disturbance_inputs`): a force on each mechanical node
by its name, where it is well posed and the node's velocity reads the state alone.

Bad input is one line (:class:`~pipeline.core.primitives.ModelError`): an unknown kind,
a missing, non-finite or non-positive value, wrong nodes, a floating node (one terminal
only), a node joining mechanical and electrical terminals, an undetermined quantity, a
constraint on the inputs.
"""

from __future__ import annotations

import enum
import math
import re
from dataclasses import dataclass
from typing import Any, Mapping, Optional

import numpy as np
import scipy.linalg
from omegaconf import MISSING

from pipeline.core.primitives import Kind, ModelError, PlantModel, Primitive
from pipeline.dynamics.simulate import SimulationError
from pipeline.energy.disturbance import DisturbanceInputs
from pipeline.systems.base import FieldType, RunField, SystemParts, float_list, recorded_ic_name

GROUND = "ground"
MECHANICAL = "mechanical"
ELECTRICAL = "electrical"

#: Singular values below this times the largest (of the equilibrated network equations)
#: count as zero [-]; a network's exact dependencies sit at rounding (1e-16).
RANK_TOLERANCE = 1e-10

_NAME = re.compile(r"^[A-Za-z0-9_]+$")


# --------------------------------------------------------------------- the schema
@dataclass
class ElementConfig:
    """One element of a netlist (``system.elements.<name>``)."""

    kind: str = MISSING  # mass, spring, damper, inerter, resistor, capacitor, inductor, transformer, ...
    nodes: Optional[list[str]] = None  # two-terminal elements: [p, n]; a mass: [node]
    value: Optional[float] = None  # the element's parameter (KINDS: kg, N/m, N s/m, ohm, F, H, ratio)
    primary: Optional[list[str]] = None  # transformer, gyrator: port 1 [p, n]
    secondary: Optional[list[str]] = None  # transformer, gyrator: port 2 [p, n]
    electrical: Optional[list[str]] = None  # voice_coil, piezo: electrical port [p, n]
    mechanical: Optional[list[str]] = None  # voice_coil, piezo: mechanical port [a, b]
    capacitance: Optional[float] = None  # piezo: blocked capacitance [F]
    stiffness: Optional[float] = None  # piezo: short-circuit stiffness of the stack [N/m] (optional)


@dataclass
class NetworkSystemConfig:
    """A lumped network from its netlist (module :mod:`pipeline.systems.network`)."""

    name: str = "network"
    # {name: {kind, nodes, value, ...}} in netlist order; each entry as ElementConfig (checked by
    # netlist_from_config: a dict of a dataclass would refuse a new element given on the command line)
    elements: Any = MISSING


@dataclass
class NetworkInitialConfig:
    """Initial state of a network: ``initial`` (by storage) or ``x0`` (the whole state)."""

    name: str = MISSING
    initial: Any = None  # {storage: value}: velocity m/s, displacement m, voltage V, current A
    x0: Optional[list[float]] = None  # the whole state, in the model's state order


IC_CHOICES = ("initial", "x0")


class Role(str, enum.Enum):
    """What an element's branch does in the network's equations (:data:`KINDS`)."""

    CAPACITIVE = "capacitive"  # capacitor-like storage: e = xi, C xi' = f
    INDUCTIVE = "inductive"  # inductor-like storage: f = a xi, mu xi' = e
    DISSIPATIVE = "dissipative"
    THROUGH_SOURCE = "through_source"
    ACROSS_SOURCE = "across_source"
    TWO_PORT = "two_port"


@dataclass(frozen=True)
class KindInfo:
    """One element kind: its ports (config key, domain), role, parameter and its unit."""

    ports: tuple[tuple[str, str], ...]
    role: Role
    parameter: str
    unit: str
    nonzero: bool = False  # the value may be negative (a ratio), only not zero


#: Every element kind. ``value`` is the parameter named here, in the unit given.
KINDS: dict[str, KindInfo] = {
    "mass": KindInfo((("nodes", MECHANICAL),), Role.CAPACITIVE, "mass", "kg"),
    "inerter": KindInfo((("nodes", MECHANICAL),), Role.CAPACITIVE, "inertance", "kg"),
    "spring": KindInfo((("nodes", MECHANICAL),), Role.INDUCTIVE, "stiffness", "N/m"),
    "damper": KindInfo((("nodes", MECHANICAL),), Role.DISSIPATIVE, "damping", "N s/m"),
    "capacitor": KindInfo((("nodes", ELECTRICAL),), Role.CAPACITIVE, "capacitance", "F"),
    "inductor": KindInfo((("nodes", ELECTRICAL),), Role.INDUCTIVE, "inductance", "H"),
    "resistor": KindInfo((("nodes", ELECTRICAL),), Role.DISSIPATIVE, "resistance", "ohm"),
    "force": KindInfo((("nodes", MECHANICAL),), Role.THROUGH_SOURCE, "", "N"),
    "velocity": KindInfo((("nodes", MECHANICAL),), Role.ACROSS_SOURCE, "", "m/s"),
    "current": KindInfo((("nodes", ELECTRICAL),), Role.THROUGH_SOURCE, "", "A"),
    "voltage": KindInfo((("nodes", ELECTRICAL),), Role.ACROSS_SOURCE, "", "V"),
    "transformer": KindInfo((("primary", ""), ("secondary", "")), Role.TWO_PORT, "ratio", "-", nonzero=True),
    "gyrator": KindInfo((("primary", ""), ("secondary", "")), Role.TWO_PORT, "gyration ratio", "ohm",
                        nonzero=True),
    "voice_coil": KindInfo((("electrical", ELECTRICAL), ("mechanical", MECHANICAL)), Role.TWO_PORT,
                           "force factor Bl", "N/A", nonzero=True),
    "piezo": KindInfo((("electrical", ELECTRICAL), ("mechanical", MECHANICAL)), Role.TWO_PORT,
                      "coupling Theta", "N/V", nonzero=True),
}

#: Units of each source's input and the name it gets.
_SOURCE_INPUTS = {"force": ("force", "N"), "velocity": ("velocity", "m_per_s"),
                  "current": ("current", "A"), "voltage": ("voltage", "V")}

#: The word for a branch's quantities in each domain (messages, state names).
_WORDS = {MECHANICAL: ("velocity", "force"), ELECTRICAL: ("voltage", "current")}


# --------------------------------------------------------------------- the netlist
@dataclass(frozen=True)
class Element:
    """One element as read: its kind, its ports' nodes and its parameters."""

    name: str
    kind: str
    ports: tuple[tuple[str, str], ...]  # (p, n) per port, in KINDS order
    value: float | None
    capacitance: float | None = None
    stiffness: float | None = None


@dataclass(frozen=True)
class Netlist:
    """A checked netlist: its elements in order (names unique, values valid)."""

    elements: tuple[Element, ...]


def _label(name: str) -> str:
    return f"system.elements.{name}"


def _positive(value: Any, *, label: str, what: str, unit: str, key: str = "value", nonzero: bool = False) -> float:
    if value is None:
        raise ModelError(f"{label}: give {key}, the {what} [{unit}]")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ModelError(f"{label}.{key} must be a finite number (the {what} [{unit}]), got {value!r}")
    value = float(value)
    if nonzero and value == 0.0:
        raise ModelError(f"{label}.{key} must be non-zero (the {what} [{unit}]), got 0.0")
    if not nonzero and value <= 0.0:
        raise ModelError(f"{label}.{key} must be positive (the {what} [{unit}]), got {value}")
    return value


def _port(nodes: Any, *, label: str, key: str, kind: str) -> tuple[str, str]:
    if nodes is None:
        raise ModelError(f"{label}: a {kind} needs {key}: [p, n] (two node names)")
    if isinstance(nodes, str) or not isinstance(nodes, (list, tuple)):
        raise ModelError(f"{label}.{key} must be a list of node names, got {nodes!r}")
    names = [str(n) for n in nodes]
    if kind == "mass" and len(names) == 1:
        names.append(GROUND)
    if kind in ("force", "current") and len(names) == 1:
        names.append(GROUND)
    if len(names) != 2:
        want = "[node] (a mass' other terminal is the inertial frame)" if kind == "mass" else "[p, n]"
        raise ModelError(f"{label}.{key} must name 2 nodes {want}, got {nodes!r}")
    if kind == "mass" and names[1] != GROUND:
        raise ModelError(f"{label}.nodes: a mass moves against the inertial frame: give [node] or "
                         f"[node, ground], got {nodes!r} (an inerter joins two nodes)")
    for node in names:
        if not node or not _NAME.match(node):
            raise ModelError(f"{label}.{key}: node names are letters, digits and _, got {node!r}")
    if names[0] == names[1]:
        raise ModelError(f"{label}.{key} joins node {names[0]!r} to itself")
    return names[0], names[1]


def netlist_from_config(system: NetworkSystemConfig) -> Netlist:
    """The netlist of the typed ``system`` block (the one place its elements are read).

    Raises
    ------
    ModelError
        One line naming the element and what is wrong with it.
    """
    elements_cfg = system.elements
    if not isinstance(elements_cfg, Mapping) or not elements_cfg:
        raise ModelError("system.elements must hold the netlist: {name: {kind: ..., nodes: [...], value: ...}}, "
                         f"got {elements_cfg!r}")
    elements = []
    for name, item in elements_cfg.items():
        name = str(name)
        label = _label(name)
        if not _NAME.match(name) or name == GROUND:
            raise ModelError(f"{label}: element names are letters, digits and _ (and not {GROUND!r})")
        if not isinstance(item, Mapping):
            raise ModelError(f"{label} must be a mapping {{kind: ..., nodes: [...], value: ...}}, got {item!r}")
        kind = item.get("kind")
        if kind not in KINDS:
            raise ModelError(f"{label}.kind {kind!r} is not an element kind (known: {', '.join(KINDS)})")
        info = KINDS[kind]
        used = {"kind"} | {key for key, _ in info.ports}
        ports = tuple(_port(item.get(key), label=label, key=key, kind=kind) for key, _ in info.ports)
        value = None
        if info.role in (Role.THROUGH_SOURCE, Role.ACROSS_SOURCE):
            if item.get("value") is not None:
                raise ModelError(f"{label}: a {kind} source is the controller's input and takes no value")
        else:
            value = _positive(item.get("value"), label=label, what=info.parameter, unit=info.unit,
                              nonzero=info.nonzero)
            used.add("value")
        capacitance = stiffness = None
        if kind == "piezo":
            capacitance = _positive(item.get("capacitance"), label=label, key="capacitance",
                                    what="blocked capacitance", unit="F")
            if item.get("stiffness") is not None:
                stiffness = _positive(item.get("stiffness"), label=label, key="stiffness",
                                      what="short-circuit stiffness", unit="N/m")
            used |= {"capacitance", "stiffness"}
        extra = [key for key, val in item.items() if val is not None and key not in used]
        if extra:
            raise ModelError(f"{label}: a {kind} takes no {', '.join(extra)} "
                             f"(it takes {', '.join(sorted(used - {'kind'}))})")
        elements.append(Element(name=name, kind=kind, ports=ports, value=value, capacitance=capacitance,
                                stiffness=stiffness))
    return Netlist(elements=tuple(elements))


# --------------------------------------------------------------------- branches
@dataclass(frozen=True)
class Branch:
    """One terminal pair: a two-terminal element, or one port of a two-port."""

    element: str
    label: str  # the primitive's name
    p: str
    n: str
    domain: str


@dataclass(frozen=True)
class Storage:
    """One storage's energy variable ``xi``: its branch, role and coefficients."""

    branch: int
    name: str  # primitive name
    role: Role
    coefficient: float  # energy 1/2 coefficient xi^2 [C, k or L]
    rate: float  # mu in mu xi' = y (C; spring 1; inductor L)
    through: float  # inductive: f = through xi (k; 1); unused for capacitive
    state_name: str
    domain: str


def _branches(netlist: Netlist) -> tuple[list[Branch], dict[str, str]]:
    """Every branch and each node's domain (ModelError for mixed or floating nodes)."""
    branches: list[Branch] = []
    for el in netlist.elements:
        info = KINDS[el.kind]
        if info.role != Role.TWO_PORT:
            (p, n), = el.ports
            branches.append(Branch(el.name, el.name, p, n, info.ports[0][1]))
            continue
        if el.kind in ("transformer", "gyrator"):
            labels = (f"{el.name}_primary", f"{el.name}_secondary")
        elif el.kind == "voice_coil":
            labels = (f"{el.name}_electrical", f"{el.name}_mechanical")
        else:
            labels = (f"{el.name}_coupling_electrical", f"{el.name}_coupling_mechanical")
        for (key, domain), (p, n), label in zip(info.ports, el.ports, labels):
            branches.append(Branch(el.name, label, p, n, domain or ""))
        if el.kind == "piezo":
            (ep, en), (mp, mn) = el.ports
            branches.append(Branch(el.name, f"{el.name}_capacitance", ep, en, ELECTRICAL))
            if el.stiffness is not None:
                branches.append(Branch(el.name, f"{el.name}_stiffness", mp, mn, MECHANICAL))
    # Node domains: from the terminals that have one; a transformer or gyrator port takes
    # its nodes' domain.
    domains: dict[str, tuple[str, str]] = {}
    for br in branches:
        if not br.domain:
            continue
        for node in (br.p, br.n):
            if node == GROUND:
                continue
            seen = domains.setdefault(node, (br.domain, br.element))
            if seen[0] != br.domain:
                raise ModelError(f"system.elements: node {node!r} joins {seen[0]} ({seen[1]}) and "
                                 f"{br.domain} ({br.element}) terminals; a transducer (voice_coil, piezo) "
                                 f"couples the domains")
    resolved = []
    for br in branches:
        if not br.domain:
            found = {domains[node][0] for node in (br.p, br.n) if node in domains}
            if len(found) > 1:
                raise ModelError(f"system.elements.{br.element}: port {br.label} joins a mechanical and an "
                                 f"electrical node")
            br = Branch(br.element, br.label, br.p, br.n, found.pop() if found else ELECTRICAL)
            for node in (br.p, br.n):
                if node != GROUND:
                    domains.setdefault(node, (br.domain, br.element))
        resolved.append(br)
    # A node with one terminal carries nothing through it: the element there is left
    # dangling (its other quantity undetermined or zero).
    count: dict[str, list[str]] = {}
    for br in resolved:
        for node in (br.p, br.n):
            if node != GROUND:
                count.setdefault(node, []).append(br.element)
    for node, users in count.items():
        if len(users) == 1:
            raise ModelError(f"system.elements: node {node!r} is floating: only {users[0]} connects to it "
                             f"(join it to another element or to {GROUND})")
    return resolved, {node: dom for node, (dom, _) in domains.items()}


# --------------------------------------------------------------------- assembly
@dataclass(frozen=True)
class Network:
    """The assembled network: its state model and every branch's rows over ``s = [x; u]``.

    Attributes
    ----------
    netlist : Netlist
    branches : list of Branch
    storages : list of Storage
        Every storage's energy variable, in state order (dependent ones included).
    independent : list of int
        Indices into ``storages`` of the states.
    transform : ndarray, shape (n_storages, n)
        ``xi = T x``.
    across, through : ndarray, shape (n_branches, n + m)
        Each branch's ``e`` and ``f`` rows over ``s``.
    a, b : ndarray
        ``x' = A x + B u``.
    sources : list of int
        Branch index of each input, in input order.
    input_names : tuple of str
    disturbance_nodes : tuple of str
        The mechanical nodes an external force can be put on (:meth:`NetworkSystem.disturbance_inputs`).
    disturbance_matrix : ndarray, shape (n, d)
        ``E``: the state's rate per newton on each of those nodes.
    disturbance_velocity : ndarray, shape (d, n)
        Each node's velocity over the state [m/s].
    """

    netlist: Netlist
    branches: list
    storages: list
    independent: list
    transform: np.ndarray
    across: np.ndarray
    through: np.ndarray
    a: np.ndarray
    b: np.ndarray
    sources: list
    input_names: tuple
    disturbance_nodes: tuple = ()
    disturbance_matrix: np.ndarray | None = None
    disturbance_velocity: np.ndarray | None = None

    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(self.storages[i].state_name for i in self.independent)

    @property
    def dependent(self) -> list[str]:
        return [s.name for i, s in enumerate(self.storages) if i not in self.independent]


def _storages(netlist: Netlist, branches: list[Branch]) -> list[Storage]:
    by_label = {br.label: i for i, br in enumerate(branches)}
    inductive, capacitive = [], []
    for el in netlist.elements:
        info = KINDS[el.kind]
        items = []
        if info.role in (Role.CAPACITIVE, Role.INDUCTIVE):
            items.append((el.name, el.kind, el.value))
        if el.kind == "piezo":
            items.append((f"{el.name}_capacitance", "capacitor", el.capacitance))
            if el.stiffness is not None:
                items.append((f"{el.name}_stiffness", "spring", el.stiffness))
        for label, kind, value in items:
            index = by_label[label]
            if kind in ("mass", "inerter"):
                capacitive.append(Storage(index, label, Role.CAPACITIVE, value, value, 0.0,
                                          f"velocity_{label}_m_per_s", MECHANICAL))
            elif kind == "capacitor":
                capacitive.append(Storage(index, label, Role.CAPACITIVE, value, value, 0.0,
                                          f"voltage_{label}_V", ELECTRICAL))
            elif kind == "spring":
                inductive.append(Storage(index, label, Role.INDUCTIVE, value, 1.0, value,
                                         f"displacement_{label}_m", MECHANICAL))
            else:  # inductor
                inductive.append(Storage(index, label, Role.INDUCTIVE, value, value, 1.0,
                                         f"current_{label}_A", ELECTRICAL))
    return inductive + capacitive


def _equilibrate(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row and column scalings (powers of 2, so exact) that bring every row's and
    column's largest entry near 1."""
    rows = np.ones(matrix.shape[0])
    cols = np.ones(matrix.shape[1])
    scaled = matrix.copy()
    for _ in range(3):
        big = np.abs(scaled).max(axis=1)
        r = np.where(big > 0, 2.0 ** -np.round(np.log2(np.where(big > 0, big, 1.0))), 1.0)
        scaled *= r[:, None]
        rows *= r
        big = np.abs(scaled).max(axis=0)
        c = np.where(big > 0, 2.0 ** -np.round(np.log2(np.where(big > 0, big, 1.0))), 1.0)
        scaled *= c[None, :]
        cols *= c
    return rows, cols


def _null_rank(matrix: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
    """Rank, left null space (rows) and right null space (columns) of an equilibrated
    matrix by its SVD (:data:`RANK_TOLERANCE`)."""
    if matrix.size == 0:
        return 0, np.eye(matrix.shape[0]), np.eye(matrix.shape[1])
    u, s, vt = scipy.linalg.svd(matrix)
    top = s[0] if s.size else 0.0
    rank = int(np.sum(s > RANK_TOLERANCE * top)) if top > 0 else 0
    return rank, u[:, rank:].T, vt[rank:].T


def _names_of(values: np.ndarray, names: list[str]) -> list[str]:
    scale = np.abs(values).max() if values.size else 0.0
    return [names[i] for i in np.flatnonzero(np.abs(values) > 1e-8 * scale)] if scale > 0 else []


def assemble(netlist: Netlist) -> Network:
    """The network's state model and branch rows (module docstring, "Formulation").

    Raises
    ------
    ModelError
        A floating node, a node joining both domains, a constraint that ties the inputs
        (a loop of across sources and capacitor-like storages, a cut-set of through
        sources and inductor-like storages), or a quantity the network leaves undetermined.
    """
    branches, _ = _branches(netlist)
    storages = _storages(netlist, branches)
    if not storages:
        raise ModelError("system.elements: the netlist stores no energy (give a mass, inerter, spring, capacitor, "
                         "inductor or piezo): it has no state to simulate")
    elements = {el.name: el for el in netlist.elements}
    n_br = len(branches)
    sources = [i for i, br in enumerate(branches)
               if KINDS[elements[br.element].kind].role in (Role.THROUGH_SOURCE, Role.ACROSS_SOURCE)]
    n_xi, n_u = len(storages), len(sources)

    # Potentials: every non-ground node, less one reference per part not reaching ground.
    nodes = []
    for br in branches:
        for node in (br.p, br.n):
            if node != GROUND and node not in nodes:
                nodes.append(node)
    parent = {node: node for node in [*nodes, GROUND]}

    def find(node: str) -> str:
        while parent[node] != node:
            parent[node] = parent[parent[node]]
            node = parent[node]
        return node

    for br in branches:
        parent[find(br.p)] = find(br.n)
    references = {}
    for node in nodes:
        root = find(node)
        if root != find(GROUND):
            references.setdefault(root, node)
    free = [node for node in nodes if node not in references.values()]
    col_phi = {node: i for i, node in enumerate(free)}
    n_w = len(free) + 2 * n_br

    def e_col(b: int) -> int:
        return len(free) + b

    def f_col(b: int) -> int:
        return len(free) + n_br + b

    unknowns = [f"the {_WORDS[_node_domain(node, branches)][0]} of node {node}" for node in free]
    unknowns += [f"the {_WORDS[br.domain][0]} across {br.label}" for br in branches]
    unknowns += [f"the {_WORDS[br.domain][1]} through {br.label}" for br in branches]

    rows_h, rows_k, rows_l = [], [], []

    def equation(h: dict[int, float], *, k: dict[int, float] | None = None,
                 u: dict[int, float] | None = None) -> None:
        row = np.zeros(n_w)
        for col, val in h.items():
            row[col] += val
        rk, ru = np.zeros(n_xi), np.zeros(n_u)
        for col, val in (k or {}).items():
            rk[col] += val
        for col, val in (u or {}).items():
            ru[col] += val
        rows_h.append(row)
        rows_k.append(rk)
        rows_l.append(ru)

    # KVL per branch: e - phi_p + phi_n = 0.
    for b, br in enumerate(branches):
        h = {e_col(b): 1.0}
        if br.p in col_phi:
            h[col_phi[br.p]] = h.get(col_phi[br.p], 0.0) - 1.0
        if br.n in col_phi:
            h[col_phi[br.n]] = h.get(col_phi[br.n], 0.0) + 1.0
        equation(h)
    # KCL at every node (the through variable leaves p, enters n).
    for node in nodes:
        h = {}
        for b, br in enumerate(branches):
            if br.p == node:
                h[f_col(b)] = h.get(f_col(b), 0.0) + 1.0
            if br.n == node:
                h[f_col(b)] = h.get(f_col(b), 0.0) - 1.0
        equation(h)
    # Element laws.
    storage_of = {s.branch: i for i, s in enumerate(storages)}
    source_of = {b: j for j, b in enumerate(sources)}
    by_label = {br.label: b for b, br in enumerate(branches)}
    for b, br in enumerate(branches):
        el = elements[br.element]
        role = KINDS[el.kind].role
        if b in storage_of:
            st = storages[storage_of[b]]
            if st.role == Role.CAPACITIVE:
                equation({e_col(b): 1.0}, k={storage_of[b]: 1.0})
            else:
                equation({f_col(b): 1.0}, k={storage_of[b]: st.through})
        elif role == Role.DISSIPATIVE:
            if el.kind == "damper":
                equation({f_col(b): 1.0, e_col(b): -el.value})
            else:
                equation({e_col(b): 1.0, f_col(b): -el.value})
        elif role == Role.THROUGH_SOURCE:
            equation({f_col(b): 1.0}, u={source_of[b]: -1.0})
        elif role == Role.ACROSS_SOURCE:
            equation({e_col(b): 1.0}, u={source_of[b]: 1.0})
    for el in netlist.elements:
        if KINDS[el.kind].role != Role.TWO_PORT:
            continue
        if el.kind in ("transformer", "gyrator"):
            one, two = by_label[f"{el.name}_primary"], by_label[f"{el.name}_secondary"]
        elif el.kind == "voice_coil":
            one, two = by_label[f"{el.name}_electrical"], by_label[f"{el.name}_mechanical"]
        else:
            one, two = by_label[f"{el.name}_coupling_electrical"], by_label[f"{el.name}_coupling_mechanical"]
        g = el.value
        if el.kind in ("transformer", "voice_coil"):
            laws = ({e_col(one): 1.0, e_col(two): -g}, {f_col(two): 1.0, f_col(one): g})
        elif el.kind == "gyrator":
            laws = ({e_col(one): 1.0, f_col(two): g}, {e_col(two): 1.0, f_col(one): -g})
        else:  # piezo coupling: f_el = Theta e_mech, f_mech = -Theta e_el
            laws = ({f_col(one): 1.0, e_col(two): -g}, {f_col(two): 1.0, e_col(one): g})
        for law in laws:
            equation(law)

    h = np.array(rows_h).reshape(len(rows_h), n_w)
    k = np.array(rows_k).reshape(len(rows_k), n_xi)
    lu = np.array(rows_l).reshape(len(rows_l), n_u)
    r_scale, c_scale = _equilibrate(h)
    hs = h * r_scale[:, None] * c_scale[None, :]
    rank, left, _ = _null_rank(hs)

    # Constraints: left null vectors nu (nu^T H = 0) give nu^T (K xi + L u) = 0. Each
    # entry is judged against its own column (nu has unit norm over the equilibrated
    # rows): a redundancy, such as the KCL rows of a part that does not reach ground,
    # leaves rounding only; a real constraint ties a storage or input at its own size.
    nk = left @ (k * r_scale[:, None])
    nl = left @ (lu * r_scale[:, None])
    nk = np.where(np.abs(nk) > 1e-9 * _column_scale(k * r_scale[:, None]), nk, 0.0)
    nl = np.where(np.abs(nl) > 1e-9 * _column_scale(lu * r_scale[:, None]), nl, 0.0)
    if np.any(nl):
        _refuse_input_constraint(nk=nk, nl=nl, storages=storages, sources=sources, branches=branches,
                                 elements=elements)
    constraints = nk[np.any(nk, axis=1)]
    dae = constraints
    constraints = np.vstack([dae, _inductive_loops(storages, branches)])

    # Independent states: the last storages tied by a constraint are the dependent ones.
    independent, transform = _reduce(constraints, n_xi)
    n_x = len(independent)

    # The branch variables: [H; N M^-1 Y] w = [K T, L; 0, 0] s.
    rate = np.array([s.rate for s in storages])
    ymat = np.zeros((n_xi, n_w))  # y: f of capacitive, e of inductive storages
    for i, st in enumerate(storages):
        ymat[i, f_col(st.branch) if st.role == Role.CAPACITIVE else e_col(st.branch)] = 1.0
    derivative = (dae / rate[None, :]) @ ymat if dae.size else np.zeros((0, n_w))
    stacked = np.vstack([h, derivative])
    rhs = np.zeros((stacked.shape[0], n_x + n_u))
    rhs[:h.shape[0], :n_x] = k @ transform
    rhs[:h.shape[0], n_x:] = lu
    r_scale, c_scale = _equilibrate(stacked)
    scaled = stacked * r_scale[:, None] * c_scale[None, :]
    rank, _, right = _null_rank(scaled)
    if rank < n_w:
        missing = _names_of(np.abs(right).max(axis=1), unknowns)
        raise ModelError(f"system.elements: the network does not determine {', '.join(missing[:6])} "
                         f"(an element or node is held by nothing that fixes it: add a mass, a damper or a "
                         f"path to {GROUND})")
    w = _solve(scaled, rhs * r_scale[:, None]) * c_scale[:, None]
    residual = np.abs(stacked @ w - rhs).max(initial=0.0)
    if residual > 1e-8 * max(1.0, float(np.abs(rhs).max(initial=0.0))):
        raise ModelError("system.elements: the network's equations are inconsistent (residual "
                         f"{residual:.3g}); its storages and sources over-constrain each other")
    across = w[len(free):len(free) + n_br]
    through = w[len(free) + n_br:]
    rates = (ymat @ w) / rate[:, None]  # xi' over s
    a = rates[independent, :n_x]
    b = rates[independent, n_x:]
    names = []
    for b_index in sources:
        kind = elements[branches[b_index].element].kind
        word, unit = _SOURCE_INPUTS[kind]
        names.append(f"{word}_{branches[b_index].label}_{unit}")

    # Disturbances: an external force into each mechanical node, as a force source from
    # ground would push it (KCL's right side), where that is well posed (no constraint
    # ties it: not at a massless node held by springs alone) and the node's velocity
    # reads the state only (the power is then w v = w C_w x).
    mech = [node for node in nodes if _node_domain(node, branches) == MECHANICAL and node in col_phi]
    offered, matrix, velocity = [], [], []
    if mech:
        kcl = {node: n_br + nodes.index(node) for node in mech}
        posed = [node for node in mech if np.abs(left[:, kcl[node]]).max(initial=0.0) <= 1e-9]
        if posed:
            rhs_d = np.zeros((stacked.shape[0], len(posed)))
            for j, node in enumerate(posed):
                rhs_d[kcl[node], j] = 1.0
            w_d = _solve(scaled, rhs_d * r_scale[:, None]) * c_scale[:, None]
            rates_d = (ymat @ w_d) / rate[:, None]
            for j, node in enumerate(posed):
                row, feed = w[col_phi[node]], np.r_[w[col_phi[node], n_x:], w_d[col_phi[node]]]
                if np.abs(feed).max(initial=0.0) > 1e-12 * max(float(np.abs(row[:n_x]).max(initial=0.0)), 1e-300):
                    continue
                offered.append(node)
                matrix.append(rates_d[independent, j])
                velocity.append(row[:n_x])
    return Network(netlist=netlist, branches=branches, storages=storages, independent=independent,
                   transform=transform, across=across, through=through, a=a, b=b, sources=sources,
                   input_names=tuple(names), disturbance_nodes=tuple(offered),
                   disturbance_matrix=np.array(matrix).reshape(len(offered), n_x).T,
                   disturbance_velocity=np.array(velocity).reshape(len(offered), n_x))


def _column_scale(matrix: np.ndarray) -> np.ndarray:
    """Each column's largest magnitude (1 for a zero column), shape (1, n)."""
    big = np.abs(matrix).max(axis=0, initial=0.0)
    return np.where(big > 0, big, 1.0)[None, :]


def _solve(matrix: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """The solution of a consistent system of full column rank: a maximal set of
    independent rows (QR with pivoting), then LU with partial pivoting and one step of
    refinement with the residual in extended precision. Elimination keeps the network's
    exact zeros and ratios (a velocity that does not depend on a stiff spring's
    displacement gets 0, not a rounding of the spring's force), which an orthogonal
    least-squares solve smears over every component."""
    n = matrix.shape[1]
    if matrix.shape[0] > n:
        _, _, order = scipy.linalg.qr(matrix.T, pivoting=True, mode="economic")
        rows = np.sort(order[:n])
        matrix, rhs = matrix[rows], rhs[rows]
    factors = scipy.linalg.lu_factor(matrix)
    w = scipy.linalg.lu_solve(factors, rhs)
    residual = rhs.astype(np.longdouble) - matrix.astype(np.longdouble) @ w.astype(np.longdouble)
    return w + scipy.linalg.lu_solve(factors, residual.astype(float))


def _node_domain(node: str, branches: list[Branch]) -> str:
    for br in branches:
        if node in (br.p, br.n):
            return br.domain
    return MECHANICAL


def _inductive_loops(storages: list[Storage], branches: list[Branch]) -> np.ndarray:
    """Compatibility of loops made of inductor-like storages only: around each, the
    displacements (springs) or fluxes ``L i`` (inductors) sum to zero."""
    n_xi = len(storages)
    rows = []
    # Spanning forest of the inductive branches; each branch closing a cycle gives a row.
    adjacency: dict[str, list[tuple[str, int, int]]] = {}

    def path(start: str, goal: str) -> list[tuple[int, int]] | None:
        """Storages (with signs p->n) on the forest path from start to goal."""
        seen = {start: []}
        queue = [start]
        while queue:
            node = queue.pop(0)
            if node == goal:
                return seen[node]
            for nxt, index, sign in adjacency.get(node, []):
                if nxt not in seen:
                    seen[nxt] = seen[node] + [(index, sign)]
                    queue.append(nxt)
        return None

    for i, st in enumerate(storages):
        if st.role != Role.INDUCTIVE:
            continue
        br = branches[st.branch]
        route = path(br.n, br.p)
        if route is not None:
            # The loop p -> n through the branch, then back n -> p along the forest.
            row = np.zeros(n_xi)
            flux = 1.0 if st.domain == MECHANICAL else st.coefficient
            row[i] += flux
            for index, sign in route:
                other = storages[index]
                row[index] += sign * (1.0 if other.domain == MECHANICAL else other.coefficient)
            rows.append(row)
            continue
        adjacency.setdefault(br.p, []).append((br.n, i, 1))
        adjacency.setdefault(br.n, []).append((br.p, i, -1))
    return np.array(rows).reshape(-1, n_xi)


def _reduce(constraints: np.ndarray, n_xi: int) -> tuple[list[int], np.ndarray]:
    """The independent storages and ``T`` with ``xi = T x`` on ``N xi = 0``; the
    dependent ones are chosen from the end of the state order."""
    if constraints.size == 0:
        return list(range(n_xi)), np.eye(n_xi)
    rows, _ = _equilibrate(constraints)
    scaled = constraints * rows[:, None]
    rank = _null_rank(scaled)[0]
    top = float(scipy.linalg.svdvals(scaled)[0])
    dependent: list[int] = []
    for i in reversed(range(n_xi)):
        if len(dependent) == rank:
            break
        trial = dependent + [i]
        values = scipy.linalg.svdvals(scaled[:, trial])
        if int(np.sum(values > RANK_TOLERANCE * top)) == len(trial):
            dependent = trial
    independent = [i for i in range(n_xi) if i not in dependent]
    transform = np.zeros((n_xi, len(independent)))
    transform[independent, range(len(independent))] = 1.0
    if dependent:
        sol, *_ = scipy.linalg.lstsq(scaled[:, dependent], -scaled[:, independent])
        transform[dependent, :] = sol
    return independent, transform


def _refuse_input_constraint(*, nk, nl, storages, sources, branches, elements) -> None:
    combo = scipy.linalg.svd(nl)[0][:, 0]  # the combination of constraints that ties the inputs most
    ties_states = combo @ nk
    ties_inputs = combo @ nl
    src = _names_of(ties_inputs, [branches[b].label for b in sources])
    sto = [st.name for st, value in zip(storages, ties_states)
           if abs(value) > 1e-9 * float(np.abs(ties_states).max(initial=0.0))]
    kinds = {KINDS[elements[branches[b].element].kind].role for b in sources if branches[b].label in src}
    shape = "loop" if kinds == {Role.ACROSS_SOURCE} else ("cut-set" if kinds == {Role.THROUGH_SOURCE}
                                                          else "loop or cut-set")
    if sto:
        kind = "capacitor-like storages (masses, inerters, capacitors)" if shape == "loop" else \
            "inductor-like storages (springs, inductors)"
        raise ModelError(f"system.elements: the sources {', '.join(src)} and the {kind} {', '.join(sto)} form a "
                         f"{shape}, which fixes a state by an input (it would need the input's derivative); "
                         f"put a damper or resistor in it")
    raise ModelError(f"system.elements: the sources {', '.join(src)} form a {shape} of sources, which "
                     f"constrains the inputs themselves")


# --------------------------------------------------------------------- the model
_DESCRIPTIONS = {
    "mass": "mass: kinetic energy 1/2 m v^2",
    "inerter": "inerter: kinetic energy 1/2 b (v_p - v_n)^2",
    "spring": "spring: strain energy 1/2 k x^2",
    "capacitor": "capacitor: electric energy 1/2 C v^2",
    "inductor": "inductor: magnetic energy 1/2 L i^2",
    "damper": "damper: dissipates c (v_p - v_n)^2",
    "resistor": "resistor: dissipates R i^2",
    "force": "force source: u (v_p - v_n) out of the source",
    "velocity": "velocity source: u times the force it delivers, out of the source",
    "current": "current source: u (v_p - v_n) out of the source",
    "voltage": "voltage source: u times the current out of its + terminal",
}


def _port_rows(domain: str, e: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(effort, flow) of a branch in the bond-graph sense: force and velocity, voltage and
    current."""
    return (f, e) if domain == MECHANICAL else (e, f)


def network_model(network: Network) -> PlantModel:
    """The plant and one primitive per element (per port of a two-port), over ``s = [x; u]``.

    Returns
    -------
    PlantModel
        States and inputs named as the module docstring says; primitives in netlist order.
    """
    n_x, n_u = network.a.shape[0], network.b.shape[1]
    generator = np.zeros((n_x + n_u, n_x + n_u))
    generator[:n_x, :n_x] = network.a
    generator[:n_x, n_x:] = network.b
    elements = {el.name: el for el in network.netlist.elements}
    storage_of = {st.branch: (i, st) for i, st in enumerate(network.storages)}
    primitives = []
    for index, br in enumerate(network.branches):
        el = elements[br.element]
        role = KINDS[el.kind].role
        e, f = network.across[index], network.through[index]
        if index in storage_of:
            i, st = storage_of[index]
            row = np.concatenate([network.transform[i], np.zeros(n_u)])
            kind = el.kind if br.label == el.name else ("capacitor" if st.domain == ELECTRICAL else "spring")
            primitives.append(Primitive.storage_element(
                name=br.label, domain=br.domain, energy=st.coefficient * np.outer(row, row), generator=generator,
                description=_DESCRIPTIONS[kind] + ("" if br.label == el.name else f" (piezo {el.name})")))
        elif role == Role.DISSIPATIVE:
            effort, flow = _port_rows(br.domain, e, f)
            primitives.append(Primitive.from_port(name=br.label, kind=Kind.DISSIPATOR, domain=br.domain,
                                                  effort=effort, flow=flow, description=_DESCRIPTIONS[el.kind]))
        elif role in (Role.THROUGH_SOURCE, Role.ACROSS_SOURCE):
            effort, flow = _port_rows(br.domain, e, -f)
            primitives.append(Primitive.from_port(name=br.label, kind=Kind.SOURCE, domain=br.domain,
                                                  effort=effort, flow=flow, description=_DESCRIPTIONS[el.kind]))
        else:
            effort, flow = _port_rows(br.domain, e, f)
            primitives.append(Primitive.from_port(
                name=br.label, kind=Kind.COUPLING, domain=br.domain, effort=effort, flow=flow,
                description=f"{el.kind.replace('_', ' ')} {el.name}: power into its {br.label[len(el.name) + 1:]} "
                            f"port (its ports' powers sum to zero)"))
    names = [p.name for p in primitives]
    clash = sorted({name for name in names if names.count(name) > 1})
    if clash:
        raise ModelError(f"system.elements: the primitive name {clash[0]!r} is used twice (a piezo's parts are "
                         f"<name>_capacitance, <name>_stiffness, <name>_coupling_*; rename one element)")
    return PlantModel(
        name="network",
        a=network.a,
        b=network.b,
        state_names=network.state_names,
        input_names=network.input_names,
        primitives=tuple(primitives),
        parameters={
            "n_elements": len(network.netlist.elements),
            "n_nodes": len({n for br in network.branches for n in (br.p, br.n) if n != GROUND}),
            "element_names": [el.name for el in network.netlist.elements],
            "element_kinds": [el.kind for el in network.netlist.elements],
            "dependent_storages": network.dependent or None,
        },
    )


# --------------------------------------------------------------------- initial state
def initial_state(*, network: Network, ic: NetworkInitialConfig) -> np.ndarray:
    """The initial state named by ``ic`` (``initial`` by storage, or ``x0``).

    Raises
    ------
    SimulationError
        One line: neither or both given, an unknown storage, a wrong ``x0`` length,
        values that break a constraint between dependent storages.
    """
    n_x = len(network.independent)
    given = [key for key in IC_CHOICES if getattr(ic, key) is not None]
    if len(given) != 1:
        names = ", ".join(st.name for st in network.storages)
        raise SimulationError(f"ic: give exactly one of ic.initial ({{storage: value}}, storages: {names}) and "
                              f"ic.x0 ({n_x} values, {', '.join(network.state_names)})")
    if given[0] == "x0":
        x0 = float_list(ic.x0, label="ic.x0")
        if x0.shape != (n_x,):
            raise SimulationError(f"ic.x0 must hold {n_x} values [{', '.join(network.state_names)}], got {x0.size}")
        return x0
    values = ic.initial
    if not isinstance(values, Mapping):
        raise SimulationError(f"ic.initial must map storages to values, got {values!r}")
    index = {st.name: i for i, st in enumerate(network.storages)}
    rows, targets = [], []
    for name, value in values.items():
        if name not in index:
            raise SimulationError(f"ic.initial: no storage {name!r} in the netlist (storages: "
                                  f"{', '.join(index) or 'none'})")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise SimulationError(f"ic.initial.{name} must be a finite number, got {value!r}")
        rows.append(network.transform[index[name]])
        targets.append(float(value))
    if not rows:
        return np.zeros(n_x)
    matrix, target = np.array(rows), np.array(targets)
    x0, *_ = scipy.linalg.lstsq(matrix, target)  # the smallest state the named values allow
    if np.abs(matrix @ x0 - target).max() > 1e-9 * max(1.0, float(np.abs(target).max())):
        tied = [name for name in values if index[name] not in network.independent] or list(values)
        raise SimulationError(f"ic.initial: the values of {', '.join(values)} break the constraints between the "
                              f"storages ({', '.join(tied)} follow from the others: "
                              f"{', '.join(network.dependent)} are dependent)")
    return x0


# --------------------------------------------------------------------- the plug-in
class NetworkSystem:
    """A lumped network from its netlist as a :class:`~pipeline.systems.base.System`."""

    name = "network"
    config_schema = NetworkSystemConfig
    ic_schema = NetworkInitialConfig
    default_design = "dlqr"
    run_fields = (
        RunField("n_elements", FieldType.INT, "elements of the netlist"),
        RunField("n_nodes", FieldType.INT, "nodes of the netlist, ground not counted"),
        RunField("element_names", FieldType.TEXT_LIST, "the elements, in netlist order"),
        RunField("element_kinds", FieldType.TEXT_LIST, "each element's kind (mass, spring, ...)"),
        RunField("dependent_storages", FieldType.TEXT_LIST,
                 "storages whose state follows from the others' (capacitor loops, inductor cut-sets, spring loops)"),
    )
    stage_tables: dict = {}

    def build(self, *, system: NetworkSystemConfig, ic: NetworkInitialConfig) -> SystemParts:
        network = assemble(netlist_from_config(system))
        x0 = initial_state(network=network, ic=ic)
        (choice,) = [key for key in IC_CHOICES if getattr(ic, key) is not None]
        ic_name = recorded_ic_name(name=ic.name, choice=choice, option_choices={})
        return SystemParts(model=network_model(network), x0=x0, ic_name=ic_name, context=network)

    def postprocess(self, *, parts: SystemParts, loop_energy: Any, trajectory: Any, ledger: Any) -> None:
        """A network adds nothing to the generic ledger."""
        return None

    def disturbance_inputs(self, *, disturbance: Any, parts: SystemParts) -> DisturbanceInputs:
        """An external force [N] on each mechanical node whose velocity reads the state
        alone (a node with a mass, or tied to one), named by the node (``floor2``): as
        a force source from ground would push it."""
        network: Network = parts.context
        return DisturbanceInputs(names=network.disturbance_nodes, matrix=network.disturbance_matrix,
                                 velocity=network.disturbance_velocity)


SYSTEM = NetworkSystem()
