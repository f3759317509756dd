"""Where linear signals of a run change sign, exactly, and the sub-step grid that finds them.

A port's power is effort x flow, two *linear* signals ``row @ z(t)`` of the state, so it
changes sign exactly where one of them does. :func:`find_crossings` finds every sign
change of a set of such signals inside a run's intervals: their values on sub-steps
sized for the fastest surviving oscillation bracket each crossing, and Halley's
iteration on the exact signal (eigendecomposition) locates it. What depends only on
the loop and the signals is :class:`CrossingSetup` (:func:`crossing_setup`; a loop's
:class:`pipeline.energy.loop_energy.LoopEnergy` keeps its ledger's). :class:`SubGrid`
holds a run's states at those sub-steps for the general route of
:mod:`pipeline.energy.gross_split`. docs/concepts.md "How the ledger is exact" says where a fixed
sub-step can still miss a pair of crossings.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.linalg

from pipeline.dynamics.simulate import Trajectory
from pipeline.energy.integrator import IntervalIntegrator


def subdivisions(integrator: IntervalIntegrator, *, points_per_period: int) -> int:
    """Sub-steps per sample interval so that the fastest oscillation that survives an
    interval is sampled ``points_per_period`` times per period: a channel can then change
    sign twice inside one sample interval and still be seen.

    Shared by the crossing search (:class:`SubGrid`) and the peak search
    (:mod:`pipeline.energy.peaks`), so both look at the same sub-steps.

    Parameters
    ----------
    integrator : IntervalIntegrator
        The run's exact interval integrator (its loop's eigenvalues [1/s] and period [s]).
    points_per_period : int
        Sub-steps per period of the fastest surviving oscillation [-].

    Returns
    -------
    int
        Sub-steps per sample interval, at least 1.
    """
    eig = integrator.modal.lam if integrator.modal is not None else np.linalg.eigvals(integrator.balanced)
    alive = np.abs(eig.real) * integrator.period < 50.0
    omega = float(np.max(np.abs(eig.imag[alive]), initial=0.0))
    return max(1, int(np.ceil(points_per_period * omega * integrator.period / (2 * np.pi))))


class SubGrid:
    """States at the sub-steps of every sample interval, in chunks of intervals.

    Shared by all the channels of one run whose sign changes are searched. A run's grid
    is kept in memory when small (the usual case) and recomputed chunk by chunk for long
    runs, so memory stays bounded.
    """

    #: Intervals per chunk, and the largest grid [bytes] kept between channels.
    CHUNK = 50_000
    KEEP_BYTES = 64 * 2**20

    def __init__(self, *, integrator: IntervalIntegrator, trajectory: Trajectory, points_per_period: int = 16):
        self.m = subdivisions(integrator, points_per_period=points_per_period)
        self.h = integrator.period / self.m
        # float64: the sub-steps only bracket crossings (the exact end state is put back).
        self._step = scipy.linalg.expm(integrator.balanced * self.h) * integrator.scale[:, None] / integrator.scale[None, :]
        self._z, self._z_end = trajectory.z[:-1], trajectory.z_end[:-1]
        size = self._z.shape[0] * (self.m + 1) * self._z.shape[1] * 8
        self._kept: list | None = [] if size <= self.KEEP_BYTES else None

    def _build(self, lo: int, hi: int) -> np.ndarray:
        # Sub-step-major while stepping (each product on a contiguous block), then
        # interval-major for the consumers.
        sub = np.empty((self.m + 1, hi - lo, self._z.shape[1]))
        sub[0] = self._z[lo:hi]
        for j in range(self.m):
            np.matmul(sub[j], self._step.T, out=sub[j + 1])
        sub[self.m] = self._z_end[lo:hi]  # the exact end state (avoids drift of the sub-steps)
        return np.ascontiguousarray(sub.transpose(1, 0, 2))

    def chunks(self):
        """Yield ``(lo, hi, states)``; states shape (hi - lo, m + 1, nz)."""
        if self._kept:
            yield from self._kept
            return
        n_int = self._z.shape[0]
        for lo in range(0, n_int, self.CHUNK):
            hi = min(lo + self.CHUNK, n_int)
            item = (lo, hi, self._build(lo, hi))
            if self._kept is not None:
                self._kept.append(item)
            yield item


@dataclass(frozen=True, eq=False)
class SignalCrossings:
    """Where linear signals ``row @ z(t)`` of one run change sign inside its intervals.

    Parameters
    ----------
    rows : ndarray, shape (F, nz)
        The signals, each scaled to a largest entry of 1 (distinct up to scale).
    interval : ndarray of int, shape (R,)
        Index ``k`` of the interval of each crossing.
    offset_s : ndarray, shape (R,)
        Time of each crossing after the interval's start [s].
    signal : ndarray of int, shape (R,)
        Row of each crossing.
    tiny : ndarray, shape (F,)
        Each signal's rounding level (values below it have no sign).
    """

    rows: np.ndarray
    interval: np.ndarray
    offset_s: np.ndarray
    signal: np.ndarray
    tiny: np.ndarray

    def index_of(self, row: np.ndarray) -> int | None:
        """Index of the signal parallel to ``row``, or None."""
        found = self.indices_of(np.atleast_2d(row))[0]
        return None if found < 0 else int(found)

    def indices_of(self, rows: np.ndarray) -> np.ndarray:
        """:meth:`index_of` for each row of ``rows`` (shape (R, nz)); -1 for none."""
        units = _unit_directions(rows)
        same = np.abs(units[:, None, :] - self.rows[None, :, :]).max(axis=2) <= DIRECTION_RTOL
        return np.where(same.any(axis=1), np.argmax(same, axis=1), -1)


#: Rows that agree to this (relative, after scaling to a largest entry of 1) are one signal.
DIRECTION_RTOL = 1e-12


#: Sub-steps per period of the fastest oscillation when bracketing crossings
#: (:func:`crossing_setup`).
CROSSING_POINTS_PER_PERIOD = 16


class CrossingSetup(NamedTuple):
    """What :func:`find_crossings` needs of a set of signals on a loop (no run in it).

    Attributes
    ----------
    rows : ndarray, shape (F, nz)
        The distinct signal rows, each scaled to a largest entry of 1.
    which : ndarray of int, shape (R,)
        Which distinct row each given row is (``rows[which[i]]`` parallel to row ``i``).
    m : int
        Sub-steps per interval.
    h : float
        Sub-step length [s].
    sub_rows : ndarray, shape (nz, (m + 1) F)
        ``rows @ Phi_h^j`` for j = 0..m, transposed: ``z @ sub_rows`` is every sub-step
        value of every signal over the interval that starts at ``z``.
    sub_rows_open : ndarray, shape (nz, m F)
        The same without j = m (a loop without resets: the next sample closes the interval).
    lam : ndarray of complex, shape (kept,)
        The kept modes' eigenvalues [1/s] (modes dead within a sub-step left out; each
        complex-conjugate pair once).
    amp : ndarray of complex, shape (F, kept)
        The signals' amplitudes on those modes (with the pair weight).
    inv_kept : ndarray of complex, shape (kept, nz)
        Their rows of ``V^-1`` (balanced coordinates).
    derivatives : ndarray of complex, shape (kept, 3)
        Powers 0..2 of ``lam``: the signal and its first two derivatives in one product.
    """

    rows: np.ndarray
    which: np.ndarray
    m: int
    h: float
    sub_rows: np.ndarray
    sub_rows_open: np.ndarray
    lam: np.ndarray
    amp: np.ndarray
    inv_kept: np.ndarray
    derivatives: np.ndarray


def crossing_setup(*, integrator: IntervalIntegrator, rows: np.ndarray,
                   points_per_period: int = CROSSING_POINTS_PER_PERIOD) -> CrossingSetup:
    """The :class:`CrossingSetup` of the linear signals ``rows @ z`` on a loop.

    Parameters
    ----------
    integrator : IntervalIntegrator
        The loop's; needs its modal decomposition.
    rows : ndarray, shape (R, nz)
        Signal rows (parallel rows are merged: a signal's sign changes do not depend on
        its scale).
    points_per_period : int
        Sub-steps per period of the fastest oscillation that survives an interval. 16,
        twice what the Nyquist rate asks of a linear signal: at 8, two modes on a coarse
        grid (5 ms samples) hid pairs of crossings a sub-step apart
        (``tests/core/test_ledger_kernels.py``).

    Returns
    -------
    CrossingSetup
    """
    modal = integrator.modal
    rows, which = _distinct_directions(rows)
    m = subdivisions(integrator, points_per_period=points_per_period)
    h = integrator.period / m
    # rows @ Phi_h^j for j = 0..m: every sub-step value of every signal is one product.
    # From the eigendecomposition (float64 is plenty: these only bracket).
    stepb = np.real((modal.vec * np.exp(modal.lam * h)[None, :]) @ modal.inv)
    step = integrator.transition_at(h) if m == 1 else stepb * integrator.scale[:, None] / integrator.scale[None, :]
    stacked = [rows]
    for _ in range(m):
        stacked.append(stacked[-1] @ step)
    sub_rows = np.ascontiguousarray(np.concatenate(stacked, axis=0).T)  # (nz, (m + 1) F)
    # Without resets an interval ends where the next begins: its last sub-step value is
    # the next sample's first, so j = 0..m-1 suffice (and the brackets run on unbroken).
    sub_rows_open = np.ascontiguousarray(sub_rows[:, :m * rows.shape[0]])
    # Modal amplitudes of each signal: row @ z(t) = Re(sum_i amp_i w_i exp(lam_i t)).
    # Modes that die within a small fraction of a sub-step (the BPE's -1.6e9 1/s pole)
    # are left out: at a continuous loop's sample instants they hold only rounding, and
    # their derivative would throw the iteration off. Of a complex-conjugate pair one
    # mode is kept, twice (the signal is real).
    modes, weight = modal.real_half
    alive = modal.lam[modes].real * h > -50.0
    kept, weight = modes[alive], weight[alive]
    lam = modal.lam[kept]
    amp = ((rows * integrator.scale[None, :]) @ modal.vec)[:, kept] * weight
    derivatives = np.stack([np.ones_like(lam), lam, lam * lam], axis=1)
    return CrossingSetup(rows=rows, which=which, m=m, h=h, sub_rows=sub_rows, sub_rows_open=sub_rows_open,
                         lam=lam, amp=amp, inv_kept=np.ascontiguousarray(modal.inv[kept]), derivatives=derivatives)


def find_crossings(
    *, integrator: IntervalIntegrator, trajectory: Trajectory, setup: CrossingSetup, resets: bool = True,
) -> SignalCrossings:
    """Every sign change of the linear signals ``setup.rows @ z(t)`` inside the run's intervals.

    Each interval is cut into sub-steps fine enough for its fastest surviving oscillation
    (:func:`crossing_setup`); the signals' values there (one matrix product for all)
    bracket every crossing (:func:`_bracket_crossings`), and each is located by
    safeguarded Halley iteration on the exact signal ``row @ exp(F t) z_k``
    (:func:`_locate_crossings`, modal coordinates).

    Parameters
    ----------
    integrator : IntervalIntegrator
        The loop's (its state scaling).
    trajectory : Trajectory
    setup : CrossingSetup
        The signals on this loop.
    resets : bool
        Whether the state jumps at sample instants (a held input). Without, each
        interval's end value is taken from the next sample.

    Returns
    -------
    SignalCrossings
        In interval order, each signal's crossings in time order.
    """
    z = trajectory.z
    n_int = z.shape[0] - 1
    m, n_f = setup.m, setup.rows.shape[0]
    # Rounding level of each signal: 1e-13 of a bound on its largest value (the states'
    # 2-norms over the run bound their largest entries, and cost one pass).
    tiny = 1e-13 * np.maximum(np.abs(setup.rows) @ np.sqrt(np.einsum("ij,ij->j", z, z)), 1e-300)

    found_k, found_t, found_f = [np.zeros(0, dtype=int)], [np.zeros(0)], [np.zeros(0, dtype=int)]
    rows_per_chunk = max(1, 2**21 // ((m + 1) * n_f))
    for lo in range(0, n_int, rows_per_chunk):
        hi = min(lo + rows_per_chunk, n_int)
        ks, js, fs, v0, v1 = _bracket_crossings(z=z, lo=lo, hi=hi, setup=setup, resets=resets, tiny=tiny)
        if not ks.size:
            continue
        coef = setup.amp[fs] * ((z[lo + ks] / integrator.scale) @ setup.inv_kept.T)
        found_k.append(lo + ks)
        found_t.append(_locate_crossings(setup=setup, coef=coef, js=js, v0=v0, v1=v1))
        found_f.append(fs)
    return SignalCrossings(rows=setup.rows, interval=np.concatenate(found_k), offset_s=np.concatenate(found_t),
                           signal=np.concatenate(found_f), tiny=tiny)


def _bracket_crossings(*, z: np.ndarray, lo: int, hi: int, setup: CrossingSetup, resets: bool,
                       tiny: np.ndarray) -> tuple[np.ndarray, ...]:
    """The sub-steps of intervals ``lo..hi-1`` whose end values differ in sign:
    ``(ks, js, fs, v0, v1)``, interval (from ``lo``), sub-step and signal of each, and
    the signal's values at the sub-step's ends (neither at rounding level ``tiny``)."""
    m, n_f = setup.m, setup.rows.shape[0]
    if resets:
        vals = (z[lo:hi] @ setup.sub_rows).reshape(hi - lo, m + 1, n_f)
        # Sign bits first (cheap), then drop brackets with an end at rounding level.
        negative_bit = np.signbit(vals)
        flips = negative_bit[:, :-1] ^ negative_bit[:, 1:]
        ks, js, fs = np.unravel_index(np.flatnonzero(flips), flips.shape)
        v0, v1 = vals[ks, js, fs], vals[ks, js + 1, fs]
    else:
        # Sub-step values in time order, one row per sub-step (the next chunk's first
        # sample closes this one's last interval).
        vals = (z[lo:hi + 1] @ setup.sub_rows_open).reshape(-1, n_f)[: (hi - lo) * m + 1]
        negative_bit = np.signbit(vals)
        at, fs = np.divmod(np.flatnonzero(negative_bit[:-1] ^ negative_bit[1:]), n_f)
        v0, v1 = vals[at, fs], vals[at + 1, fs]
        ks, js = np.divmod(at, m)
    keep = (np.abs(v0) > tiny[fs]) & (np.abs(v1) > tiny[fs])
    return ks[keep], js[keep], fs[keep], v0[keep], v1[keep]


def _locate_crossings(*, setup: CrossingSetup, coef: np.ndarray, js: np.ndarray, v0: np.ndarray,
                      v1: np.ndarray) -> np.ndarray:
    """Crossing times after their intervals' starts [s], by safeguarded Halley iteration
    on ``Re(sum_i coef_i exp(lam_i t))`` (``coef`` shape (R, kept)) inside each bracket
    ``[js h, (js + 1) h]`` with end values ``v0``, ``v1``."""
    h, lam, derivatives = setup.h, setup.lam, setup.derivatives
    a, b = js * h, (js + 1) * h
    # Start from the chord between the bracket's grid values.
    t = a + h * v0 / (v0 - v1)
    f_a = np.sign(v0)
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(60):
            f, df, ddf = np.real((np.exp(t[:, None] * lam[None, :]) * coef) @ derivatives).T
            same = np.sign(f) == f_a
            a = np.where(same, t, a)
            b = np.where(same, b, t)
            # Halley's step (cubic convergence: two or three iterates from the chord);
            # a zero denominator gives an infinite or undefined step, which is not
            # inside the bracket, so that iterate bisects instead.
            step_t = 2 * f * df / (2 * df * df - f * ddf)
            t_new = t - step_t
            inside = (t_new >= a) & (t_new <= b)
            t = np.where(inside, t_new, 0.5 * (a + b))
            # A cut misplaced by d misassigns about |p'| d^2 of energy, so 1e-9 of a
            # sub-step is far below rounding. Halley's error after a step of size s
            # is of order (omega s)^2 s, with omega h < 1 on this grid: a step below
            # 1e-5 h leaves far less than 1e-9 h (on the BPE run, the next steps are
            # all below 3e-14 h), so the iterate it produced is accepted without
            # another evaluation.
            if np.all((inside & (np.abs(step_t) <= 1e-5 * h)) | (b - a <= 1e-9 * h)):
                break
    return t


def _unit_directions(rows: np.ndarray) -> np.ndarray:
    """Rows scaled to a largest entry of +1 (the sign of the largest-magnitude entry)."""
    rows = np.atleast_2d(rows)
    big = rows[np.arange(rows.shape[0]), np.argmax(np.abs(rows), axis=1)][:, None]
    return rows / np.where(big == 0, 1.0, big)


def _distinct_directions(rows: np.ndarray, *, rtol: float = DIRECTION_RTOL) -> tuple[np.ndarray, np.ndarray]:
    """Rows up to a nonzero factor: ``(distinct, which)`` with ``rows[i]`` parallel to
    ``distinct[which[i]]`` (a signal's sign changes do not depend on its scale)."""
    units = _unit_directions(rows)
    same = np.abs(units[:, None, :] - units[None, :, :]).max(axis=2) <= rtol
    first = np.argmax(same, axis=1)  # the first row each one is parallel to
    keep = np.flatnonzero(first == np.arange(units.shape[0]))
    which = np.searchsorted(keep, first)
    return units[keep], which
