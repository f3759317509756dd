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

from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np
import scipy.integrate
import scipy.linalg
import scipy.optimize

from pipeline.dynamics.simulate import Trajectory
from pipeline.energy.integrator import IntervalIntegrator


def _bisect(f: Callable[[np.ndarray], np.ndarray], lo: np.ndarray, hi: np.ndarray, *, rtol: float = 1e-14) -> np.ndarray:
    """Roots of ``f`` in many brackets ``[lo, hi]`` (``f(lo) f(hi) < 0``) at once.

    The Illinois variant of regula falsi: superlinear for the smooth channels here
    (about ten evaluations instead of bisection's 47), and it never leaves its bracket.
    """
    f_lo, f_hi = f(lo), f(hi)
    width = hi - lo
    side = np.zeros(lo.shape, dtype=np.int8)
    x = 0.5 * (lo + hi)
    for _ in range(100):
        denom = f_hi - f_lo
        x = np.where(denom != 0, hi - f_hi * (hi - lo) / np.where(denom != 0, denom, 1.0), 0.5 * (lo + hi))
        x = np.clip(x, lo, hi)
        f_x = f(x)
        left = np.sign(f_x) == np.sign(f_lo)
        # Move the bracket end on the root's side; halve the stale end's value when the
        # same end is kept twice (Illinois), which restores superlinear convergence.
        lo = np.where(left, x, lo)
        f_lo = np.where(left, f_x, np.where(side == -1, 0.5 * f_lo, f_lo))
        hi = np.where(left, hi, x)
        f_hi = np.where(left, np.where(side == 1, 0.5 * f_hi, f_hi), f_x)
        side = np.where(left, 1, -1).astype(np.int8)
        if np.all((hi - lo <= rtol * width) | (f_x == 0)):
            break
    return x


def _subdivisions(integrator: IntervalIntegrator, *, points_per_period: int) -> int:
    """Sub-steps per interval so that the fastest oscillation that survives an interval
    is sampled ``points_per_period`` times per period: a channel can then change sign
    twice inside one sample interval and still be seen."""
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
        self.m = _subdivisions(integrator, points_per_period=points_per_period)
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
#: (:func:`find_crossings`).
CROSSING_POINTS_PER_PERIOD = 16


class _CrossingSetup(NamedTuple):
    """What :func:`find_crossings` needs of a set of signals on a loop."""

    rows: np.ndarray  # the distinct signal rows, shape (F, nz)
    which: np.ndarray  # which distinct row each given row is
    m: int  # sub-steps per interval
    h: float  # sub-step length [s]
    sub_rows: np.ndarray  # rows @ Phi_h^j for j = 0..m, shape (nz, (m + 1) F)
    sub_rows_open: np.ndarray  # the same without j = m, shape (nz, m F)
    lam: np.ndarray  # the kept modes' eigenvalues
    amp: np.ndarray  # the signals' amplitudes on them, shape (F, kept)
    inv_kept: np.ndarray  # their rows of V^-1
    derivatives: np.ndarray  # powers 0..2 of lam, shape (kept, 3)


def _crossing_setup(*, integrator: IntervalIntegrator, rows: np.ndarray, points_per_period: int) -> _CrossingSetup:
    """:class:`_CrossingSetup` of a set of signals on a loop, kept on the integrator."""
    cache = integrator.__dict__.setdefault("_crossing_setup", {})
    key = (rows.tobytes(), rows.shape, points_per_period)
    if key in cache:
        return cache[key]
    modal = integrator.modal
    rows, which = _distinct_directions(rows)
    m = _subdivisions(integrator, points_per_period=points_per_period)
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
    # The signal and its first two derivatives in one product: sum_i e_i lam_i^d.
    derivatives = np.stack([np.ones_like(lam), lam, lam * lam], axis=1)
    cache[key] = _CrossingSetup(rows=rows, which=which, m=m, h=h, sub_rows=sub_rows, sub_rows_open=sub_rows_open,
                                lam=lam, amp=amp, inv_kept=np.ascontiguousarray(modal.inv[kept]),
                                derivatives=derivatives)
    return cache[key]


