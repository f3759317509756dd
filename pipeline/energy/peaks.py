"""Exact peaks and band crossings of a run's signals between its samples.

A run's energies are exact at any sample count, and so are its peaks and settling times
here: between samples the loop is ``z' = F z``, so a linear signal ``c^T z`` (a voltage,
a force) and a quadratic form ``z^T Q z`` (a power, a stored energy) are known in closed
form at every instant, ``z(t) = exp(F t) z_k`` (the integrator's eigendecomposition).
The largest value over the horizon is the largest over the candidates: every sample
value (and, for a loop with resets, each interval's value just before the reset) and
every interior stationary point, a zero of the signal's time derivative (``c^T F z``;
``z^T (F^T Q + Q F) z``). Those zeros are bracketed on the sub-steps the crossing search
uses (:mod:`pipeline.energy.crossings`: 16 per period of the fastest surviving
oscillation) and located by Newton's iteration safeguarded by bisection on the exact
derivative.

Cost: every candidate interval is first screened by a bound of the signal over the
whole interval from its modal amplitudes (:meth:`_Signal.bound`; exact for a single
oscillating mode), so only the intervals that could beat the largest sample value (or,
for a band, reach the threshold) are evaluated on the sub-steps.

README "How the ledger is exact" (peaks and settling times).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.dynamics.simulate import Trajectory
from pipeline.energy.crossings import CROSSING_POINTS_PER_PERIOD, SubGrid, _subdivisions
from pipeline.energy.integrator import IntervalIntegrator


#: A bracketed stationary point is refined only when the signal at one of its sub-step
#: ends reaches this fraction of the value to beat. Between sub-steps 1/8 of the fastest
#: period of a quadratic form apart, a form rises at most 1/cos(pi/8) - 1 (8 %) above
#: its larger end value; 0.5 leaves a wide margin and still skips most brackets.
REFINE_FRACTION = 0.5


#: Intervals evaluated together on the sub-steps (bounds the work arrays to a few MB).
CHUNK_INTERVALS = 2048

#: The settling search's first chunk from the end (then doubled up to CHUNK_INTERVALS).
FIRST_CHUNK_INTERVALS = 16


@dataclass(frozen=True)
class Peak:
    """The largest value of a signal over a run's horizon.

    Parameters
    ----------
    value : float
        The peak (of ``|g|`` or of ``g``, as asked) [signal units].
    time_s : float
        When it is reached [s] (the left limit just before a reset is reported at the
        reset instant).
    exact : bool
        False when the loop has no modal decomposition (a defective generator): the
        peak is then the largest value on the sub-steps alone.
    """

    value: float
    time_s: float
    exact: bool = True


# ------------------------------------------------------------------------ signals
class _Signal:
    """A scalar function of the loop state ``g(z)`` with its time derivatives along
    ``z' = F z`` and a bound over an interval from modal amplitudes."""

    def values(self, z: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def derivatives(self, z: np.ndarray, z1: np.ndarray, z2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError

    def bound(self, *, amplitude: np.ndarray, basis: np.ndarray) -> np.ndarray:
        """An upper bound of ``|g|`` over each interval, shape (K,).

        ``amplitude`` (K, n): ``|w_i| max(1, exp(Re(lam_i) T))``, the largest size of
        each mode's coordinate over the interval; ``basis`` (nz, n): the modes'
        eigenvectors in loop coordinates (``z = basis w``)."""
        raise NotImplementedError


@dataclass(frozen=True, eq=False)
class LinearSignal(_Signal):
    """``g = row @ z`` [signal units]; ``row`` shape (nz,)."""

    row: np.ndarray

    def values(self, z):
        return z @ self.row

    def derivatives(self, z, z1, z2):
        return z @ self.row, z1 @ self.row, z2 @ self.row

    def bound(self, *, amplitude, basis):
        return amplitude @ np.abs(self.row @ basis)


@dataclass(frozen=True, eq=False)
class QuadraticSignal(_Signal):
    """``g = z^T Q z`` [signal units]; ``matrix`` shape (nz, nz), made symmetric."""

    matrix: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "matrix", 0.5 * (self.matrix + self.matrix.T))

    def values(self, z):
        return np.einsum("ij,ij->i", z @ self.matrix, z)

    def derivatives(self, z, z1, z2):
        qz, qz1 = z @ self.matrix, z1 @ self.matrix
        g = np.einsum("ij,ij->i", qz, z)
        g1 = 2.0 * np.einsum("ij,ij->i", qz, z1)
        g2 = 2.0 * (np.einsum("ij,ij->i", qz1, z1) + np.einsum("ij,ij->i", qz, z2))
        return g, g1, g2

    def bound(self, *, amplitude, basis):
        # |sum_ij w_i w_j v_i^T Q v_j| <= a^T |V^T Q V| a: tight for one oscillating mode.
        pair = np.abs(basis.T @ self.matrix @ basis)
        return np.einsum("ij,ij->i", amplitude @ pair, amplitude)


@dataclass(frozen=True, eq=False)
class ConstantSourcePower(_Signal):
    """The constant-source op-amp's dissipation ``2 Vcc Iq + Vcc |i| - v i`` [W]:
    piecewise quadratic between the sign changes of ``i`` (each piece smooth, so its
    stationary points are found as for a quadratic form; at a sign change of ``i`` the
    kink is a candidate through the bracket that holds it, evaluated exactly).

    Parameters
    ----------
    v_row, i_row : ndarray, shape (nz,)
        Output voltage [V] and current [A] (positive out of the op-amp) rows.
    vcc : float
        Rail voltage [V].
    bias : float
        ``2 Vcc Iq`` [W].
    """

    v_row: np.ndarray
    i_row: np.ndarray
    vcc: float
    bias: float

    def values(self, z):
        v, i = z @ self.v_row, z @ self.i_row
        return self.bias + self.vcc * np.abs(i) - v * i

    def derivatives(self, z, z1, z2):
        v, v1, v2 = z @ self.v_row, z1 @ self.v_row, z2 @ self.v_row
        i, i1, i2 = z @ self.i_row, z1 @ self.i_row, z2 @ self.i_row
        s = np.sign(i)
        g = self.bias + self.vcc * np.abs(i) - v * i
        g1 = self.vcc * s * i1 - (v1 * i + v * i1)
        g2 = self.vcc * s * i2 - (v2 * i + 2.0 * v1 * i1 + v * i2)
        return g, g1, g2

    def bound(self, *, amplitude, basis):
        vi = 0.5 * (np.outer(self.v_row, self.i_row) + np.outer(self.i_row, self.v_row))
        return (abs(self.bias) + self.vcc * LinearSignal(self.i_row).bound(amplitude=amplitude, basis=basis)
                + QuadraticSignal(vi).bound(amplitude=amplitude, basis=basis))


# ------------------------------------------------------------------------ the exact path
class ModalPath:
    """``z(t) = exp(F t) z_k`` and its first two time derivatives at any offsets inside
    the intervals of a run, from the integrator's eigendecomposition (vectorised).

    Building it takes the run's modal coordinates (a solve over every sample); the peak
    and band searches of one run share one (their ``path`` argument)."""

    def __init__(self, *, integrator: IntervalIntegrator, trajectory: Trajectory):
        modal = integrator.modal
        self.lam = modal.lam
        # Loop coordinates of the eigenvectors: z = basis w.
        self.basis = modal.vec * integrator.scale[:, None]
        self.w = modal.coordinates(trajectory.z[:-1] / integrator.scale)  # (K, n)

    def amplitude(self, *, period: float) -> np.ndarray:
        """``|w_i| max(1, exp(Re(lam_i) T))`` of every interval, shape (K, n)."""
        return np.abs(self.w) * np.maximum(1.0, np.exp(np.minimum(self.lam.real * period, 700.0)))

    def states(self, k: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``z, z', z''`` at offset ``t`` [s] into interval ``k`` (arrays of the same
        shape S); each result shape (S..., nz)."""
        with np.errstate(under="ignore", over="ignore", invalid="ignore"):
            e = np.exp(t[..., None] * self.lam) * self.w[k]
            z = np.real(e @ self.basis.T)
            e = e * self.lam
            z1 = np.real(e @ self.basis.T)
            e = e * self.lam
            z2 = np.real(e @ self.basis.T)
        return z, z1, z2


def _stationary_points(*, signal: _Signal, path: ModalPath, k: np.ndarray, a: np.ndarray,
                       b: np.ndarray, d_a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Zeros of ``g'`` in the brackets ``[a, b]`` of intervals ``k`` (``d_a``: ``g'(a)``),
    by Newton's iteration safeguarded by bisection; returns ``(t, g(t))``."""
    t = 0.5 * (a + b)
    side = np.sign(d_a)
    width = b - a
    for _ in range(80):
        _, g1, g2 = signal.derivatives(*path.states(k, t))
        same = np.sign(g1) == side
        a = np.where(same, t, a)
        b = np.where(same, b, t)
        with np.errstate(divide="ignore", invalid="ignore"):
            t_new = t - g1 / g2
        inside = (t_new > a) & (t_new < b)
        step = np.abs(t_new - t)
        t = np.where(inside, t_new, 0.5 * (a + b))
        # The peak's value is stationary in t: an offset error d changes it by
        # |g''| d^2 / 2, far below rounding at 1e-10 of a bracket.
        if np.all((inside & (step <= 1e-10 * width)) | (b - a <= 1e-10 * width)):
            break
    g, _, _ = signal.derivatives(*path.states(k, t))
    return t, g


def _grid(*, integrator: IntervalIntegrator) -> tuple[int, float]:
    m = _subdivisions(integrator, points_per_period=CROSSING_POINTS_PER_PERIOD)
    return m, integrator.period / m


def _sample_candidates(*, signal: _Signal, trajectory: Trajectory, resets: bool) -> tuple[np.ndarray, np.ndarray]:
    """Signal values at the samples and, with resets, just before each reset, with
    their times: ``(values, times)``."""
    t = trajectory.time_s
    values, times = [signal.values(trajectory.z)], [t]
    if resets and t.size > 1:
        values.append(signal.values(trajectory.z_end[:-1]))
        times.append(t[1:])
    return np.concatenate(values), np.concatenate(times)


def signal_peak(*, integrator: IntervalIntegrator, trajectory: Trajectory, signal: _Signal,
                resets: bool, absolute: bool = True, path: ModalPath | None = None) -> Peak:
    """The continuous-time peak of a signal over the run's horizon.

    Parameters
    ----------
    integrator : IntervalIntegrator
        The loop's (its eigendecomposition gives the exact path between samples).
    trajectory : Trajectory
    signal : LinearSignal, QuadraticSignal or ConstantSourcePower
    resets : bool
        The state jumps at the sample instants (a held input): each interval then ends
        just before the reset, whose left limit is a candidate.
    absolute : bool
        The peak of ``|g|`` (True) or of ``g`` (False) [signal units].
    path : ModalPath, optional
        The run's exact path, when the caller has one (built here otherwise).

    Returns
    -------
    Peak
    """
    fold = np.abs if absolute else (lambda x: x)
    values, times = _sample_candidates(signal=signal, trajectory=trajectory, resets=resets)
    values = fold(values)
    at = int(np.argmax(values))
    best, best_t = float(values[at]), float(times[at])
    n_int = trajectory.z.shape[0] - 1
    if n_int < 1 or not np.isfinite(best):
        return Peak(value=best, time_s=best_t)
    if integrator.modal is None:
        return _grid_only_peak(integrator=integrator, trajectory=trajectory, signal=signal, fold=fold,
                               best=best, best_t=best_t)
    period = integrator.period
    path = path if path is not None else ModalPath(integrator=integrator, trajectory=trajectory)
    bound = signal.bound(amplitude=path.amplitude(period=period), basis=path.basis)
    # Only an interval whose bound beats the largest sample value can hold the peak.
    survivors = np.flatnonzero(bound > best)
    if not survivors.size:
        return Peak(value=best, time_s=best_t)
    m, h = _grid(integrator=integrator)
    offsets = h * np.arange(m + 1)
    brackets = []
    for lo in range(0, survivors.size, CHUNK_INTERVALS):
        k = survivors[lo:lo + CHUNK_INTERVALS]
        kk = np.repeat(k[:, None], m + 1, axis=1)
        tt = np.broadcast_to(offsets, kk.shape)
        g, g1, _ = signal.derivatives(*(s.reshape(-1, s.shape[-1]) for s in path.states(kk, tt)))
        g, g1 = g.reshape(kk.shape), g1.reshape(kk.shape)
        vals = fold(g)
        j = np.unravel_index(int(np.argmax(vals)), vals.shape)
        if vals[j] > best:
            best, best_t = float(vals[j]), float(trajectory.time_s[kk[j]] + tt[j])
        flips = (np.sign(g1[:, :-1]) * np.sign(g1[:, 1:])) < 0
        rows, cols = np.nonzero(flips)
        brackets.append((k[rows], cols, g1[rows, cols], np.maximum(vals[rows, cols], vals[rows, cols + 1])))
    ks, js, d_a, ends = (np.concatenate(parts) for parts in zip(*brackets))
    keep = ends >= REFINE_FRACTION * best
    if keep.any():
        ks, js, d_a = ks[keep], js[keep], d_a[keep]
        t, g = _stationary_points(signal=signal, path=path, k=ks, a=js * h, b=(js + 1) * h, d_a=d_a)
        vals = fold(g)
        i = int(np.argmax(vals))
        if vals[i] > best:
            best, best_t = float(vals[i]), float(trajectory.time_s[ks[i]] + t[i])
    return Peak(value=best, time_s=best_t)


def _grid_only_peak(*, integrator, trajectory, signal, fold, best, best_t) -> Peak:
    """Without an eigendecomposition: the largest value on the sub-steps."""
    grid = SubGrid(integrator=integrator, trajectory=trajectory)
    for lo, hi, states in grid.chunks():
        vals = fold(signal.values(states.reshape(-1, states.shape[-1]))).reshape(states.shape[:2])
        j = np.unravel_index(int(np.argmax(vals)), vals.shape)
        if vals[j] > best:
            best, best_t = float(vals[j]), float(trajectory.time_s[lo + j[0]] + j[1] * grid.h)
    return Peak(value=best, time_s=best_t, exact=False)


# ------------------------------------------------------------------------ bands
@dataclass(frozen=True)
class BandExit:
    """When a signal last stands at or above a threshold within the horizon.

    Parameters
    ----------
    time_s : float or None
        The exact last crossing down through the threshold [s]; 0 when the signal is
        below it from the start to the end (it never leaves the band); None when it is
        still at or above it at the end of the horizon (it has not settled).
    exact : bool
        False when found on the sub-steps alone (no eigendecomposition).
    """

    time_s: float | None
    exact: bool = True


def last_time_at_or_above(*, integrator: IntervalIntegrator, trajectory: Trajectory, signal: _Signal,
                          threshold: float, resets: bool, path: ModalPath | None = None) -> BandExit:
    """The exact last time ``g(t) >= threshold`` within the horizon (a settling time).

    Every local maximum that can reach the threshold is refined, so the last interval
    that reaches it is found exactly; inside it the last point at or above the threshold
    (a sub-step or a refined maximum) and the next one below bracket a single crossing,
    located on the exact path.

    Parameters
    ----------
    integrator : IntervalIntegrator
    trajectory : Trajectory
    signal : LinearSignal or QuadraticSignal
    threshold : float
        [signal units].
    resets : bool
        The state jumps at the sample instants (a held input).
    path : ModalPath, optional
        The run's exact path, when the caller has one (built here otherwise).

    Returns
    -------
    BandExit
    """
    t_s, z = trajectory.time_s, trajectory.z
    if signal.values(z[-1:])[0] >= threshold:
        return BandExit(time_s=None)
    n_int = z.shape[0] - 1
    if n_int < 1:
        return BandExit(time_s=0.0)
    if integrator.modal is None:
        return _grid_only_exit(integrator=integrator, trajectory=trajectory, signal=signal, threshold=threshold)
    period = integrator.period
    path = path if path is not None else ModalPath(integrator=integrator, trajectory=trajectory)
    bound = signal.bound(amplitude=path.amplitude(period=period), basis=path.basis)
    reach = np.flatnonzero(bound >= threshold)
    if not reach.size:
        return BandExit(time_s=0.0)
    m, h = _grid(integrator=integrator)
    offsets = h * np.arange(m + 1)
    # From the end backwards: the first chunk holding a point at or above the threshold
    # holds the last one. The loose bound passes few intervals after the settling time,
    # so the chunks start small and double (the work follows the answer, not the run).
    hi, size = reach.size, FIRST_CHUNK_INTERVALS
    while hi > 0:
        k = reach[max(0, hi - size):hi]
        hi, size = hi - k.size, min(2 * size, CHUNK_INTERVALS)
        kk = np.repeat(k[:, None], m + 1, axis=1)
        tt = np.broadcast_to(offsets, kk.shape).copy()
        g, g1, _ = signal.derivatives(*(s.reshape(-1, s.shape[-1]) for s in path.states(kk, tt)))
        g, g1 = g.reshape(kk.shape), g1.reshape(kk.shape)
        # Local maxima between sub-steps that may reach the threshold.
        flips = (g1[:, :-1] > 0) & (g1[:, 1:] < 0)
        flips &= np.maximum(g[:, :-1], g[:, 1:]) >= threshold - (1 - REFINE_FRACTION) * abs(threshold)
        rows, cols = np.nonzero(flips)
        t_max, g_max = _stationary_points(signal=signal, path=path, k=k[rows], a=cols * h, b=(cols + 1) * h,
                                          d_a=g1[rows, cols]) if rows.size else (np.zeros(0), np.zeros(0))
        # Every point of the chunk in time order: interval, offset, value.
        pk = np.concatenate([np.repeat(np.arange(k.size), m + 1), rows])
        pt = np.concatenate([tt.ravel(), t_max])
        pg = np.concatenate([g.ravel(), g_max])
        order = np.lexsort((pt, pk))
        pk, pt, pg = pk[order], pt[order], pg[order]
        above = np.flatnonzero(pg >= threshold)
        if not above.size:
            continue
        last = int(above[-1])
        interval = int(k[pk[last]])
        if last + 1 >= pk.size or pk[last + 1] != pk[last]:
            # At or above up to the interval's end: it falls below by the reset (or in the
            # next interval, which does not reach the threshold: at its start).
            return BandExit(time_s=float(t_s[interval + 1]))
        a, b = pt[last], pt[last + 1]
        return BandExit(time_s=float(t_s[interval] + _crossing(signal=signal, path=path, k=interval, a=a, b=b,
                                                                threshold=threshold)))
    return BandExit(time_s=0.0)


def _crossing(*, signal: _Signal, path: ModalPath, k: int, a: float, b: float, threshold: float) -> float:
    """The single crossing of ``g = threshold`` in ``[a, b]`` of interval ``k``
    (``g(a) >= threshold > g(b)``), by Newton's iteration safeguarded by bisection."""
    kk = np.array([k])
    t = 0.5 * (a + b)
    width = b - a
    for _ in range(100):
        g, g1, _ = signal.derivatives(*path.states(kk, np.array([t])))
        f, df = float(g[0]) - threshold, float(g1[0])
        if f == 0.0:
            return t
        if f > 0:
            a = t
        else:
            b = t
        t_new = t - f / df if df != 0 else np.inf
        if a < t_new < b and abs(t_new - t) <= 1e-12 * width:
            return t_new
        t = t_new if a < t_new < b else 0.5 * (a + b)
        if b - a <= 1e-13 * width:
            break
    return t


def _grid_only_exit(*, integrator, trajectory, signal, threshold) -> BandExit:
    """Without an eigendecomposition: the last sub-step at or above the threshold, and
    the linear interpolation to the next one."""
    grid = SubGrid(integrator=integrator, trajectory=trajectory)
    found = None
    for lo, hi, states in grid.chunks():
        vals = signal.values(states.reshape(-1, states.shape[-1])).reshape(states.shape[:2])
        rows, cols = np.nonzero(vals >= threshold)
        if rows.size:
            r, c = rows[-1], cols[-1]
            if c == vals.shape[1] - 1:
                found = float(trajectory.time_s[lo + r + 1])
            else:
                g0, g1 = vals[r, c], vals[r, c + 1]
                found = float(trajectory.time_s[lo + r] + grid.h * (c + (g0 - threshold) / (g0 - g1)))
    return BandExit(time_s=0.0 if found is None else found, exact=False)


def modal_path(*, integrator: IntervalIntegrator, trajectory: Trajectory) -> ModalPath | None:
    """The run's exact path for the searches here, None without an eigendecomposition."""
    return ModalPath(integrator=integrator, trajectory=trajectory) if integrator.modal is not None else None


def channel_peaks(*, loop_energy, trajectory: Trajectory, ledger, path: ModalPath | None = None) -> np.ndarray:
    """Every ledger channel's exact peak ``max |P(t)|`` over the horizon [W], shape (P,).

    The model's primitives are quadratic forms of the loop state (``loop_energy.powers``);
    an appended channel uses its :attr:`~pipeline.energy.ledger.ChannelInfo.peak_signal`,
    or, without one, its largest sample value.

    Parameters
    ----------
    loop_energy : LoopEnergy
        Of the simulated loop.
    trajectory : Trajectory
    ledger : Ledger
    path : ModalPath, optional
        The run's exact path (:func:`modal_path`), shared by every channel's search.
    """
    powers = loop_energy.powers
    sampled = np.max(np.abs(ledger.power_W), axis=0) if ledger.power_W.size else np.zeros(len(ledger.primitives))
    peaks = np.array(sampled, dtype=float)
    try:
        integrator = loop_energy.integrator
    except ValueError:  # no exact integrator: the samples are all there is
        return peaks
    if path is None and len(trajectory.time_s) > 1:
        path = modal_path(integrator=integrator, trajectory=trajectory)
    for c, channel in enumerate(ledger.primitives):
        signal = QuadraticSignal(powers[c]) if c < len(powers) else getattr(channel, "peak_signal", None)
        if signal is None or not np.isfinite(peaks[c]) or (c < len(powers) and not np.any(powers[c])):
            continue
        peaks[c] = signal_peak(integrator=integrator, trajectory=trajectory, signal=signal,
                               resets=loop_energy.loop.sampled, path=path).value
    return peaks


def interior_stationary_points(*, integrator: IntervalIntegrator, signal: _Signal, path: ModalPath,
                               intervals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every interior stationary point of a signal inside the given intervals, exactly.

    The zeros of ``g'`` bracketed on the sub-steps :func:`signal_peak` uses and located
    the same way (Newton's iteration safeguarded by bisection on the exact derivative),
    without screening: a caller that needs the largest value over *part* of the horizon
    (:mod:`pipeline.energy.supply`) takes the candidates inside that part.

    Parameters
    ----------
    integrator : IntervalIntegrator
        The loop's (needs its eigendecomposition: ``path``).
    signal : LinearSignal, QuadraticSignal or ConstantSourcePower
    path : ModalPath
    intervals : ndarray of int, shape (K,)
        Intervals to search.

    Returns
    -------
    interval : ndarray of int, shape (R,)
    offset_s : ndarray, shape (R,)
        Offset of each stationary point into its interval [s].
    value : ndarray, shape (R,)
        ``g`` there [signal units].
    """
    m, h = _grid(integrator=integrator)
    offsets = h * np.arange(m + 1)
    found = [(np.zeros(0, dtype=int), np.zeros(0), np.zeros(0))]
    intervals = np.asarray(intervals, dtype=int)
    for lo in range(0, intervals.size, CHUNK_INTERVALS):
        k = intervals[lo:lo + CHUNK_INTERVALS]
        kk = np.repeat(k[:, None], m + 1, axis=1)
        tt = np.broadcast_to(offsets, kk.shape)
        _, g1, _ = signal.derivatives(*(s.reshape(-1, s.shape[-1]) for s in path.states(kk, tt)))
        g1 = g1.reshape(kk.shape)
        rows, cols = np.nonzero((np.sign(g1[:, :-1]) * np.sign(g1[:, 1:])) < 0)
        if rows.size:
            t, g = _stationary_points(signal=signal, path=path, k=k[rows], a=cols * h, b=(cols + 1) * h,
                                      d_a=g1[rows, cols])
            found.append((k[rows], t, g))
    ks, ts, gs = (np.concatenate(parts) for parts in zip(*found))
    return ks, ts, gs
