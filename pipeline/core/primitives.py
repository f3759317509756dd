"""Energy primitives: the components of a model and the ports they expose.

Every model in the project is linear, and every port's power is a quadratic form of the
plant's *signal vector* ``s = [x; u]`` (states then inputs, see "Conventions" in
docs/concepts.md). A primitive therefore declares

- its role (``kind``): ``storage`` (capacitor, inertia), ``dissipator`` (resistor,
  damper), ``source`` (effort or flow source), ``coupling`` (a multiport that converts
  power between ports or domains; not part of the balance) or ``aggregate`` (a sum of
  other primitives reported for convenience; not part of the balance);
- its ``domain`` (``mechanical``, ``electrical`` or ``electromechanical``);
- its power matrix ``Q`` (symmetric, shape ``(n + m, n + m)``) so that the power is
  ``P = s^T Q s`` [W]; for a port this is built from its effort and flow rows;
- for storage, its energy matrix ``S`` so that the stored energy is ``W = 1/2 s^T S s``
  [J].

Sign convention (the thesis'): power is positive *into* storage, dissipators and
couplings, and positive *out of* sources. The conservation identity of a model is then

    sum(Q, storage) + sum(Q, dissipator) - sum(Q, source) = 0

as a matrix identity, checked by :func:`check_conservation` before any simulation.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field, replace

import numpy as np



class Kind(str, enum.Enum):
    """Role of a primitive in the energy balance."""

    STORAGE = "storage"
    DISSIPATOR = "dissipator"
    SOURCE = "source"
    COUPLING = "coupling"
    AGGREGATE = "aggregate"

    @property
    def balance_sign(self) -> int:
        """Sign with which the primitive's power enters the balance (0: not at all)."""
        return _BALANCE_SIGNS.get(self, 0)


#: Kept outside the enum (members cannot hold a table); a ledger asks for every
#: primitive's sign on each new loop.
_BALANCE_SIGNS = {Kind.STORAGE: 1, Kind.DISSIPATOR: 1, Kind.SOURCE: -1}


class ModelError(ValueError):
    """A model's parameters are physically impossible or inconsistent."""


def symmetrize(matrix: np.ndarray) -> np.ndarray:
    """Return the symmetric part ``(M + M^T) / 2`` of a square matrix."""
    matrix = np.asarray(matrix, dtype=float)
    return 0.5 * (matrix + matrix.T)


def port_power_matrix(effort: np.ndarray, flow: np.ndarray) -> np.ndarray:
    """Power matrix of a port whose effort and flow are linear in the signal vector.

    Parameters
    ----------
    effort, flow : array_like, shape (n + m,)
        Rows with ``e = effort @ s`` and ``f = flow @ s``.

    Returns
    -------
    Q : ndarray, shape (n + m, n + m)
        Symmetric matrix with ``e * f = s^T Q s``.
    """
    effort = np.asarray(effort, dtype=float).ravel()
    flow = np.asarray(flow, dtype=float).ravel()
    return symmetrize(np.outer(effort, flow))


@dataclass(frozen=True)
class Primitive:
    """One component of a model, seen through its power.

    Parameters
    ----------
    name : str
        Identifier used in the ledger (``snake_case``, unique within a model).
    kind : Kind
        Role in the balance.
    domain : str
        ``mechanical``, ``electrical`` or ``electromechanical``.
    power : ndarray, shape (n + m, n + m)
        Symmetric power matrix, ``P = s^T Q s`` [W].
    storage : ndarray or None, shape (n + m, n + m)
        Energy matrix of a storage primitive, ``W = 1/2 s^T S s`` [J].
    description : str
        One line for people: what the component is.
    effort, flow : ndarray or None, shape (n + m,)
        The port's effort and flow rows when the primitive was built from a port (kept
        so that channels such as a current can be recorded and integrated).
    """

    name: str
    kind: Kind
    domain: str
    power: np.ndarray
    storage: np.ndarray | None = None
    description: str = ""
    effort: np.ndarray | None = field(default=None, repr=False)
    flow: np.ndarray | None = field(default=None, repr=False)

    @classmethod
    def from_port(
        cls,
        *,
        name: str,
        kind: Kind,
        domain: str,
        effort: np.ndarray,
        flow: np.ndarray,
        storage: np.ndarray | None = None,
        description: str = "",
    ) -> "Primitive":
        """Build a primitive from its effort and flow rows over the signal vector."""
        effort = np.asarray(effort, dtype=float).ravel()
        flow = np.asarray(flow, dtype=float).ravel()
        return cls(
            name=name,
            kind=Kind(kind),
            domain=domain,
            power=port_power_matrix(effort, flow),
            storage=None if storage is None else symmetrize(storage),
            description=description,
            effort=effort,
            flow=flow,
        )

    @classmethod
    def storage_element(
        cls,
        *,
        name: str,
        domain: str,
        energy: np.ndarray,
        generator: np.ndarray,
        description: str = "",
    ) -> "Primitive":
        """Build a storage primitive from its energy matrix.

        Parameters
        ----------
        energy : ndarray, shape (n + m, n + m)
            ``S`` with stored energy ``W = 1/2 s^T S s`` [J].
        generator : ndarray, shape (n + m, n + m)
            ``s' = G s`` with inputs held (:attr:`PlantModel.signal_generator`); the power
            is ``dW/dt = s^T sym(S G) s`` [W].
        """
        energy = symmetrize(energy)
        return cls(
            name=name,
            kind=Kind.STORAGE,
            domain=domain,
            power=symmetrize(energy @ np.asarray(generator, dtype=float)),
            storage=energy,
            description=description,
        )