def find_crossings(
    *, integrator: IntervalIntegrator, trajectory: Trajectory, rows: np.ndarray,
    points_per_period: int = CROSSING_POINTS_PER_PERIOD, resets: bool = True,
) -> SignalCrossings:
    """Every sign change of the linear signals ``rows @ z(t)`` inside the run's intervals.

    Each interval is cut into sub-steps fine enough for its fastest surviving oscillation
    (:func:`_subdivisions`); the signals' values there (one matrix product for all:
    ``row @ Phi_h^j`` is formed once) bracket every crossing, and each is located by
    safeguarded Halley iteration on the exact signal ``row @ exp(F t) z_k`` (modal
    coordinates; needs the integrator's eigendecomposition).

    Parameters
    ----------
    integrator : IntervalIntegrator
    trajectory : Trajectory
    rows : ndarray, shape (F, nz)
        Signal rows (parallel rows are merged).
    points_per_period : int
        Sub-steps per period of the fastest oscillation. 16, twice what the Nyquist
        rate asks of a linear signal: at 8, two modes on a coarse grid (5 ms samples)
        hid pairs of crossings a sub-step apart (``tests/test_ledger_kernels.py``).
    resets : bool
        Whether the state jumps at sample instants (a held input). Without, each
        interval's end value is taken from the next sample.

    Returns
    -------
    SignalCrossings
    """
    z = trajectory.z
    n_int = z.shape[0] - 1
    setup = _crossing_setup(integrator=integrator, rows=rows, points_per_period=points_per_period)
    rows, m, h, lam, amp, inv_kept, derivatives = (setup.rows, setup.m, setup.h, setup.lam, setup.amp,
                                                   setup.inv_kept, setup.derivatives)
    n_f = rows.shape[0]
    # Rounding level of each signal: 1e-13 of a bound on its largest value (the states'
    # 2-norms over the run bound their largest entries, and cost one pass).
    tiny = 1e-13 * np.maximum(np.abs(rows) @ np.sqrt(np.einsum("ij,ij->j", z, z)), 1e-300)

    found_k, found_t, found_f = [np.zeros(0, dtype=int)], [np.zeros(0)], [np.zeros(0, dtype=int)]
    rows_per_chunk = max(1, 2**21 // ((m + 1) * n_f))
    for lo in range(0, n_int, rows_per_chunk):
        hi = min(lo + rows_per_chunk, n_int)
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
        ks, js, fs, v0, v1 = ks[keep], js[keep], fs[keep], v0[keep], v1[keep]
        if not ks.size:
            continue
        a, b = js * h, (js + 1) * h
        coef = amp[fs] * ((z[lo + ks] / integrator.scale) @ inv_kept.T)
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
        found_k.append(lo + ks)
        found_t.append(t)
        found_f.append(fs)
    return SignalCrossings(rows=rows, interval=np.concatenate(found_k), offset_s=np.concatenate(found_t),
                           signal=np.concatenate(found_f), tiny=tiny)


def _unit_directions(rows: np.ndarray) -> np.ndarray:
    """Rows scaled to a largest entry of +1 (the sign of the largest-magnitude entry)."""
    rows = np.atleast_2d(rows)
    big = rows[np.arange(rows.shape[0]), np.argmax(np.abs(rows), axis=1)][:, None]
    return rows / np.where(big == 0, 1.0, big)


def _parallel(a: np.ndarray, b: np.ndarray, *, rtol: float = DIRECTION_RTOL) -> bool:
    """Whether two rows are equal up to a nonzero factor (as :func:`_distinct_directions`)."""
    big_a, big_b = a[np.argmax(np.abs(a))], b[np.argmax(np.abs(b))]
    return bool(np.abs(a / (big_a or 1.0) - b / (big_b or 1.0)).max() <= rtol)


def _distinct_directions(rows: np.ndarray, *, rtol: float = DIRECTION_RTOL) -> tuple[np.ndarray, np.ndarray]:
    """Rows up to a nonzero factor: ``(distinct, which)`` with ``rows[i]`` parallel to
    ``distinct[which[i]]`` (a signal's sign changes do not depend on its scale)."""
    units = _unit_directions(rows)
    same = np.abs(units[:, None, :] - units[None, :, :]).max(axis=2) <= rtol
    first = np.argmax(same, axis=1)  # the first row each one is parallel to
    keep = np.flatnonzero(first == np.arange(units.shape[0]))
    which = np.searchsorted(keep, first)
    return units[keep], which


def _modal_pairs(integrator: IntervalIntegrator) -> tuple[np.ndarray, np.ndarray]:
    """``mu_ij = lam_i + lam_j`` and the pairs with ``|mu| T < 1e-2`` (cached)."""
    cache = integrator.__dict__
    if "_modal_pairs" not in cache:
        lam = integrator.modal.lam
        mu = lam[:, None] + lam[None, :]
        cache["_modal_pairs"] = (mu, np.abs(mu) * integrator.period < 1e-2)
    return cache["_modal_pairs"]
