"""A model declared from Python: a linear plant and its components' ports
(:func:`pipeline.api.run_model`; docs "Analyse your own structure", "From Python").

The plant is ``x' = A x + B u`` with outputs ``y = C x + D u``; its signals are named (a
python-control ``StateSpace``'s state, input and output labels). Each component says
which signals are its effort and flow, and its role:

- :class:`Storage`: by its energy, ``energy=S`` (``W = 1/2 x^T S x`` [J], ``S`` over the
  states), or ``energy=k, of=q`` (``W = 1/2 k q^2`` for one signal ``q`` of the state),
  or by its port, ``effort=``, ``flow=``: ``W`` is then the quadratic form of the state
  whose rate of change is ``effort * flow`` (derived, and refused when no such form, or
  more than one, exists);
- :class:`Dissipator` (power ``effort * flow`` into it), :class:`Source` (power
  ``effort * flow`` out of it, into the plant: the thesis' sign) and :class:`Coupling`
  (a converter between domains, outside the balance), by their port.

A signal is the name of a state, an input or an output; a mapping of names to
coefficients (``{"x2": 1, "x1": -1}``, a linear combination); or a row of numbers over
``s = [x; u]`` (length ``n + m``, or ``n``). Every primitive is derived from these rows
(:class:`~pipeline.core.primitives.Primitive`), and the whole declaration must balance
(:func:`~pipeline.core.primitives.check_conservation`): a component missing or a
source's sign wrong is refused with one line.

A dynamic controller ``x_c' = A_c x_c + B_c y``, ``u = C_c x_c + D_c y`` joins the plant
by :func:`with_controller`: its states are appended to the plant's and store no energy
(no primitive reads them), and the loop is a static gain on the augmented state,
continuous or sampled (for a sampled controller, of period ``T``, the controller's state
moves between samples by a held rate input, so that it takes its difference equation's
value at every sample: ``x_c[k+1] = A_c x_c[k] + B_c y[k]``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar, Mapping, Sequence

import numpy as np

from pipeline.core.primitives import Kind, ModelError, PlantModel, Primitive, check_conservation, symmetrize
from pipeline.systems.base import PrimitiveDisplay

#: Largest accepted ``max |S - S^T|`` of a storage's energy matrix, relative to its
#: largest entry [-]; an eigenvalue below minus :data:`DEFINITENESS_TOLERANCE` times the
#: largest makes it indefinite (refused: a stored energy is never negative).
SYMMETRY_TOLERANCE = 1e-9
DEFINITENESS_TOLERANCE = 1e-12

#: Largest accepted residual of a storage derived from its port: ``sym(S G)`` against
#: ``sym(effort flow^T)``, relative to the latter's largest entry [-].
PORT_TOLERANCE = 1e-9

#: Largest number of states whose storage may be derived from a port (the derivation is a
#: dense least-squares problem in ``n (n + 1) / 2`` unknowns).
PORT_DERIVATION_MAX_STATES = 60

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class DeclarationError(ModelError):
    """A declared model or controller is inconsistent (one line naming what)."""


# --------------------------------------------------------------------- declarations
@dataclass(frozen=True)
class Storage:
    """A component that stores energy (an inertia, a spring, a capacitor, an inductor).

    Give ``energy`` (a matrix ``S`` over the states, ``W = 1/2 x^T S x`` [J]; or a
    number ``k`` with ``of``, ``W = 1/2 k q^2``), or ``effort`` and ``flow`` (its port:
    ``dW/dt = effort * flow``).

    Parameters
    ----------
    name : str
        Identifier in the ledger (letters, digits, underscores).
    energy : array_like or float, optional
        ``S``, shape (n, n), symmetric positive semi-definite; or ``k`` [J per unit of ``q^2``].
    of : signal, optional
        ``q``, a signal of the state (with a number ``energy``).
    effort, flow : signal, optional
        The port.
    domain : str
        ``mechanical``, ``electrical`` or ``electromechanical``.
    label, color : str, optional
        How figures show it (legend text, a matplotlib colour).
    description : str
    """

    name: str
    energy: Any = None
    of: Any = None
    effort: Any = None
    flow: Any = None
    domain: str = "mechanical"
    label: str | None = None
    color: str | None = None
    description: str = ""
    kind: ClassVar[Kind] = Kind.STORAGE


@dataclass(frozen=True)
class _Port:
    name: str
    effort: Any = None
    flow: Any = None
    domain: str = "mechanical"
    label: str | None = None
    color: str | None = None
    description: str = ""


@dataclass(frozen=True)
class Dissipator(_Port):
    """A component that dissipates ``effort * flow`` [W] (a damper, a resistor).

    Parameters
    ----------
    name : str
    effort, flow : signal
        The port; its power is positive into the component.
    domain, label, color, description : str
        As :class:`Storage`'s.
    """

    kind: ClassVar[Kind] = Kind.DISSIPATOR


@dataclass(frozen=True)
class Source(_Port):
    """A component that delivers ``effort * flow`` [W] into the plant (an actuator's
    force times its point's velocity, a voltage times its current).

    Parameters
    ----------
    name : str
    effort, flow : signal
        The port; its power is positive out of the source.
    domain, label, color, description : str
        As :class:`Storage`'s.
    """

    kind: ClassVar[Kind] = Kind.SOURCE


@dataclass(frozen=True)
class Coupling(_Port):
    """A converter between ports or domains (a transducer's mechanical side): its power
    ``effort * flow`` is reported, not part of the balance.

    Parameters
    ----------
    name : str
    effort, flow : signal
    domain, label, color, description : str
        As :class:`Storage`'s.
    """

    kind: ClassVar[Kind] = Kind.COUPLING


COMPONENT_TYPES = (Storage, Dissipator, Source, Coupling)


# --------------------------------------------------------------------- signals
@dataclass(frozen=True)
class Signals:
    """A plant's signals and their rows over ``s = [x; u]``.

    Parameters
    ----------
    a, b, c, d : ndarray
        ``A`` (n, n), ``B`` (n, m), ``C`` (p, n), ``D`` (p, m).
    states, inputs, outputs : tuple of str
        The labels (n, m and p of them).
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]

    @property
    def n(self) -> int:
        return self.a.shape[0]

    @property
    def m(self) -> int:
        return self.b.shape[1]

    def _named(self, label: str, *, what: str) -> np.ndarray:
        size = self.n + self.m
        rows = []
        if label in self.states:
            rows.append(np.eye(size)[self.states.index(label)])
        if label in self.inputs:
            rows.append(np.eye(size)[self.n + self.inputs.index(label)])
        if label in self.outputs:
            i = self.outputs.index(label)
            rows.append(np.concatenate([self.c[i], self.d[i]]))
        if not rows:
            raise DeclarationError(f"{what}: no signal {label!r} (states: {', '.join(self.states) or 'none'}; "
                                   f"inputs: {', '.join(self.inputs) or 'none'}; outputs: "
                                   f"{', '.join(self.outputs) or 'none'})")
        if any(not np.array_equal(row, rows[0]) for row in rows[1:]):
            raise DeclarationError(f"{what}: {label!r} names two different signals (a state, an input or an "
                                   f"output); rename one in the plant")
        return rows[0]

    def row(self, signal: Any, *, what: str) -> np.ndarray:
        """The row ``r`` with ``signal = r @ s``, shape (n + m,).

        Raises
        ------
        DeclarationError
            An unknown name, a coefficient that is not a finite number, a row of the
            wrong length.
        """
        size = self.n + self.m
        if isinstance(signal, str):
            return self._named(signal, what=what)
        if isinstance(signal, Mapping):
            if not signal:
                raise DeclarationError(f"{what}: an empty combination of signals")
            out = np.zeros(size)
            for label, coefficient in signal.items():
                if not isinstance(label, str):
                    raise DeclarationError(f"{what}: {label!r} is not a signal's name")
                value = _finite_number(coefficient, what=f"{what}[{label!r}]")
                out += value * self._named(label, what=what)
            return out
        if signal is None:
            raise DeclarationError(f"{what}: missing (a signal's name, {{name: coefficient}} or a row over [x; u])")
        try:
            arr = np.asarray(signal, dtype=float)
        except (TypeError, ValueError):
            raise DeclarationError(f"{what}: {signal!r} is not a signal (a name, {{name: coefficient}} or a row "
                                   f"of numbers over [x; u])") from None
        if arr.ndim != 1 or arr.size not in (size, self.n):
            raise DeclarationError(f"{what}: a row over [x; u] must hold {size} numbers"
                                   f"{f' (or {self.n}, over x)' if self.m else ''}, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise DeclarationError(f"{what}: the row holds NaN or infinite entries")
        return np.concatenate([arr, np.zeros(size - arr.size)])


def _finite_number(value: Any, *, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise DeclarationError(f"{what} must be a number, got {value!r}")
    value = float(value)
    if not np.isfinite(value):
        raise DeclarationError(f"{what} must be finite, got {value}")
    return value


def _plant_matrix(value: Any, *, key: str, empty: tuple[int, int] | None = None) -> np.ndarray | None:
    if value is None or np.size(value) == 0:
        return None if empty is None else np.zeros(empty)
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise DeclarationError(f"plant: {key} is not a numeric matrix") from None
    if not np.all(np.isfinite(arr)):
        raise DeclarationError(f"plant: {key} holds NaN or infinite entries")
    return arr


def plant_signals(*, a: Any, b: Any, c: Any = None, d: Any = None, states: Sequence[str] | None = None,
                  inputs: Sequence[str] | None = None, outputs: Sequence[str] | None = None) -> Signals:
    """A plant's matrices and labels, checked (:class:`Signals`).

    Raises
    ------
    DeclarationError
        Non-finite entries, mismatched shapes, labels of the wrong count or repeated.
    """
    am = _plant_matrix(a, key="A")
    if am is None or am.ndim != 2 or am.shape[0] != am.shape[1] or am.shape[0] == 0:
        raise DeclarationError(f"plant: A must be square with at least one state, got shape "
                               f"{None if am is None else am.shape}")
    n = am.shape[0]
    bm = _plant_matrix(b, key="B", empty=(n, 0))
    if bm.ndim != 2 or bm.shape[0] != n:
        raise DeclarationError(f"plant: B must be {n} x m (one row per state), got shape {bm.shape}")
    m = bm.shape[1]
    cm = _plant_matrix(c, key="C", empty=(0, n))
    if cm.ndim != 2 or cm.shape[1] != n:
        raise DeclarationError(f"plant: C must be p x {n} (one column per state), got shape {cm.shape}")
    p = cm.shape[0]
    dm = _plant_matrix(d, key="D", empty=(p, m))
    if dm.shape != (p, m) and not (dm.size == 0 and p * m == 0):
        raise DeclarationError(f"plant: D must be {p} x {m} (outputs x inputs), got shape {dm.shape}")
    dm = dm.reshape(p, m)

    def labels(given: Sequence[str] | None, count: int, prefix: str, what: str) -> tuple[str, ...]:
        names = tuple(f"{prefix}{i}" for i in range(count)) if given is None else tuple(str(g) for g in given)
        if len(names) != count:
            raise DeclarationError(f"plant: {count} {what} labels needed, got {len(names)}")
        if len(set(names)) != len(names):
            raise DeclarationError(f"plant: a {what} label is repeated: {list(names)}")
        return names

    return Signals(a=am, b=bm, c=cm, d=dm, states=labels(states, n, "x", "state"),
                   inputs=labels(inputs, m, "u", "input"), outputs=labels(outputs, p, "y", "output"))


# --------------------------------------------------------------------- primitives
def _energy_matrix(value: Any, *, signals: Signals, what: str) -> np.ndarray:
    n = signals.n
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise DeclarationError(f"{what}: energy must be a matrix over the states or a number, got {value!r}") from None
    if arr.shape != (n, n):
        raise DeclarationError(f"{what}: energy must be an {n} x {n} matrix over the states "
                               f"({', '.join(signals.states)}), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise DeclarationError(f"{what}: energy holds NaN or infinite entries")
    scale = float(np.abs(arr).max())
    asym = float(np.abs(arr - arr.T).max())
    if asym > SYMMETRY_TOLERANCE * scale:
        raise DeclarationError(f"{what}: energy is not symmetric (max |S - S^T| = {asym:.3g}, {asym / scale:.3g} "
                               f"of its largest entry; tolerance {SYMMETRY_TOLERANCE:g})")
    return symmetrize(arr)


def _check_semidefinite(energy: np.ndarray, *, what: str) -> None:
    eig = np.linalg.eigvalsh(energy)
    top = float(np.abs(eig).max()) if eig.size else 0.0
    if eig.size and float(eig.min()) < -DEFINITENESS_TOLERANCE * top:
        raise DeclarationError(f"{what}: the stored energy is not positive semi-definite (smallest eigenvalue "
                               f"{float(eig.min()):.3g}, largest {float(eig.max()):.3g}; a storage's energy is "
                               f"never negative)")


def _storage_from_port(power: np.ndarray, *, signals: Signals, generator: np.ndarray, what: str) -> np.ndarray:
    """The state-only ``S`` with ``sym(S G) = Q`` (``Q`` the port's power matrix)."""
    n = signals.n
    if n > PORT_DERIVATION_MAX_STATES:
        raise DeclarationError(f"{what}: a storage's energy is derived from its port for at most "
                               f"{PORT_DERIVATION_MAX_STATES} states; give energy= (a matrix over the states)")
    size = power.shape[0]
    pairs = [(i, j) for i in range(n) for j in range(i, n)]
    columns = np.empty((size * size, len(pairs)))
    for k, (i, j) in enumerate(pairs):
        basis = np.zeros((size, size))
        basis[i, j] = basis[j, i] = 1.0
        columns[:, k] = symmetrize(basis @ generator).ravel()
    solution, _, rank, _ = np.linalg.lstsq(columns, power.ravel(), rcond=None)
    energy = np.zeros((size, size))
    for k, (i, j) in enumerate(pairs):
        energy[i, j] = energy[j, i] = solution[k]
    scale = float(np.abs(power).max())
    residual = float(np.abs(symmetrize(energy @ generator) - power).max())
    if not scale or residual > PORT_TOLERANCE * scale:
        raise DeclarationError(f"{what}: effort x flow is not the rate of change of an energy stored in the state "
                               f"(residual {residual / (scale or 1.0):.3g} of its power): is it a storage? give "
                               f"energy= or declare it as a dissipator or source")
    if rank < len(pairs):
        raise DeclarationError(f"{what}: its energy is not fixed by its port alone (the plant conserves a "
                               f"quadratic form of the state, e.g. an undamped mode no input reaches): give energy=")
    return energy[:n, :n]


def _component_primitive(component: Any, *, signals: Signals, generator: np.ndarray) -> Primitive:
    what = f"component {component.name!r}"
    size = signals.n + signals.m
    if isinstance(component, Storage):
        has_port = component.effort is not None or component.flow is not None
        if (component.energy is None) == (not has_port):
            raise DeclarationError(f"{what}: a storage is declared by energy= (with of= for a number) or by "
                                   f"effort= and flow=, exactly one of them")
        if has_port:
            effort = signals.row(component.effort, what=f"{what}: effort")
            flow = signals.row(component.flow, what=f"{what}: flow")
            energy = _storage_from_port(symmetrize(np.outer(effort, flow)), signals=signals, generator=generator,
                                        what=what)
        elif component.of is not None:
            k = _finite_number(component.energy, what=f"{what}: energy (with of=)")
            q = signals.row(component.of, what=f"{what}: of")
            if np.any(q[signals.n:]):
                raise DeclarationError(f"{what}: of= reads an input; a stored energy is a function of the state")
            energy = k * np.outer(q[:signals.n], q[:signals.n])
        else:
            if np.ndim(component.energy) == 0:
                raise DeclarationError(f"{what}: energy={component.energy!r} is a number; say of which signal "
                                       f"(of=...), or give a matrix over the states")
            energy = _energy_matrix(component.energy, signals=signals, what=what)
        _check_semidefinite(energy, what=what)
        full = np.zeros((size, size))
        full[:signals.n, :signals.n] = energy
        return Primitive.storage_element(name=component.name, domain=component.domain, energy=full,
                                         generator=generator, description=component.description)
    effort = signals.row(component.effort, what=f"{what}: effort")
    flow = signals.row(component.flow, what=f"{what}: flow")
    return Primitive.from_port(name=component.name, kind=component.kind, domain=component.domain, effort=effort,
                               flow=flow, description=component.description)


def declared_model(*, signals: Signals, components: Sequence[Any], name: str = "statespace",
                   state_names: Sequence[str] | None = None, input_names: Sequence[str] | None = None) -> PlantModel:
    """The plant and its primitives, derived from the components' declarations.

    Parameters
    ----------
    signals : Signals
        The plant (:func:`plant_signals`).
    components : sequence of Storage, Dissipator, Source or Coupling
    name : str
        The model's (and the run's ``system``) name.
    state_names, input_names : sequence of str, optional
        Names for the states and inputs tables (default: the plant's labels).

    Returns
    -------
    PlantModel
        ``A``, ``B`` of the plant; one primitive per component, in their order.

    Raises
    ------
    DeclarationError
        One line: a bad component (naming it), a repeated name, no storage, or a
        declaration that does not balance (naming the residual).
    """
    if not isinstance(name, str) or not _NAME.match(name):
        raise DeclarationError(f"name: {name!r} is not a name of letters, digits and underscores")
    if isinstance(components, (str, bytes)) or not isinstance(components, Sequence) or not components:
        raise DeclarationError("components: give a list of Storage, Dissipator, Source (and Coupling) declarations")
    seen: set[str] = set()
    for component in components:
        if not isinstance(component, COMPONENT_TYPES):
            raise DeclarationError(f"components: {component!r} is not a Storage, Dissipator, Source or Coupling")
        if not isinstance(component.name, str) or not _NAME.match(component.name):
            raise DeclarationError(f"components: {component.name!r} is not a name of letters, digits and underscores")
        if component.name in seen:
            raise DeclarationError(f"components: the name {component.name!r} is used twice")
        seen.add(component.name)
    if not any(isinstance(c, Storage) for c in components):
        raise DeclarationError("components: no Storage (the plant's energy is stored somewhere: declare it)")
    n, m = signals.n, signals.m
    generator = np.zeros((n + m, n + m))
    generator[:n, :n] = signals.a
    generator[:n, n:] = signals.b
    primitives = tuple(_component_primitive(c, signals=signals, generator=generator) for c in components)
    model = PlantModel(name=name, a=signals.a, b=signals.b,
                       state_names=tuple(state_names or signals.states), input_names=tuple(input_names or signals.inputs),
                       primitives=primitives, parameters={})
    report = check_conservation(model)
    if not report.ok:
        raise DeclarationError(
            f"components: the declaration does not balance: storage + dissipators - sources leaves "
            f"{report.balance_error:.2e} of the largest power (a component missing, a wrong coefficient, or a "
            f"source's sign: its power is positive out of the source, into the plant)")
    return model


def displays(components: Sequence[Any]) -> dict[str, PrimitiveDisplay]:
    """The figures' label and colour of each component that gives one (the others are
    drawn under their name in a colour of their own)."""
    return {c.name: PrimitiveDisplay(label=c.label or c.name, color=c.color)
            for c in components if c.label is not None or c.color is not None}


# --------------------------------------------------------------------- controllers
@dataclass(frozen=True)
class ControllerModel:
    """A linear controller ``x_c' = A_c x_c + B_c y`` (or ``x_c[k+1] = ...`` sampled),
    ``u = C_c x_c + D_c y``, on measured signals ``y`` of the plant.

    Parameters
    ----------
    a, b, c, d : ndarray
        ``A_c`` (n_c, n_c), ``B_c`` (n_c, p), ``C_c`` (m, n_c), ``D_c`` (m, p).
    measured : ndarray, shape (p, n + m)
        The rows over the plant's ``s = [x; u]`` that the controller reads.
    sampled : bool
        A discrete controller, held between samples (its period is the grid's).
    states : tuple of str
        Its states' names.
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    measured: np.ndarray
    sampled: bool
    states: tuple[str, ...] = ()

    @property
    def n_states(self) -> int:
        return self.a.shape[0]


def _embed(matrix: np.ndarray, *, n: int, extra: int, m: int, m_extra: int = 0) -> np.ndarray:
    """A matrix over ``[x; u]`` as one over ``[x; x_c; u; r]`` (zeros for ``x_c``, ``r``)."""
    keep = np.r_[np.arange(n), n + extra + np.arange(m)]
    out = np.zeros((n + extra + m + m_extra, n + extra + m + m_extra))
    out[np.ix_(keep, keep)] = matrix
    return out


def _embed_row(row: np.ndarray | None, *, n: int, extra: int, m: int, m_extra: int = 0) -> np.ndarray | None:
    if row is None:
        return None
    out = np.zeros(n + extra + m + m_extra)
    out[:n] = row[:n]
    out[n + extra:n + extra + m] = row[n:]
    return out


def with_controller(model: PlantModel, *, controller: ControllerModel,
                    period: float) -> tuple[PlantModel, np.ndarray]:
    """The plant with the controller's states appended, and the static gain ``K`` of the
    loop ``u_aug = -K [x; x_c]`` that is the controller.

    Continuous: states ``[x; x_c]``, inputs ``u``; ``x_c' = A_c x_c + B_c y``. Sampled:
    inputs ``[u; r]``, ``x_c' = r`` with the rate ``r = ((A_c - I) x_c + B_c y) / T`` held
    over each period, so ``x_c`` reaches ``A_c x_c[k] + B_c y[k]`` at the next sample.
    ``y = M_x x + M_u u`` and ``u = C_c x_c + D_c y`` solved together
    (``(I - D_c M_u)`` must be invertible).

    Returns
    -------
    model : PlantModel
        Every primitive of ``model`` over the augmented signal vector (the controller's
        states and rates read by none: they store and carry no energy).
    gain : ndarray, shape (m [+ n_c], n + n_c)
    """
    n, m, nc = model.n_states, model.n_inputs, controller.n_states
    mx, mu = controller.measured[:, :n], controller.measured[:, n:]
    loop = np.eye(m) - controller.d @ mu
    if np.linalg.cond(loop) > 1e12:
        raise DeclarationError("controller: u = C_c x_c + D_c (C x + D u) has no unique solution for u "
                               "(I - D_c D is singular: an algebraic loop through the plant's D)")
    solve = np.linalg.solve(loop, np.hstack([controller.d @ mx, controller.c]))
    kx, kc = solve[:, :n], solve[:, n:]  # u = kx x + kc x_c
    rates = nc if controller.sampled else 0
    a = np.zeros((n + nc, n + nc))
    a[:n, :n] = model.a
    b = np.zeros((n + nc, m + rates))
    b[:n, :m] = model.b
    if controller.sampled:
        b[n:, m:] = np.eye(nc)
        # y = (M_x + M_u k_x) x + M_u k_c x_c at the sample, with the held u.
        yx, yc = mx + mu @ kx, mu @ kc
        rate = np.hstack([controller.b @ yx, controller.a - np.eye(nc) + controller.b @ yc]) / period
        gain = -np.vstack([np.hstack([kx, kc]), rate])
    else:
        a[n:, :n] = controller.b @ mx
        a[n:, n:] = controller.a
        b[n:, :m] = controller.b @ mu
        gain = -np.hstack([kx, kc])
    generator = np.zeros((n + nc + m + rates,) * 2)
    generator[:n + nc, :n + nc] = a
    generator[:n + nc, n + nc:] = b
    primitives = []
    for prim in model.primitives:
        kw = dict(n=n, extra=nc, m=m, m_extra=rates)
        if prim.kind is Kind.STORAGE:
            # Re-derived over the augmented generator (the same entries: no storage reads x_c).
            primitives.append(Primitive.storage_element(name=prim.name, domain=prim.domain,
                                                        energy=_embed(prim.storage, **kw), generator=generator,
                                                        description=prim.description))
        else:
            primitives.append(replace(prim, power=_embed(prim.power, **kw), effort=_embed_row(prim.effort, **kw),
                                      flow=_embed_row(prim.flow, **kw)))
    names = controller.states or tuple(f"controller_state_{i + 1}" for i in range(nc))
    augmented = PlantModel(name=model.name, a=a, b=b, state_names=(*model.state_names, *names),
                           input_names=(*model.input_names, *(f"{s}_rate" for s in names[:rates])),
                           primitives=tuple(primitives), parameters=dict(model.parameters))
    return augmented, gain


# --------------------------------------------------------------------- the plug-in
@dataclass(frozen=True)
class DeclaredSystem:
    """A declared model's :class:`~pipeline.systems.base.System`, held by its study (not
    registered: it is built from Python, not from a configuration).

    Parameters
    ----------
    name : str
    display : dict
        Primitive name -> :class:`~pipeline.systems.base.PrimitiveDisplay`.
    """

    name: str = "statespace"
    display: Mapping[str, PrimitiveDisplay] = field(default_factory=dict)
    config_schema: ClassVar[Any] = None
    ic_schema: ClassVar[Any] = None
    default_design: ClassVar[str] = "none"
    run_fields: ClassVar[tuple] = ()
    stage_tables: ClassVar[dict] = {}

    def build(self, *, system: Any, ic: Any):
        raise ModelError(f"system {self.name!r} is a model declared from Python (pipeline.api.run_model); "
                         "it is not built from a configuration")

    def postprocess(self, *, parts: Any, loop_energy: Any, trajectory: Any, ledger: Any) -> None:
        """Nothing beyond the generic ledger."""
        return None
