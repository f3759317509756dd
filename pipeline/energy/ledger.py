"""The exact energy ledger: power and energy of every primitive from quadratic forms.

Every port power is ``P = s^T Q s`` and the loop is linear between samples
(:mod:`pipeline.simulate`), so in loop coordinates ``P = z^T Q_z z`` with
``Q_z = L^T Q L``. The energy through a port over one sample interval that starts at
``z_k`` is exactly

    E_k = z_k^T G z_k,   G = integral_0^T exp(F^T t) Q_z exp(F t) dt,

computed once per primitive, either from the Lyapunov equation ``F^T X + X F = -Q_z``
(``G = X - Phi^T X Phi``; used whenever the Sylvester operator is well conditioned,
which includes stiff loops) or, where that is singular (held inputs, undamped modes),
from Van Loan's block exponential of ``[[-F^T, Q_z], [0, F]]``. No quadrature is
involved, so the balance closes to rounding at any sample count. The thesis' Simpson's
rule is evaluated beside it for comparison.

Gross energies (supplied and absorbed separately) are split where the power changes
sign: for a port, where its effort or its flow does (:func:`find_crossings`,
:func:`split_factored`); for any other quadratic channel, on the power itself
(:func:`gross_energies`). The README's "How the ledger is exact" says why each is exact
and where a fixed sub-step can still miss a pair of crossings.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from dataclasses import dataclass

import numpy as np
import scipy.integrate
import scipy.linalg
import scipy.optimize

from pipeline.core.primitives import Kind, Primitive
from pipeline.core.quadratic import pair_coefficients, quadratic_forms
from pipeline.core.quadrature import simpson_cumulative
from pipeline.dynamics.loop import Loop
from pipeline.dynamics.simulate import Trajectory
from pipeline.energy.crossings import SignalCrossings
from pipeline.energy.gross_split import split_quadratic
from pipeline.energy.integrator import IntervalIntegrator


log = logging.getLogger(__name__)


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class ChannelInfo:
    """Label of a ledger channel that is not a quadratic-form primitive.

    Same ``name``/``kind``/``domain`` attributes as :class:`~pipeline.primitives.Primitive`
    (the ledger only needs those), for channels such as the constant-source op-amp
    model whose power has a ``|i|`` term.
    """

    name: str
    kind: Kind
    domain: str
    description: str = ""


@dataclass(frozen=True)
class Ledger:
    """Per-primitive power and energy of one run at every sample.

    Parameters
    ----------
    time_s : ndarray, shape (N,)
    primitives : tuple of Primitive
    power_W : ndarray, shape (N, P)
        Power of each primitive at each sample (sign convention of the README) [W].
    energy_J : ndarray, shape (N, P)
        Exact energy into each primitive (out of each source) since ``t = 0`` [J].
    stored_J : ndarray, shape (N, S)
        Stored energy of each storage primitive [J], in the order of
        :attr:`storage_names`.
    residual_J : ndarray, shape (N,)
        ``(W(t) - W(0)) + E_dissipated - E_supplied``: zero for an exact ledger [J].
    total_J : ndarray or None, shape (P,)
        Exact energy over the whole transient (``t -> infinity``) for a stable linear
        loop, else None [J].
    gross_supplied_J, gross_absorbed_J : ndarray, shape (P,)
        For sources and couplings: energy integrated over the times the power is
        positive, and minus that over the times it is negative (both >= 0) [J]; NaN-free
        zeros for the other kinds.
    sign_changes : ndarray of int, shape (P,)
        Number of sign changes of the power found (sources and couplings).
    integrator : str
        ``lyapunov``, ``van_loan`` or ``modal``.
    crossings : SignalCrossings or None
        Where the port signals change sign (kept for other channels of the same run,
        such as the constant-source op-amp model's ``|i|``; not stored).
    """

    time_s: np.ndarray
    primitives: tuple[Primitive, ...]
    power_W: np.ndarray
    energy_J: np.ndarray
    stored_J: np.ndarray
    residual_J: np.ndarray
    total_J: np.ndarray | None
    gross_supplied_J: np.ndarray
    gross_absorbed_J: np.ndarray
    sign_changes: np.ndarray
    integrator: str
    crossings: "SignalCrossings | None" = dataclasses.field(default=None, repr=False, compare=False)

    @functools.cached_property
    def energy_simpson_J(self) -> np.ndarray:
        """Energy of each channel by the thesis' Simpson's rule on the sampled power,
        shape (N, P) [J]: the comparison figure, computed when first asked for (the
        exact ledger does not need it)."""
        period = float(self.time_s[1] - self.time_s[0]) if self.time_s.size > 1 else 0.0
        return simpson_cumulative(self.power_W, period)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.primitives)

    @property
    def storage_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.primitives if p.kind is Kind.STORAGE)

    @property
    def initial_energy_J(self) -> float:
        return float(self.stored_J[0].sum())

    @property
    def max_relative_residual(self) -> float:
        """``max |residual| / initial energy`` over the run [-]."""
        w0 = self.initial_energy_J
        return float(np.max(np.abs(self.residual_J)) / w0) if w0 > 0 else 0.0

    def index(self, name: str) -> int:
        return self.names.index(name)

    def append_channels(
        self,
        *,
        infos: list[ChannelInfo],
        power_W: np.ndarray,
        energy_J: np.ndarray,
        gross_supplied_J: np.ndarray,
        gross_absorbed_J: np.ndarray,
        sign_changes: np.ndarray,
    ) -> "Ledger":
        """A ledger with extra channels (shape (N, C) arrays) that are not in the balance.

        The channels must not be storage, dissipator or source kinds: the residual is
        the balance of the quadratic-form primitives and stays as it is. Their
        whole-transient total is unknown (NaN in memory, null in the store).
        """
        if any(info.kind.balance_sign for info in infos):
            raise ValueError("appended channels must be couplings or aggregates")
        total = None
        if self.total_J is not None:
            total = np.concatenate([self.total_J, np.full(len(infos), np.nan)])
        return dataclasses.replace(
            self,
            primitives=(*self.primitives, *infos),
            # Column-major like the ledger's own arrays (one contiguous block per channel).
            power_W=np.concatenate([self.power_W.T, np.asarray(power_W).T]).T,
            energy_J=np.concatenate([self.energy_J.T, np.asarray(energy_J).T]).T,
            total_J=total,
            gross_supplied_J=np.concatenate([self.gross_supplied_J, gross_supplied_J]),
            gross_absorbed_J=np.concatenate([self.gross_absorbed_J, gross_absorbed_J]),
            sign_changes=np.concatenate([self.sign_changes, sign_changes]),
        )


def energy_settling_time(*, stored_J: np.ndarray, period: float, fraction: float = 0.01) -> float | None:
    """Energy settling time as ENERGY1A.M defines it.

    ENERGY1A.M keeps ``h``, the (1-based) index of the last sample whose stored energy
    is still at least ``fraction`` of the initial energy, and reports ``T * h``: the
    time of the first sample after it.

    Parameters
    ----------
    stored_J : ndarray, shape (N,)
        Total stored energy at each sample [J].
    period : float
        Sample period [s].
    fraction : float
        Threshold as a fraction of the initial energy (0.01: the 1 % settling time).

    Returns
    -------
    float or None
        Settling time [s]; None when the energy has not settled within the horizon.
    """
    above = np.nonzero(stored_J >= fraction * stored_J[0])[0]
    last = int(above[-1]) if above.size else 0
    if last >= stored_J.size - 1:
        return None
    return period * (last + 1)


def _gramian_balance_error(*, loop: Loop, channels: np.ndarray, gramians) -> tuple[float, float]:
    """``max |sum(sign G_p, non-storage) + (Phi^T S Phi - S) / 2|``: zero for exact
    interval Gramians (what leaves through dissipators and sources over an interval is
    what the storage loses) [J per squared state unit], and the size of the terms
    (``max |S|`` and every ``max |G_p|``) it is rounding against. ``gramians``: those of
    the primitives ``channels`` (every non-storage one among them)."""
    lmap, phi = loop.signal_map, loop.transition
    prims = loop.model.primitives
    signs = np.array([0.0 if prims[i].kind is Kind.STORAGE else prims[i].kind.balance_sign for i in channels])
    stacked = np.array(gramians)
    total = (signs @ stacked.reshape(signs.size, -1)).reshape(stacked.shape[1:])
    storage = lmap.T @ sum((p.storage for p in prims if p.kind is Kind.STORAGE), np.zeros((lmap.shape[0],) * 2)) @ lmap
    total += 0.5 * (phi.T @ storage @ phi - storage)
    return float(np.abs(total).max()), max(float(np.abs(storage).max()), float(np.abs(stacked).max()))


#: A Gramian balance error below this many ulps of its terms is rounding: the second
#: route to the interval Gramians is then not tried.
GRAMIAN_ROUNDING_ULPS = 64


def _ledger_gramians(*, loop: Loop, powers: list[np.ndarray], channels: np.ndarray) -> list[np.ndarray]:
    """The interval Gramians of the primitives ``channels`` (``powers``: theirs; every
    non-storage primitive is among them), kept on the loop's integrator."""
    integrator = loop.integrator
    cache = integrator.__dict__.setdefault("_ledger_gramians", {})
    key = b"".join(q.tobytes() for q in powers)
    if key in cache:
        return cache[key]
    gramians = integrator.gramians(powers)
    if integrator.method == "lyapunov" and integrator.modal is not None:
        # Two exact routes to the interval Gramians round differently: X - Phi^T X Phi
        # cancels when X is large (the op-amp source near a stability limit), the modal
        # formula pays the eigenvectors' conditioning. Keep the one whose Gramians satisfy
        # the conservation identity better, as matrices, on this loop (the first route's
        # is usually at rounding level already; then it stands).
        error, size = _gramian_balance_error(loop=loop, channels=channels, gramians=gramians)
        if error > GRAMIAN_ROUNDING_ULPS * np.finfo(float).eps * size:
            alternative = integrator.modal_gramians(powers)
            if _gramian_balance_error(loop=loop, channels=channels, gramians=alternative)[0] < error:
                gramians = alternative
    cache[key] = gramians
    return gramians


#: A storage channel whose power matrix is its stored energy's rate to this (relative)
#: takes its energy from its stored energy (:func:`storage_by_difference`).
STORAGE_RATE_RTOL = 1e-12


def storage_by_difference(*, loop: Loop, powers: list[np.ndarray], storage: dict[int, np.ndarray]) -> set[int]:
    """Storage primitives whose energy over any interval is the change of what they store.

    A storage channel's power is d/dt of its stored energy, ``A F + F^T A`` (to the bit
    on the thesis' models): without resets its energy over [0, t] is then exactly
    ``E(t) - E(0)``, and ``-E(0)`` over the whole transient, with no interval Gramian or
    Lyapunov solution.

    Parameters
    ----------
    loop : Loop
    powers : list of ndarray, each shape (nz, nz)
        Every primitive's power matrix over the loop state.
    storage : dict
        Storage primitive index -> its stored-energy matrix ``A`` over the loop state
        (energy ``z^T A z`` [J]).

    Returns
    -------
    set of int
        Empty for a loop with resets (a sampled controller).
    """
    if loop.sampled:
        return set()
    f = loop.generator
    out = set()
    for i, a in storage.items():
        rate = a @ f + f.T @ a
        if np.abs(powers[i] - rate).max() <= STORAGE_RATE_RTOL * np.abs(rate).max():
            out.add(i)
    return out


@dataclass(frozen=True)
class _LedgerPlan:
    """What :func:`compute_ledger` derives from a loop alone (kept on the loop: another
    run of the same loop, such as another initial condition, reuses it)."""

    generator: np.ndarray
    integrator: IntervalIntegrator
    powers: list[np.ndarray]
    #: Interval Gramians of the integrated channels (every channel of a loop with resets).
    gramians: list[np.ndarray]
    #: Pair coefficients of every power, interval Gramian and stored-energy matrix.
    coefficients: np.ndarray
    signs: np.ndarray
    nonstorage: np.ndarray
    #: Channels whose energy is the running sum of interval Gramian forms (the
    #: coefficients' second block, in this order); the others are storage channels of a
    #: loop without resets, whose energy is the change of their stored energy.
    integrated: np.ndarray
    #: Storage channels by difference: their indices, and their stored-energy columns.
    by_difference: tuple[np.ndarray, np.ndarray]
    #: Their stored-energy matrices (energy ``z^T A z`` [J]).
    stored_matrices: dict[int, np.ndarray]
    #: Channels whose power changes sign, and their ports' [effort; flow] rows.
    split: list[int]
    ports: list[np.ndarray | None]
    stable: bool

    @classmethod
    def of(cls, loop: Loop) -> "_LedgerPlan":
        if "_ledger_plan" in loop.__dict__:
            return loop.__dict__["_ledger_plan"]
        prims = loop.model.primitives
        lmap = loop.signal_map
        powers = [lmap.T @ p.power @ lmap for p in prims]
        storage_of = {i: 0.5 * (lmap.T @ p.storage @ lmap) for i, p in enumerate(prims) if p.kind is Kind.STORAGE}
        biggest = max((float(np.abs(q).max()) for q in powers), default=0.0)
        # Channels whose power changes sign: sources, couplings, aggregates. One that is
        # identically zero (an ideal transformer's net power) has only rounding for a sign.
        split = [i for i, p in enumerate(prims)
                 if p.kind in (Kind.SOURCE, Kind.COUPLING, Kind.AGGREGATE)
                 and float(np.abs(powers[i]).max()) > 1e-12 * biggest]
        ports = [None if prims[i].effort is None or prims[i].flow is None
                 else np.array([prims[i].effort @ lmap, prims[i].flow @ lmap]) for i in split]
        by_difference = storage_by_difference(loop=loop, powers=powers, storage=storage_of)
        integrated = np.array([i for i in range(len(prims)) if i not in by_difference], dtype=int)
        gramians = _ledger_gramians(loop=loop, powers=[powers[i] for i in integrated], channels=integrated)
        plan = cls(
            generator=loop.generator,
            integrator=loop.integrator,
            powers=powers,
            gramians=gramians,
            coefficients=pair_coefficients(np.array([*powers, *gramians, *storage_of.values()])),
            signs=np.array([p.kind.balance_sign for p in prims], dtype=float),
            nonstorage=np.array([p.kind is not Kind.STORAGE for p in prims]),
            integrated=integrated,
            by_difference=(np.array(sorted(by_difference), dtype=int),
                           np.array([j for j, i in enumerate(storage_of) if i in by_difference], dtype=int)),
            stored_matrices={i: storage_of[i] for i in by_difference},
            split=split,
            ports=ports,
            stable=loop_is_stable(loop),
        )
        loop.__dict__["_ledger_plan"] = plan
        return plan

    @functools.cached_property
    def energy_matrices(self) -> np.ndarray:
        """``W_p`` of each primitive over the whole transient of a stable continuous
        loop, shape (P, nz, nz) (Lyapunov solutions, kept by the integrator)."""
        nz = self.generator.shape[0]
        if not self.powers:
            return np.zeros((0, nz, nz))
        # A storage channel by difference takes -E(0) over the whole transient: -A.
        solved = iter(self.integrator._lyapunov_solutions([self.powers[i] for i in self.integrated]))
        return np.array([-self.stored_matrices[i] if i in self.stored_matrices else next(solved)
                         for i in range(len(self.powers))])


def compute_ledger(*, loop: Loop, trajectory: Trajectory, totals: bool = True) -> Ledger:
    """Evaluate the exact ledger of a simulated run.

    Parameters
    ----------
    loop : Loop
    trajectory : Trajectory
    totals : bool
        Compute the whole-transient totals here (a caller that has the run's energy
        allocation takes them from it instead).

    Returns
    -------
    Ledger
    """
    prims = loop.model.primitives
    plan = _LedgerPlan.of(loop)
    powers = plan.powers
    integrator = loop.integrator
    z = trajectory.z
    n_p = len(prims)
    # Every power, interval energy and stored energy of every sample in one product
    # (column-major: each channel's values contiguous).
    forms = quadratic_forms(z, coefficients=plan.coefficients)
    n_i = plan.integrated.size
    power_w = forms[:, :n_p]
    stored = forms[:, n_p + n_i:]
    energy = np.empty((n_p, z.shape[0])).T
    energy[0] = 0.0
    interval = forms[:-1, n_p:n_p + n_i]  # the integrated channels' interval energies
    if n_i == n_p:
        np.cumsum(interval, axis=0, out=energy[1:])
    else:
        energy[1:, plan.integrated] = np.cumsum(interval, axis=0)
        channels, columns = plan.by_difference
        for c, j in zip(channels.tolist(), columns.tolist()):  # contiguous columns, no gather
            np.subtract(stored[:, j], stored[0, j], out=energy[:, c])
    # Storage channels carry a zero sign: one product over every column, no gather.
    residual = (stored.sum(axis=1) - stored[0].sum()) + energy @ np.where(plan.nonstorage, plan.signs, 0.0)

    total = energy[-1]
    gross_pos = np.maximum(total, 0.0)
    gross_neg = np.maximum(-total, 0.0) + 0.0
    changes = np.zeros(n_p, dtype=int)
    crossings = None
    split = plan.split
    if split and z.shape[0] > 1:
        # Split channels are never storage: all of them are integrated.
        column = np.searchsorted(plan.integrated, split)
        pos, neg, ch, crossings = split_quadratic(integrator=integrator, powers=[powers[i] for i in split],
                                                  interval=interval[:, column], trajectory=trajectory,
                                                  ports=plan.ports, resets=loop.sampled)
        gross_pos[split], gross_neg[split], changes[split] = pos, neg, ch

    total_j = _transient_totals(loop=loop, plan=plan, z0=z[0], overflowed=trajectory.overflowed) if totals else None
    return Ledger(
        time_s=trajectory.time_s,
        primitives=prims,
        power_W=power_w,
        energy_J=energy,
        stored_J=stored,
        residual_J=residual,
        total_J=total_j,
        gross_supplied_J=gross_pos,
        gross_absorbed_J=gross_neg,
        sign_changes=changes,
        integrator=integrator.method,
        crossings=crossings,
    )


def loop_is_stable(loop: Loop) -> bool:
    """True when the (unsaturated) loop's state decays from every initial condition
    (kept on the loop: study checks, the allocation and the ledger all ask)."""
    if "_stable" not in loop.__dict__:
        loop.__dict__["_stable"] = _loop_is_stable(loop)
    return loop.__dict__["_stable"]


def _loop_is_stable(loop: Loop) -> bool:
    if loop.sampled:
        step = loop.reset_matrix @ loop.transition
        return bool(np.max(np.abs(np.linalg.eigvals(step))) < 1.0 - 1e-12)
    integrator = loop.__dict__.get("integrator")  # built already: its eigenvalues are F's
    if integrator is not None and integrator.modal is not None:
        eig = integrator.modal.lam
    else:
        eig = np.linalg.eigvals(loop.generator)
    # A margin relative to the spectrum: a mode decaying over 1e10 of its own periods is
    # marginal for every purpose here (its Lyapunov equation is numerically singular).
    return bool(np.max(eig.real) < -1e-10 * max(1.0, float(np.max(np.abs(eig)))))


def _transient_totals(*, loop: Loop, plan: _LedgerPlan, z0: np.ndarray, overflowed: bool) -> np.ndarray | None:
    """``z0^T W_p z0``: each primitive's energy over the whole (infinite) transient."""
    saturating = loop.sampled and loop.law.force_limit is not None
    if overflowed or saturating or not plan.stable:
        return None
    if loop.sampled:
        step = loop.reset_matrix @ loop.transition
        totals = []
        for g in plan.gramians:
            x = scipy.linalg.solve_discrete_lyapunov(step.T, g)
            totals.append(float(z0 @ x @ z0))
        return np.array(totals)
    return (plan.energy_matrices @ z0) @ z0


def total_relative_error(value: float, reference: float) -> float:
    """``|value - reference| / |reference|`` (0 for two zeros)."""
    if reference == 0:
        return 0.0 if value == 0 else math.inf
    return abs(value - reference) / abs(reference)
