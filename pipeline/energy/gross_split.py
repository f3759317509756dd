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

from typing import Callable

import numpy as np
import scipy.integrate
import scipy.linalg
import scipy.optimize

from pipeline.core.quadratic import quadratic_form, quadratic_forms
from pipeline.dynamics.simulate import Trajectory
from pipeline.energy.crossings import CROSSING_POINTS_PER_PERIOD, SignalCrossings, SubGrid, _bisect, _crossing_setup, _modal_pairs, _parallel, _phi_matrix, find_crossings
from pipeline.energy.integrator import IntervalIntegrator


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
    oscillation (:func:`_subdivisions`); in a sub-step whose end values differ in sign
    the crossing is found by root-finding on the exact channel ``value(exp(F t) z)`` and
    the sub-step's exact integral is split there.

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
        (both >= 0), per interval.
    sign_changes : int
        Sign changes found inside intervals and at sample instants (a held input can
        flip a channel's sign there).
    """
    grid = grid if grid is not None else SubGrid(integrator=integrator, trajectory=trajectory,
                                                points_per_period=points_per_period)
    m, h = grid.m, grid.h
    z, z_end = trajectory.z[:-1], trajectory.z_end[:-1]
    n_int = z.shape[0]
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
        split_first = np.zeros_like(pieces)
        if ks.size and modal_value is not None:
            starts = sub[ks, js]
            t_star = _bisect(lambda t: modal_value(starts, t), np.zeros(ks.size), np.full(ks.size, h))
            split_first[ks, js] = modal_integral(starts, t_star)
        else:
            for k, j in zip(ks, js):
                zk = sub[k, j]
                t_star = scipy.optimize.brentq(lambda t, zk=zk: float(value(integrator.state_at(zk, t))),
                                               0.0, h, xtol=1e-14 * h)
                split_first[k, j] = float(integral(zk[None, :], t_star)[0])
        crossed = np.zeros(pieces.shape, dtype=bool)
        crossed[ks, js] = True
        second = pieces - split_first
        pos = np.where(~crossed, np.clip(pieces, 0, None), np.clip(split_first, 0, None) + np.clip(second, 0, None))
        neg = np.where(~crossed, np.clip(-pieces, 0, None), np.clip(-split_first, 0, None) + np.clip(-second, 0, None))
        positive[lo:hi] = pos.sum(axis=1)
        negative[lo:hi] = neg.sum(axis=1)
        changes += int(ks.size)
    start = signs(value(z))
    end = signs(value(z_end))
    changes += int(np.count_nonzero(end[:-1] * start[1:] < 0))
    return positive, negative, changes


def _cut_segments(key: np.ndarray, at: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pieces of cut intervals: for cuts sorted by ``key`` (one key per channel and
    interval) and then by time, ``at`` the integral from the interval's start to each
    cut, returns each piece up to a cut (``at`` minus the previous cut's in the same
    interval) and a mask of each interval's last cut (its tail runs to the interval's
    end)."""
    new_key = key[1:] != key[:-1]
    first = np.concatenate(([True], new_key))
    last = np.concatenate((new_key, [True]))
    return at - np.where(first, 0.0, np.concatenate(([0.0], at[:-1]))), last


def _order_by_key_then_time(key: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``np.lexsort((t, key))`` for keys that are mostly distinct (one per channel and
    interval; the cuts of a run): a stable sort on the integer keys, then the few runs
    of equal keys by time. numpy's stable sort of a thousand unordered times costs
    about thirty times the integer sort of nearly sorted keys."""
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    tied = np.flatnonzero(sorted_key[1:] == sorted_key[:-1])
    if tied.size:
        members = np.zeros(order.size, dtype=bool)
        members[tied] = members[tied + 1] = True
        at = np.flatnonzero(members)  # whole runs of equal keys, in key order
        sub = order[at]
        order[at] = sub[np.lexsort((t[sub], key[sub]))]
    return order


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
        The run's crossings (:attr:`Ledger.crossings`): reused when ``c`` is among them.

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
        cache: dict[float, np.ndarray] = {}

        def integral(zs: np.ndarray, t: float) -> np.ndarray:
            if t not in cache:
                cache[t] = row @ integrator.integral_map(t=t)
            return zs @ cache[t]

        pos, neg, changes = split_by_sign(integrator=integrator, trajectory=trajectory,
                                          value=lambda zs: zs @ row, integral=integral, points_per_period=16,
                                          grid=grid)
    cumulative = np.zeros(pos.size + 1)
    np.cumsum(pos + neg, out=cumulative[1:])
    return cumulative, changes


def gross_energies(
    *, integrator: IntervalIntegrator, powers: list[np.ndarray], trajectory: Trajectory, grid: SubGrid
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gross supplied and absorbed energy of several quadratic channels in one pass.

    The method of :func:`split_by_sign` (sub-steps, exact sub-step integrals, each
    crossing located on the exact channel and the sub-step split there), with every
    channel evaluated by one matrix product over the shared sub-step grid and every
    crossing of every channel located at once.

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
        qm = np.einsum("ia,pij,jb->pab", modal.vec, qb, modal.vec)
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

                t_star = _bisect(value_at, np.zeros(ks.size), np.full(ks.size, grid.h))
                weights = modal.phi1(mu[None, :, :], t_star[:, None, None])
                first[ks, js, ps] = np.real(np.einsum("ki,kij,kj->k", w, qsel * weights, w))
            else:
                for c, (zk, p) in enumerate(zip(starts, ps)):
                    t_star = scipy.optimize.brentq(
                        lambda t, zk=zk, p=p: float(quadratic_form(integrator.state_at(zk, t), powers[p])),
                        0.0, grid.h, xtol=1e-14 * grid.h)
                    (g_first,) = integrator.gramians([powers[p]], t=t_star)
                    first[ks[c], js[c], p] = float(zk @ g_first @ zk)
        crossed = np.zeros(pieces.shape, dtype=bool)
        crossed[ks, js, ps] = True
        second = pieces - first
        pos = np.where(~crossed, np.clip(pieces, 0, None), np.clip(first, 0, None) + np.clip(second, 0, None))
        neg = np.where(~crossed, np.clip(-pieces, 0, None), np.clip(-first, 0, None) + np.clip(-second, 0, None))
        positive += pos.sum(axis=(0, 1))
        negative += neg.sum(axis=(0, 1))
        changes += np.bincount(ps, minlength=n_ch)
    start = signs(values_all[:-1])
    end = signs(quadratic_forms(trajectory.z_end[:-1], qstack))
    changes += np.count_nonzero(end[:-1] * start[1:] < 0, axis=0)
    return positive, negative, changes


# ------------------------------------------------------------- sign splits by factors
def sign_factors(power: np.ndarray, *, rtol: float = 1e-12) -> tuple[int, np.ndarray | None]:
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
    sign : int
        ``+1`` or ``-1`` for a semidefinite ``Q`` (the power never changes sign), ``0``
        for the product form, ``2`` for anything else (more than two signed terms).
    rows : ndarray or None, shape (2, nz)
        ``[g; h]`` for the product form.
    """
    values, vectors = np.linalg.eigh(power)
    big = float(np.max(np.abs(values), initial=0.0))
    keep = np.abs(values) > rtol * big
    n_pos = int(np.count_nonzero(keep & (values > 0)))
    n_neg = int(np.count_nonzero(keep & (values < 0)))
    if n_neg == 0:
        return 1, None
    if n_pos == 0:
        return -1, None
    if n_pos == 1 and n_neg == 1:
        a = np.sqrt(values[-1]) * vectors[:, -1]
        b = np.sqrt(-values[0]) * vectors[:, 0]
        return 0, np.stack([a + b, a - b])
    return 2, None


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
) -> tuple[np.ndarray, np.ndarray, np.ndarray, SignalCrossings]:
    """Positive and negative parts of channels whose sign is a product of linear signals.

    Channel ``c`` changes sign exactly where one of its factor rows ``factors[c]``
    (shape (r, nz), r = 1 or 2) does (:func:`find_crossings`); each crossed interval's
    exact integral is cut there. An interval with no crossing is all-positive or
    all-negative: its exact interval integral needs nothing more.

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
        crossings = find_crossings(integrator=integrator, trajectory=trajectory, rows=every_row, resets=resets)
        # Its signals are every_row's distinct directions, in the set-up's order.
        which = _crossing_setup(integrator=integrator, rows=every_row, points_per_period=CROSSING_POINTS_PER_PERIOD).which
    n_ch = len(factors)
    z = trajectory.z
    n_int = z.shape[0] - 1
    positive = np.maximum(interval, 0.0)
    negative = np.maximum(-interval, 0.0)
    if totals:
        positive, negative = positive.sum(axis=0), negative.sum(axis=0)
    changes = np.zeros(n_ch, dtype=int)
    # Every factor row's crossings (those of its signal), factor after factor: each
    # signal's crossings in one block of a sort by signal.
    # The smallest integer type: numpy's stable sort is a radix sort up to 16 bits.
    signal_order = np.argsort(crossings.signal.astype(np.min_scalar_type(crossings.rows.shape[0])), kind="stable")
    counts = np.bincount(crossings.signal, minlength=crossings.rows.shape[0])
    lens = counts[which]
    n_cuts = int(lens.sum())
    if n_cuts:
        block_start = np.concatenate([[0], np.cumsum(counts)[:-1]])[which]
        picked = signal_order[np.arange(n_cuts) + np.repeat(block_start - (np.cumsum(lens) - lens), lens)]
        # Roots only in the intervals some channel needs: restrict to the distinct ones.
        mask = np.zeros(crossings.signal.size, dtype=bool)
        mask[picked] = True
        used = np.flatnonzero(mask)
        k_u, t_u = crossings.interval[used], crossings.offset_s[used]
        position = (np.cumsum(mask) - 1)[picked]
        c_all = np.repeat(every_owner, lens)
        order = _order_by_key_then_time(c_all * n_int + k_u[position], t_u[position])
        root, c_all = position[order], c_all[order]
        k_all = k_u[root]
        zk = z[k_u]
        at = integral_at(c_all, root, zk, t_u)
        changes += np.bincount(c_all, minlength=n_ch)
        # Cut each crossed interval at its roots: segments between consecutive roots,
        # the last one ending at the interval's exact integral.
        seg, last = _cut_segments(c_all * n_int + k_all, at)
        k_last, c_last = k_all[last], c_all[last]
        whole = interval[k_last, c_last]
        tail = whole - at[last]
        if totals:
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
    if resets:
        # A held input can flip a channel's sign at a sample instant.
        rows, tiny = crossings.rows, crossings.tiny
        start_vals, end_vals = z @ rows.T, trajectory.z_end @ rows.T
        start_sign = np.where(np.abs(start_vals) <= tiny, 0.0, np.sign(start_vals))
        end_sign = np.where(np.abs(end_vals) <= tiny, 0.0, np.sign(end_vals))
        start_c = np.ones((z.shape[0], n_ch))
        end_c = np.ones((z.shape[0], n_ch))
        for f, c in enumerate(every_owner):
            start_c[:, c] *= start_sign[:, which[f]]
            end_c[:, c] *= end_sign[:, which[f]]
        changes += np.count_nonzero(end_c[:-2] * start_c[1:-1] < 0, axis=0)
    return positive, negative, changes, crossings


def _channel_kinds(*, integrator: IntervalIntegrator, powers: list[np.ndarray],
                   ports: list[np.ndarray | None]) -> list[tuple[int, np.ndarray | None]]:
    """:func:`sign_factors` of each channel (a port's rows when it has two distinct
    ones), in the integrator's state scaling; kept on the integrator per set of channels."""
    cache = integrator.__dict__.setdefault("_channel_kinds", {})
    key = b"".join([q.tobytes() for q in powers] + [b"-" if f is None else f.tobytes() for f in ports])
    if key in cache:
        return cache[key]
    outer = integrator.scale[:, None] * integrator.scale[None, :]
    kinds = []
    for q, port in zip(powers, ports):
        if port is not None and not _parallel(port[0], port[1]):
            kinds.append((0, port))
            continue
        # Inertia is invariant under congruence: the balanced matrix has the same signs
        # with its entries evened out (the eigenvalue threshold then means something).
        kind, rows = sign_factors(q * outer)
        kinds.append((kind, None if rows is None else rows / integrator.scale[None, :]))
    cache[key] = kinds
    return kinds


def split_quadratic(
    *, integrator: IntervalIntegrator, powers: list[np.ndarray], interval: np.ndarray, trajectory: Trajectory,
    ports: list[np.ndarray | None] | None = None, resets: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, "SignalCrossings | None"]:
    """Gross positive and negative energy of quadratic channels over the whole run.

    Semidefinite channels never change sign; port-like channels (one positive and one
    negative eigenvalue, :func:`sign_factors`) go through :func:`split_factored`; any
    other, or a loop without a usable eigendecomposition, through
    :func:`gross_energies`.

    Parameters
    ----------
    powers : list of ndarray, each shape (nz, nz)
    interval : ndarray, shape (N - 1, P)
        Each channel's exact energy over each interval [J].
    ports : list, optional
        Per channel, its port's ``[effort; flow]`` rows over ``z`` (shape (2, nz)), or
        None: the power is their product, exactly (no eigenvalue threshold).
    resets : bool
        See :func:`split_factored`.

    Returns
    -------
    positive, negative : ndarray, shape (P,)
        [J], both >= 0.
    sign_changes : ndarray of int, shape (P,)
    crossings : SignalCrossings or None
        The port signals' crossings, for reuse (:attr:`Ledger.crossings`).
    """
    n_ch = len(powers)
    changes = np.zeros(n_ch, dtype=int)
    crossings = None
    outer = integrator.scale[:, None] * integrator.scale[None, :]
    ports = ports if ports is not None else [None] * n_ch
    kinds = _channel_kinds(integrator=integrator, powers=powers, ports=ports)
    factored = [c for c, (kind, _) in enumerate(kinds) if kind == 0 and integrator.modal is not None]
    general = [c for c, (kind, _) in enumerate(kinds) if kind == 2 or (kind == 0 and integrator.modal is None)]
    # Whole intervals by their sign; split_factored sums its own channels.
    rest = [c for c in range(n_ch) if c not in factored]
    positive, negative = np.zeros(n_ch), np.zeros(n_ch)
    if rest:
        positive[rest] = np.maximum(interval[:, rest], 0.0).sum(axis=0)
        negative[rest] = np.maximum(-interval[:, rest], 0.0).sum(axis=0)
    if factored:
        modal = integrator.modal
        if integrator.method == "lyapunov":
            # int_0^t z^T Q z = z0^T X z0 - z(t)^T X z(t) = -d^T X (2 z0 + d) with
            # d = z(t) - z0 = V (expm1(lam t) w): one state per cut, no (n, n) table of
            # exponentials, and d is accurate however short t is.
            solutions = integrator._lyapunov_solutions([powers[c] for c in factored])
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
        else:
            mu, small = _modal_pairs(integrator)
            qm = np.stack([modal.vec.T @ (powers[c] * outer) @ modal.vec for c in factored])

            def integral_at(channel, root, zk, t):
                w, t = modal.coordinates(zk / integrator.scale)[root], t[root]
                growth = np.exp(t[:, None] * modal.lam[None, :])
                weighted = qm[channel] * _phi_matrix(mu, small, t, growth)
                return np.real(((weighted @ w[:, :, None])[:, :, 0] * w).sum(axis=1))

        pos, neg, ch, crossings = split_factored(integrator=integrator, trajectory=trajectory,
                                                 factors=[kinds[c][1] for c in factored], integral_at=integral_at,
                                                 interval=interval[:, factored], resets=resets, totals=True)
        positive[factored], negative[factored], changes[factored] = pos, neg, ch
    if general:
        fine = SubGrid(integrator=integrator, trajectory=trajectory)
        pos, neg, ch = gross_energies(integrator=integrator, powers=[powers[c] for c in general],
                                      trajectory=trajectory, grid=fine)
        positive[general], negative[general], changes[general] = pos, neg, ch
    return positive, negative, changes, crossings
