"""Gross energies: a channel's supplied and absorbed energy, split where its power changes sign.

The net energy of a channel over an interval is exact (:mod:`pipeline.energy.integrator`);
its positive and negative parts need the times the power changes sign. A port's power
``sym(e f^T)`` is a product of two *linear* signals, so it changes sign exactly where one
of them does (:func:`split_factored`, on the crossings of
:func:`pipeline.energy.crossings.find_crossings`); so does any channel whose ``Q`` has one
positive and one negative eigenvalue (:func:`sign_factors`); a semidefinite ``Q`` never
changes sign; anything else, or a loop without a usable eigendecomposition, is split on
the power itself, sub-step by sub-step (:func:`gross_energies`, :func:`split_by_sign`).
:func:`split_quadratic` sends each channel its way; :class:`SplitPlan` is what it decides
per loop. docs/concepts.md "How the ledger is exact" says why each route is exact and where a
fixed sub-step can still miss a pair of crossings.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np

from pipeline.core.quadratic import quadratic_form, quadratic_forms
from pipeline.core.roots import bracketed_roots, brentq
from pipeline.dynamics.simulate import Trajectory
from pipeline.energy.crossings import (DIRECTION_RTOL, CrossingSetup, SignalCrossings, SubGrid, crossing_setup,
                                       find_crossings)
from pipeline.energy.integrator import IntervalIntegrator


# ------------------------------------------------------------- split on the power itself
def _signed_parts(*, pieces: np.ndarray, first: np.ndarray, crossed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positive and negative parts of sub-step integrals ``pieces``; a ``crossed`` sub-step
    is two pieces, ``first`` (up to its crossing) and the rest. Both results >= 0."""
    second = pieces - first
    pos = np.where(~crossed, np.clip(pieces, 0, None), np.clip(first, 0, None) + np.clip(second, 0, None))
    neg = np.where(~crossed, np.clip(-pieces, 0, None), np.clip(-first, 0, None) + np.clip(-second, 0, None))
    return pos, neg


def _integrals_to_crossings(*, integrator: IntervalIntegrator, starts: np.ndarray, h: float, value, integral,
                            modal_value, modal_integral) -> np.ndarray:
    """For sub-steps of length ``h`` [s] that start at ``starts`` (shape (K, nz)) and
    whose channel changes sign inside, the channel's exact integral up to the crossing,
    shape (K,) (see :func:`split_by_sign` for the callables): all at once from the modal
    forms when given, else one Brent search on the exact state per sub-step."""
    if not starts.shape[0]:
        return np.zeros(0)
    if modal_value is not None:
        t_star = bracketed_roots(lambda t: modal_value(starts, t), np.zeros(starts.shape[0]),
                                 np.full(starts.shape[0], h))
        return modal_integral(starts, t_star)
    out = np.empty(starts.shape[0])
    for c, zk in enumerate(starts):
        t_star = brentq(lambda t, zk=zk: float(value(integrator.state_at(zk, t))),
                                       0.0, h, xtol=1e-14 * h)
        out[c] = float(integral(zk[None, :], t_star)[0])
    return out