@dataclass(frozen=True)
class PlantModel:
    """A linear plant ``x' = A x + B u`` and its primitives over ``s = [x; u]``.

    Parameters
    ----------
    name : str
        Model name (``smd``, ``bpe``, ...).
    a : ndarray, shape (n, n)
        State matrix [1/s].
    b : ndarray, shape (n, m)
        Input matrix (``m`` may be 0 for an autonomous model).
    state_names : tuple of str, length n
        Column-safe state names with SI units (``position_m``, ``velocity_m_per_s``).
    input_names : tuple of str, length m
        Input names with units (``force_N``).
    primitives : tuple of Primitive
        Every component, over the signal vector ``s = [x; u]``.
    parameters : dict
        The physical parameters the model was built from (for the runs table).
    """

    name: str
    a: np.ndarray
    b: np.ndarray
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    primitives: tuple[Primitive, ...]
    parameters: dict = field(default_factory=dict)

    @property
    def n_states(self) -> int:
        return self.a.shape[0]

    @property
    def n_inputs(self) -> int:
        return self.b.shape[1]

    @property
    def signal_generator(self) -> np.ndarray:
        """``[[A, B], [0, 0]]``, shape (n + m, n + m): ``s' `` with inputs held."""
        n, m = self.n_states, self.n_inputs
        gen = np.zeros((n + m, n + m))
        gen[:n, :n] = self.a
        gen[:n, n:] = self.b
        return gen

    def primitive(self, name: str) -> Primitive:
        """Return the primitive called ``name``."""
        for prim in self.primitives:
            if prim.name == name:
                return prim
        raise KeyError(name)

    def with_inputs_at_zero(self) -> "PlantModel":
        """The model as it is when its inputs are always zero (no controller): without
        the primitives whose power reads the inputs only (``Q``'s state block zero, the
        rest not: the actuators' force sources), which then carry no power.

        A primitive whose power is zero through and through (a damper of coefficient 0)
        is kept: it is part of the structure, not of the control.
        """
        n = self.n_states

        def input_only(prim: Primitive) -> bool:
            return bool(np.any(prim.power)) and not np.any(prim.power[:n, :n])

        kept = tuple(p for p in self.primitives if not input_only(p))
        return self if len(kept) == len(self.primitives) else replace(self, primitives=kept)


@dataclass(frozen=True)
class ConservationReport:
    """Result of :func:`check_conservation` (relative errors, dimensionless)."""

    balance_error: float
    storage_errors: dict[str, float]
    tolerance: float

    @property
    def ok(self) -> bool:
        worst = max([self.balance_error, *self.storage_errors.values()])
        return worst <= self.tolerance


def check_conservation(model: PlantModel, *, tolerance: float = 1e-9) -> ConservationReport:
    """Check the model's conservation identity as a matrix identity.

    Two checks, both relative to the largest power matrix in the model:

    1. ``sum(storage Q) + sum(dissipator Q) - sum(source Q) = 0``;
    2. for every storage primitive, ``Q = sym(S G)`` with ``G`` the held-input signal
       generator (:attr:`PlantModel.signal_generator`): its power is the time
       derivative of its stored energy.

    Parameters
    ----------
    model : PlantModel
    tolerance : float
        Largest relative error accepted by :attr:`ConservationReport.ok`.

    Returns
    -------
    ConservationReport
    """
    scale = max(np.abs(p.power).max() for p in model.primitives) or 1.0
    total = sum(p.kind.balance_sign * p.power for p in model.primitives)
    gen = model.signal_generator
    storage_errors = {}
    for prim in model.primitives:
        if prim.kind is Kind.STORAGE:
            if prim.storage is None:
                raise ModelError(f"storage primitive {prim.name!r} has no energy matrix")
            derived = symmetrize(prim.storage @ gen)
            storage_errors[prim.name] = float(np.abs(derived - prim.power).max() / scale)
    return ConservationReport(
        balance_error=float(np.abs(total).max() / scale),
        storage_errors=storage_errors,
        tolerance=tolerance,
    )