def split_by_sign(
    *,
    integrator: IntervalIntegrator,
    trajectory: Trajectory,
    value: Callable[[np.ndarray], np.ndarray],
    integral: Callable[[np.ndarray, float], np.ndarray],
    points_per_period: int,
    modal_value: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    modal_integral: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    grid: "SubGrid | None" = None,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Integrate a channel's positive and negative parts exactly, interval by interval.

    Each sample interval is cut into sub-steps fine enough for its fastest surviving
    oscillation (:class:`pipeline.energy.crossings.SubGrid`); in a sub-step whose end
    values differ in sign the crossing is found by root-finding on the exact channel
    ``value(exp(F t) z)`` and the sub-step's exact integral is split there.

    Parameters
    ----------
    integrator : IntervalIntegrator
    trajectory : Trajectory
    value : callable
        ``value(zs)``: the channel at states ``zs`` (shape (..., nz)) -> shape (...).
    integral : callable
        ``integral(zs, t)``: the channel's exact integral over ``[0, t]`` from each state.
    points_per_period : int
        Sub-steps per period of the fastest oscillation (linear channels need fewer than
        quadratic ones, whose frequencies double).
    modal_value, modal_integral : callable, optional
        Vectorised ``(zs, t) -> channel at time t`` and ``-> integral over [0, t]`` for
        states ``zs`` (shape (K, nz)) and times ``t`` (shape (K,)), from the generator's
        eigendecomposition; when given, every crossing is located at once.
    grid : SubGrid, optional
        Sub-step states shared by every channel of a run (built here when not given).

    Returns
    -------
    positive, negative : ndarray, shape (N - 1,)
        Integral of the channel where it is positive, and of minus it where negative
        (both >= 0), per interval [channel unit x s].
    sign_changes : int
        Sign changes found inside intervals and at sample instants (a held input can
        flip a channel's sign there).
    """
    grid = grid if grid is not None else SubGrid(integrator=integrator, trajectory=trajectory,
                                                points_per_period=points_per_period)
    m, h = grid.m, grid.h
    n_int = trajectory.z.shape[0] - 1
    positive = np.zeros(n_int)
    negative = np.zeros(n_int)
    changes = 0
    scale = max(float(np.max(np.abs(value(trajectory.z)), initial=0.0)), 1e-300)
    tiny = 1e-13 * scale

    def signs(v: np.ndarray) -> np.ndarray:
        return np.where(np.abs(v) <= tiny, 0.0, np.sign(v))

    for lo, hi, sub in grid.chunks():
        vals = signs(value(sub))
        pieces = integral(sub[:, :m], h)
        ks, js = np.nonzero(vals[:, :-1] * vals[:, 1:] < 0)
        first = np.zeros_like(pieces)
        first[ks, js] = _integrals_to_crossings(integrator=integrator, starts=sub[ks, js], h=h, value=value,
                                                integral=integral, modal_value=modal_value,
                                                modal_integral=modal_integral)
        crossed = np.zeros(pieces.shape, dtype=bool)
        crossed[ks, js] = True
        pos, neg = _signed_parts(pieces=pieces, first=first, crossed=crossed)
        positive[lo:hi] = pos.sum(axis=1)
        negative[lo:hi] = neg.sum(axis=1)
        changes += int(ks.size)
    start = signs(value(trajectory.z[:-1]))
    end = signs(value(trajectory.z_end[:-1]))
    changes += int(np.count_nonzero(end[:-1] * start[1:] < 0))
    return positive, negative, changes


def gross_energies(
    *, integrator: IntervalIntegrator, powers: list[np.ndarray], trajectory: Trajectory, grid: SubGrid
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gross supplied and absorbed energy of several quadratic channels in one pass.

    The method of :func:`split_by_sign` (sub-steps, exact sub-step integrals, each
    crossing located on the exact channel and the sub-step split there), with every
    channel evaluated by one matrix product over the shared sub-step grid and every
    crossing of every channel located at once.

    Parameters
    ----------
    integrator : IntervalIntegrator
    powers : list of ndarray, each shape (nz, nz)
        Symmetric power matrices over the loop state [W per squared state unit].
    trajectory : Trajectory
    grid : SubGrid
        The run's sub-step states.

    Returns
    -------
    positive, negative : ndarray, shape (P,)
        [J], both >= 0.
    sign_changes : ndarray of int, shape (P,)
    """
    n_ch = len(powers)
    qstack = np.stack(powers)
    gh = np.stack(integrator.gramians(powers, t=grid.h))
    positive, negative = np.zeros(n_ch), np.zeros(n_ch)
    changes = np.zeros(n_ch, dtype=int)
    values_all = quadratic_forms(trajectory.z, qstack)
    tiny = 1e-13 * np.maximum(np.max(np.abs(values_all), axis=0), 1e-300)
    modal = integrator.modal
    if modal is not None:
        qb = qstack * integrator.scale[None, :, None] * integrator.scale[None, None, :]
        # V^T Q_p V as two matrix products: numpy's einsum of three operands loops over all
        # four indices at once (n^4 per channel: 14.7 s against 0.012 s for three
        # channels of a 202-state loop).
        qm = modal.vec.T @ (qb @ modal.vec)
        mu = modal.lam[:, None] + modal.lam[None, :]

    def signs(v: np.ndarray) -> np.ndarray:
        return np.where(np.abs(v) <= tiny, 0.0, np.sign(v))

    for lo, hi, sub in grid.chunks():
        k_int, m1, nz = sub.shape
        flat = sub.reshape(-1, nz)
        vals = signs(quadratic_forms(flat, qstack).reshape(k_int, m1, n_ch))
        pieces = quadratic_forms(sub[:, :-1].reshape(-1, nz), gh).reshape(k_int, m1 - 1, n_ch)
        ks, js, ps = np.nonzero(vals[:, :-1] * vals[:, 1:] < 0)
        first = np.zeros_like(pieces)
        if ks.size:
            starts = sub[ks, js]
            if modal is not None:
                w = modal.coordinates(starts / integrator.scale)
                qsel = qm[ps]

                def value_at(t):
                    y = np.exp(np.outer(t, modal.lam)) * w
                    return np.real(np.einsum("ki,kij,kj->k", y, qsel, y))

                t_star = bracketed_roots(value_at, np.zeros(ks.size), np.full(ks.size, grid.h))
                weights = modal.phi1(mu[None, :, :], t_star[:, None, None])
                first[ks, js, ps] = np.real(np.einsum("ki,kij,kj->k", w, qsel * weights, w))
            else:
                for c, (zk, p) in enumerate(zip(starts, ps)):
                    t_star = brentq(
                        lambda t, zk=zk, p=p: float(quadratic_form(integrator.state_at(zk, t), powers[p])),
                        0.0, grid.h, xtol=1e-14 * grid.h)
                    (g_first,) = integrator.gramians([powers[p]], t=t_star)
                    first[ks[c], js[c], p] = float(zk @ g_first @ zk)
        crossed = np.zeros(pieces.shape, dtype=bool)
        crossed[ks, js, ps] = True
        pos, neg = _signed_parts(pieces=pieces, first=first, crossed=crossed)
        positive += pos.sum(axis=(0, 1))
        negative += neg.sum(axis=(0, 1))
        changes += np.bincount(ps, minlength=n_ch)
    start = signs(values_all[:-1])
    end = signs(quadratic_forms(trajectory.z_end[:-1], qstack))
    changes += np.count_nonzero(end[:-1] * start[1:] < 0, axis=0)
    return positive, negative, changes


# ------------------------------------------------------------- split by linear factors
class SignClass(enum.Enum):
    """How the sign of a quadratic channel ``z^T Q z`` is decided (from the inertia of ``Q``)."""

    #: ``Q`` positive semidefinite: the power is never negative.
    NONNEGATIVE = "nonnegative"
    #: ``Q`` negative semidefinite: the power is never positive.
    NONPOSITIVE = "nonpositive"
    #: One positive and one negative eigenvalue: ``z^T Q z = (g^T z)(h^T z)``, which
    #: changes sign exactly where one of the two linear signals does.
    PRODUCT = "product"
    #: More than two signed terms: split on the power itself.
    GENERAL = "general"


def sign_factors(power: np.ndarray, *, rtol: float = 1e-12) -> tuple[SignClass, np.ndarray | None]:
    """How the sign of ``z^T Q z`` is decided, from the eigenvalues of ``Q``.

    A port's power matrix ``sym(e f^T)`` has one positive and one negative eigenvalue,
    and then ``z^T Q z = (g^T z)(h^T z)`` with ``g, h = sqrt(s+) u+ +- sqrt(-s-) u-``:
    the power changes sign exactly where one of two *linear* signals does, which is
    cheaper to locate (a linear form per evaluation, not a quadratic one) and needs
    half the sub-steps (the signals oscillate at the modes' frequencies, not twice them).

    Parameters
    ----------
    power : ndarray, shape (nz, nz)
        Symmetric ``Q``.
    rtol : float
        Eigenvalues below ``rtol`` times the largest are rounding.

    Returns
    -------
    sign_class : SignClass
    rows : ndarray or None, shape (2, nz)
        ``[g; h]`` for :attr:`SignClass.PRODUCT`, else None.
    """
    values, vectors = np.linalg.eigh(power)
    big = float(np.max(np.abs(values), initial=0.0))
    keep = np.abs(values) > rtol * big
    n_pos = int(np.count_nonzero(keep & (values > 0)))
    n_neg = int(np.count_nonzero(keep & (values < 0)))
    if n_neg == 0:
        return SignClass.NONNEGATIVE, None
    if n_pos == 0:
        return SignClass.NONPOSITIVE, None
    if n_pos == 1 and n_neg == 1:
        a = np.sqrt(values[-1]) * vectors[:, -1]
        b = np.sqrt(-values[0]) * vectors[:, 0]
        return SignClass.PRODUCT, np.stack([a + b, a - b])
    return SignClass.GENERAL, None


def _parallel(a: np.ndarray, b: np.ndarray, *, rtol: float = DIRECTION_RTOL) -> bool:
    """Whether two rows are equal up to a nonzero factor (as the crossing search merges them)."""
    big_a, big_b = a[np.argmax(np.abs(a))], b[np.argmax(np.abs(b))]
    return bool(np.abs(a / (big_a or 1.0) - b / (big_b or 1.0)).max() <= rtol)


def channel_sign_classes(*, integrator: IntervalIntegrator, powers: list[np.ndarray],
                         ports: list[np.ndarray | None]) -> list[tuple[SignClass, np.ndarray | None]]:
    """:func:`sign_factors` of each channel, in the integrator's state scaling; a port
    with two distinct rows is a :attr:`SignClass.PRODUCT` of its own effort and flow.

    Parameters
    ----------
    integrator : IntervalIntegrator
    powers : list of ndarray, each shape (nz, nz)
        Symmetric power matrices over the loop state.
    ports : list
        Per channel, its port's ``[effort; flow]`` rows (shape (2, nz)) or None.

    Returns
    -------
    list of (SignClass, ndarray or None)
        Per channel, its class and, for a product, its factor rows over ``z`` (shape (2, nz)).
    """
    outer = integrator.scale[:, None] * integrator.scale[None, :]
    classes = []
    for q, port in zip(powers, ports):
        if port is not None and not _parallel(port[0], port[1]):
            classes.append((SignClass.PRODUCT, port))
            continue
        # Inertia is invariant under congruence: the balanced matrix has the same signs
        # with its entries evened out (the eigenvalue threshold then means something).
        sign_class, rows = sign_factors(q * outer)
        classes.append((sign_class, None if rows is None else rows / integrator.scale[None, :]))
    return classes


def _cut_segments(key: np.ndarray, at: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pieces of cut intervals: for cuts sorted by ``key`` (one key per channel and
    interval) and then by time, ``at`` the integral from the interval's start to each
    cut, returns each piece up to a cut (``at`` minus the previous cut's in the same
    interval) and a mask of each interval's last cut (its tail runs to the interval's
    end)."""
    if not key.size:  # a signal that never changes sign
        return at, np.zeros(0, dtype=bool)
    new_key = key[1:] != key[:-1]
    first = np.concatenate(([True], new_key))
    last = np.concatenate((new_key, [True]))
    return at - np.where(first, 0.0, np.concatenate(([0.0], at[:-1]))), last


class _Cuts(NamedTuple):
    """The cuts of :func:`split_factored`, sorted by channel, interval and time."""

    channel: np.ndarray  # channel of each cut
    interval: np.ndarray  # interval of each cut
    root: np.ndarray  # each cut's index among the distinct roots
    root_interval: np.ndarray  # interval of each distinct root
    root_offset: np.ndarray  # its time after the interval's start [s]


def _sorted_cuts(*, crossings: SignalCrossings, which: np.ndarray, owner: np.ndarray, n_int: int) -> _Cuts | None:
    """Every factor row's crossings (those of its signal ``which``) as cuts of its channel
    ``owner``; None when there are none."""
    n_signals = crossings.rows.shape[0]
    # Each signal's crossings in one block of a sort by signal, in time order.
    signal_order = np.argsort(crossings.signal, kind="stable")
    counts = np.bincount(crossings.signal, minlength=n_signals)
    lens = counts[which]
    n_cuts = int(lens.sum())
    if not n_cuts:
        return None
    block_start = np.concatenate([[0], np.cumsum(counts)[:-1]])[which]
    picked = signal_order[np.arange(n_cuts) + np.repeat(block_start - (np.cumsum(lens) - lens), lens)]
    # Roots only in the intervals some channel needs: restrict to the distinct ones.
    mask = np.zeros(crossings.signal.size, dtype=bool)
    mask[picked] = True
    used = np.flatnonzero(mask)
    k_u, t_u = crossings.interval[used], crossings.offset_s[used]
    position = (np.cumsum(mask) - 1)[picked]
    channel = np.repeat(owner, lens)
    order = np.lexsort((t_u[position], channel * n_int + k_u[position]))
    root, channel = position[order], channel[order]
    return _Cuts(channel=channel, interval=k_u[root], root=root, root_interval=k_u, root_offset=t_u)


def _cut_parts(*, cuts: _Cuts, at: np.ndarray, interval: np.ndarray, n_int: int, totals: bool,
               positive: np.ndarray, negative: np.ndarray) -> None:
    """Put each cut interval's pieces into ``positive`` and ``negative`` (in place; they
    hold the uncut intervals' parts): segments between consecutive roots, the last one
    ending at the interval's exact integral."""
    c_all, k_all = cuts.channel, cuts.interval
    seg, last = _cut_segments(c_all * n_int + k_all, at)
    k_last, c_last = k_all[last], c_all[last]
    whole = interval[k_last, c_last]
    tail = whole - at[last]
    if totals:
        n_ch = positive.size

        # Each cut interval's uncut parts out, its pieces in.
        def per_channel(values, channels):
            return np.bincount(channels, weights=values, minlength=n_ch)

        positive += (per_channel(np.maximum(seg, 0.0), c_all) + per_channel(np.maximum(tail, 0.0), c_last)
                     - per_channel(np.maximum(whole, 0.0), c_last))
        negative += (per_channel(np.maximum(-seg, 0.0), c_all) + per_channel(np.maximum(-tail, 0.0), c_last)
                     - per_channel(np.maximum(-whole, 0.0), c_last))
    else:
        positive[k_last, c_last] = np.maximum(tail, 0.0)
        negative[k_last, c_last] = np.maximum(-tail, 0.0)
        np.add.at(positive, (k_all, c_all), np.maximum(seg, 0.0))
        np.add.at(negative, (k_all, c_all), np.maximum(-seg, 0.0))


def _sign_changes_at_samples(*, trajectory: Trajectory, crossings: SignalCrossings, which: np.ndarray,
                             owner: np.ndarray, n_ch: int) -> np.ndarray:
    """Per channel, how often a held input's jump at a sample instant flips its sign
    (the product of its factors' signs before and after), shape (C,)."""
    z = trajectory.z
    rows, tiny = crossings.rows, crossings.tiny
    start_vals, end_vals = z @ rows.T, trajectory.z_end @ rows.T
    start_sign = np.where(np.abs(start_vals) <= tiny, 0.0, np.sign(start_vals))
    end_sign = np.where(np.abs(end_vals) <= tiny, 0.0, np.sign(end_vals))
    start_c = np.ones((z.shape[0], n_ch))
    end_c = np.ones((z.shape[0], n_ch))
    for f, c in enumerate(owner):
        start_c[:, c] *= start_sign[:, which[f]]
        end_c[:, c] *= end_sign[:, which[f]]
    return np.count_nonzero(end_c[:-2] * start_c[1:-1] < 0, axis=0)


def split_factored(
    *,
    integrator: IntervalIntegrator,
    trajectory: Trajectory,
    factors: list[np.ndarray],
    integral_at: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray],
    interval: np.ndarray,
    resets: bool = True,
    crossings: SignalCrossings | None = None,
    totals: bool = False,
    setup: CrossingSetup | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, SignalCrossings]:
    """Positive and negative parts of channels whose sign is a product of linear signals.

    Channel ``c`` changes sign exactly where one of its factor rows ``factors[c]``
    (shape (r, nz), r = 1 or 2) does (:func:`pipeline.energy.crossings.find_crossings`);
    each crossed interval's exact integral is cut there. An interval with no crossing is
    all-positive or all-negative: its exact interval integral needs nothing more.

    Parameters
    ----------
    integrator : IntervalIntegrator
        Needs its modal decomposition.
    trajectory : Trajectory
    factors : list of ndarray, each shape (r, nz)
    integral_at : callable
        ``integral_at(channel, root, zk, t)``: for each cut (``channel`` and ``root``,
        shape (R,)), the channel's exact integral over ``[0, t[root]]`` from the
        interval start ``zk[root]``; ``zk`` (shape (U, nz)) and ``t`` (shape (U,)) are
        per distinct root. The cuts come sorted by channel.
    interval : ndarray, shape (N - 1, C)
        Each channel's exact integral over each interval.
    resets : bool
        The loop's state jumps at sample instants (a held input is recomputed), so a
        channel can also change sign there.
    crossings : SignalCrossings, optional
        Crossings already found on this run; used when they cover every factor.
    totals : bool
        Return the sums over the run (shape (C,)) instead of per interval.
    setup : CrossingSetup, optional
        :func:`pipeline.energy.crossings.crossing_setup` of the factor rows stacked in
        order, when at hand (a loop's :class:`SplitPlan` keeps its ledger's).

    Returns
    -------
    positive, negative : ndarray, shape (N - 1, C), or (C,) with ``totals``
        Per interval, the integral where the channel is positive and minus it where
        negative (both >= 0).
    sign_changes : ndarray of int, shape (C,)
    crossings : SignalCrossings
        Those used (for reuse by other channels of the run).
    """
    every_row = np.concatenate(factors, axis=0)
    every_owner = np.concatenate([np.full(f.shape[0], c) for c, f in enumerate(factors)])
    # Channels share signals (one current is the flow of several ports): each distinct
    # signal's crossings are found once and handed to every channel that has it.
    which = None if crossings is None else crossings.indices_of(every_row)
    if which is None or np.any(which < 0):
        setup = setup if setup is not None else crossing_setup(integrator=integrator, rows=every_row)
        crossings = find_crossings(integrator=integrator, trajectory=trajectory, setup=setup, resets=resets)
        which = setup.which
    n_ch = len(factors)
    n_int = trajectory.z.shape[0] - 1
    positive = np.maximum(interval, 0.0)
    negative = np.maximum(-interval, 0.0)
    if totals:
        positive, negative = positive.sum(axis=0), negative.sum(axis=0)
    changes = np.zeros(n_ch, dtype=int)
    cuts = _sorted_cuts(crossings=crossings, which=which, owner=every_owner, n_int=n_int)
    if cuts is not None:
        at = integral_at(cuts.channel, cuts.root, trajectory.z[cuts.root_interval], cuts.root_offset)
        changes += np.bincount(cuts.channel, minlength=n_ch)
        _cut_parts(cuts=cuts, at=at, interval=interval, n_int=n_int, totals=totals,
                   positive=positive, negative=negative)
    if resets:
        changes += _sign_changes_at_samples(trajectory=trajectory, crossings=crossings, which=which,
                                            owner=every_owner, n_ch=n_ch)
    return positive, negative, changes, crossings


def integrate_abs_linear(
    *, integrator: IntervalIntegrator, row: np.ndarray, trajectory: Trajectory, grid: SubGrid | None = None,
    resets: bool = True, crossings: "SignalCrossings | None" = None,
) -> tuple[np.ndarray, int]:
    """Exact ``int_0^t |c^T z| dt`` at every sample (see :func:`split_factored`).

    Parameters
    ----------
    integrator : IntervalIntegrator
    row : ndarray, shape (nz,)
        ``c`` (for example an op-amp output current row [A per state unit]).
    trajectory : Trajectory
    grid : SubGrid, optional
        Sub-step states, for a loop without a usable eigendecomposition.
    resets : bool
        The state jumps at sample instants (see :func:`split_factored`).
    crossings : SignalCrossings, optional
        The run's crossings (:attr:`pipeline.energy.ledger.Ledger.crossings`): reused
        when ``c`` is among them.

    Returns
    -------
    cumulative : ndarray, shape (N,)
        ``int_0^{t_k} |c^T z| dt`` [signal unit x s].
    sign_changes : int
    """
    per_interval = trajectory.z[:-1] @ (row @ integrator.integral_map())
    modal = integrator.modal
    if modal is not None:
        modes, weight, to_modes = integrator.half_modes  # each conjugate pair once (the signal is real)
        cv = ((row * integrator.scale) @ modal.vec)[modes] * weight  # c^T in modal coordinates

        def integral_from_start(zk, t):
            return np.real((modal.phi1(modal.lam[None, modes], t[:, None]) * (zk @ to_modes)) @ cv)

        def integral_at(_channel, root, zk, t):
            return integral_from_start(zk, t)[root]

        signal = None if crossings is None or resets else crossings.index_of(row)
        if signal is not None:
            # The run's crossings of this signal, in time order (find_crossings keeps
            # each signal's in order): cut each crossed interval at its roots directly.
            pick = np.flatnonzero(crossings.signal == signal)
            k = crossings.interval[pick]
            at = integral_from_start(trajectory.z[k], crossings.offset_s[pick])
            pieces, last = _cut_segments(k, at)
            absolute = np.abs(per_interval)
            k_last = k[last]
            absolute[k_last] = (np.bincount(k, weights=np.abs(pieces), minlength=per_interval.size)[k_last]
                                + np.abs(per_interval[k_last] - at[last]))
            cumulative = np.zeros(per_interval.size + 1)
            np.cumsum(absolute, out=cumulative[1:])
            return cumulative, int(k.size)
        pos, neg, changes, _ = split_factored(integrator=integrator, trajectory=trajectory,
                                              factors=[row[None, :]], integral_at=integral_at,
                                              interval=per_interval[:, None], resets=resets, crossings=crossings)
        pos, neg, changes = pos[:, 0], neg[:, 0], int(changes[0])
    else:
        maps: dict[float, np.ndarray] = {}  # c^T Psi(t) of each sub-step length t

        def integral(zs: np.ndarray, t: float) -> np.ndarray:
            if t not in maps:
                maps[t] = row @ integrator.integral_map(t=t)
            return zs @ maps[t]

        pos, neg, changes = split_by_sign(integrator=integrator, trajectory=trajectory,
                                          value=lambda zs: zs @ row, integral=integral, points_per_period=16,
                                          grid=grid)
    cumulative = np.zeros(pos.size + 1)
    np.cumsum(pos + neg, out=cumulative[1:])
    return cumulative, changes


# ------------------------------------------------------------- every channel of a run
@dataclass(frozen=True, eq=False)
class SplitPlan:
    """How :func:`split_quadratic` splits each channel of one loop (no run in it).

    Parameters
    ----------
    classes : list of (SignClass, ndarray or None)
        :func:`channel_sign_classes` of each channel.
    factored : list of int
        Channels split by their linear factors (:func:`split_factored`): products, on a
        loop with a modal decomposition.
    general : list of int
        Channels split on the power itself (:func:`gross_energies`): the general ones,
        and products on a loop without a modal decomposition.
    setup : CrossingSetup or None
        :func:`pipeline.energy.crossings.crossing_setup` of the factored channels' rows,
        stacked in channel order (None without factored channels).
    """

    classes: list[tuple[SignClass, np.ndarray | None]]
    factored: list[int]
    general: list[int]
    setup: CrossingSetup | None

    @classmethod
    def of(cls, *, integrator: IntervalIntegrator, powers: list[np.ndarray],
           ports: list[np.ndarray | None] | None = None) -> "SplitPlan":
        """The plan for channels ``powers`` (with their ``ports``, see
        :func:`split_quadratic`) on the loop of ``integrator``."""
        ports = ports if ports is not None else [None] * len(powers)
        classes = channel_sign_classes(integrator=integrator, powers=powers, ports=ports)
        modal = integrator.modal is not None
        factored = [c for c, (sign_class, _) in enumerate(classes) if sign_class is SignClass.PRODUCT and modal]
        general = [c for c, (sign_class, _) in enumerate(classes)
                   if sign_class is SignClass.GENERAL or (sign_class is SignClass.PRODUCT and not modal)]
        setup = None
        if factored:
            rows = np.concatenate([classes[c][1] for c in factored], axis=0)
            setup = crossing_setup(integrator=integrator, rows=rows)
        return cls(classes=classes, factored=factored, general=general, setup=setup)


def _phi_matrix(mu: np.ndarray, small: np.ndarray, t: np.ndarray, growth: np.ndarray) -> np.ndarray:
    """``(exp(mu_ij t) - 1) / mu_ij`` for many ``t`` (shape (R,)), shape (R, n, n).

    ``growth`` is ``exp(lam t)`` (R, n), so ``exp(mu_ij t) = growth_i growth_j`` costs a
    product instead of an exponential. That difference loses about ``eps / |mu|`` of
    absolute accuracy, at most ``100 eps T`` outside ``small`` (``|mu| T < 1e-2``);
    there a Taylor series in ``x = mu t`` (``|x| < 1e-2``, seven terms) is exact to
    rounding.
    """
    out = growth[:, :, None] * growth[:, None, :] - 1.0
    out /= np.where(small, 1.0, mu)[None]
    if np.any(small):
        ii, jj = np.nonzero(small)
        x = mu[ii, jj][None, :] * t[:, None]
        series = np.ones_like(x)
        for k in range(8, 1, -1):
            series = 1.0 + series * x / k
        out[:, ii, jj] = t[:, None] * series
    return out


def _cut_integral(*, integrator: IntervalIntegrator, powers: list[np.ndarray]) -> Callable:
    """``integral_at`` of :func:`split_factored` for quadratic channels ``powers``: each
    channel's exact integral from an interval's start to a cut."""
    modal = integrator.modal
    if integrator.method == "lyapunov":
        # int_0^t z^T Q z = z0^T X z0 - z(t)^T X z(t) = -d^T X (2 z0 + d) with
        # d = z(t) - z0 = V (expm1(lam t) w): one state per cut, no (n, n) table of
        # exponentials, and d is accurate however short t is.
        solutions = integrator.lyapunov_solutions(powers)[0]
        vec = modal.vec * integrator.scale[:, None]
        modes, weight, to_modes = integrator.half_modes
        vec_half = (vec[:, modes] * weight[None, :]).T

        def integral_at(channel, root, zk, t):
            # Each conjugate pair once (the state is real): half the exponentials.
            d_all = np.real((np.expm1(t[:, None] * modal.lam[None, modes]) * (zk @ to_modes)) @ vec_half)
            d, z_cut = d_all[root], zk[root]
            out = np.empty(root.size)
            # The cuts come grouped by channel (split_factored sorts them so): one
            # product with each channel's X over its own block.
            bounds = np.searchsorted(channel, np.arange(len(solutions) + 1))
            for c, (lo, hi) in enumerate(zip(bounds[:-1], bounds[1:])):
                out[lo:hi] = -((d[lo:hi] @ solutions[c]) * (2.0 * z_cut[lo:hi] + d[lo:hi])).sum(axis=1)
            return out

        return integral_at
    # G(t) = V^-T [ (V^T Q V)_ij phi1(l_i + l_j, t) ] V^-1 at each cut's own t.
    outer = integrator.scale[:, None] * integrator.scale[None, :]
    mu = modal.lam[:, None] + modal.lam[None, :]
    small = np.abs(mu) * integrator.period < 1e-2
    qm = np.stack([modal.vec.T @ (power * outer) @ modal.vec for power in powers])

    def integral_at(channel, root, zk, t):
        w, t = modal.coordinates(zk / integrator.scale)[root], t[root]
        growth = np.exp(t[:, None] * modal.lam[None, :])
        weighted = qm[channel] * _phi_matrix(mu, small, t, growth)
        return np.real(((weighted @ w[:, :, None])[:, :, 0] * w).sum(axis=1))

    return integral_at


def split_quadratic(
    *, integrator: IntervalIntegrator, powers: list[np.ndarray], interval: np.ndarray, trajectory: Trajectory,
    ports: list[np.ndarray | None] | None = None, resets: bool = True, plan: SplitPlan | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, "SignalCrossings | None"]:
    """Gross positive and negative energy of quadratic channels over the whole run.

    Semidefinite channels never change sign; port-like channels (one positive and one
    negative eigenvalue, :func:`sign_factors`) go through :func:`split_factored`; any
    other, or a loop without a usable eigendecomposition, through
    :func:`gross_energies`.

    Parameters
    ----------
    integrator : IntervalIntegrator
    powers : list of ndarray, each shape (nz, nz)
    interval : ndarray, shape (N - 1, P)
        Each channel's exact energy over each interval [J].
    trajectory : Trajectory
    ports : list, optional
        Per channel, its port's ``[effort; flow]`` rows over ``z`` (shape (2, nz)), or
        None: the power is their product, exactly (no eigenvalue threshold).
    resets : bool
        See :func:`split_factored`.
    plan : SplitPlan, optional
        ``SplitPlan.of(integrator=integrator, powers=powers, ports=ports)``, when at hand
        (a loop's :class:`pipeline.energy.loop_energy.LoopEnergy` keeps its ledger's).

    Returns
    -------
    positive, negative : ndarray, shape (P,)
        [J], both >= 0.
    sign_changes : ndarray of int, shape (P,)
    crossings : SignalCrossings or None
        The port signals' crossings, for reuse (:attr:`pipeline.energy.ledger.Ledger.crossings`).
    """
    plan = plan if plan is not None else SplitPlan.of(integrator=integrator, powers=powers, ports=ports)
    n_ch = len(powers)
    factored, general = plan.factored, plan.general
    changes = np.zeros(n_ch, dtype=int)
    crossings = None
    # Whole intervals by their sign; split_factored sums its own channels.
    rest = [c for c in range(n_ch) if c not in factored]
    positive, negative = np.zeros(n_ch), np.zeros(n_ch)
    if rest:
        positive[rest] = np.maximum(interval[:, rest], 0.0).sum(axis=0)
        negative[rest] = np.maximum(-interval[:, rest], 0.0).sum(axis=0)
    if factored:
        integral_at = _cut_integral(integrator=integrator, powers=[powers[c] for c in factored])
        pos, neg, ch, crossings = split_factored(integrator=integrator, trajectory=trajectory,
                                                 factors=[plan.classes[c][1] for c in factored],
                                                 integral_at=integral_at, interval=interval[:, factored],
                                                 resets=resets, totals=True, setup=plan.setup)
        positive[factored], negative[factored], changes[factored] = pos, neg, ch
    if general:
        fine = SubGrid(integrator=integrator, trajectory=trajectory)
        pos, neg, ch = gross_energies(integrator=integrator, powers=[powers[c] for c in general],
                                      trajectory=trajectory, grid=fine)
        positive[general], negative[general], changes[general] = pos, neg, ch
    return positive, negative, changes, crossings


def cut_integrals(*, integrator: IntervalIntegrator, power: np.ndarray, starts: np.ndarray,
                  offsets_s: np.ndarray) -> np.ndarray:
    """Exact integrals of one quadratic channel from interval starts to offsets inside.

    The route :func:`split_quadratic` cuts a crossed interval with (Lyapunov solution or
    modal Gramian at each offset), for callers that need the energy at other instants
    (:mod:`pipeline.energy.supply`: a buffer's emptying instant).

    Parameters
    ----------
    integrator : IntervalIntegrator
        The loop's; needs its modal decomposition.
    power : ndarray, shape (nz, nz)
        Symmetric power matrix over the loop state [W per squared state unit].
    starts : ndarray, shape (U, nz)
        Loop states at the starts of the intervals.
    offsets_s : ndarray, shape (U,)
        Offsets into each interval [s], in ``[0, period]``.

    Returns
    -------
    ndarray, shape (U,)
        ``int_0^t z^T Q z dt`` from each start [J].
    """
    starts = np.atleast_2d(np.asarray(starts, dtype=float))
    offsets_s = np.asarray(offsets_s, dtype=float).reshape(-1)
    if not offsets_s.size:
        return np.zeros(0)
    integral_at = _cut_integral(integrator=integrator, powers=[power])
    return integral_at(np.zeros(offsets_s.size, dtype=int), np.arange(offsets_s.size), starts, offsets_s)
