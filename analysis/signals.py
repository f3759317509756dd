"""Numbers read off sampled signals for the figures: where a signal changes sign, its
dominant frequency, a long trace thinned for drawing (no drawing, no store)."""

from __future__ import annotations

import numpy as np


def sign_changes(time_s: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Times at which sampled values change sign (linear interpolation) [s]."""
    peak = float(np.max(np.abs(values), initial=0.0))
    if peak == 0.0:
        return np.array([])
    signs = np.sign(np.where(np.abs(values) <= 1e-12 * peak, 0.0, values))
    nz = np.nonzero(signs)[0]
    times = []
    for a, b in zip(nz[:-1], nz[1:]):
        if signs[a] != signs[b]:
            t0, t1, v0, v1 = time_s[a], time_s[b], values[a], values[b]
            times.append(t0 + (t1 - t0) * v0 / (v0 - v1))
    return np.array(times)


def dominant_frequency(*, time_s: np.ndarray, values: np.ndarray, min_hz: float | None = None) -> float | None:
    """Frequency of the largest FFT component of uniformly sampled values above ``min_hz``.

    Parameters
    ----------
    time_s : ndarray, shape (N,)
        Uniform sample times [s].
    values : ndarray, shape (N,)
        Signal [any unit].
    min_hz : float, optional
        Ignore components below this [Hz] (default: 10 / duration), so that a
        decaying mean (a dissipator's power) does not win over its oscillation.

    Returns
    -------
    float or None
        [Hz]; None for fewer than 8 samples or no component above ``min_hz``.
    """
    if time_s.size < 8:
        return None
    duration = float(time_s[-1] - time_s[0])
    dt = duration / (time_s.size - 1)
    floor = 10.0 / duration if min_hz is None else min_hz
    spectrum = np.abs(np.fft.rfft(values - values.mean()))
    freqs = np.fft.rfftfreq(values.size, d=dt)
    spectrum[freqs < floor] = 0.0
    if not spectrum.any():
        return None
    return float(freqs[int(np.argmax(spectrum))])


#: Most points a line of the sweep panels is drawn with (:func:`envelope`).
ENVELOPE_POINTS = 1600


def envelope(t: np.ndarray, values: np.ndarray, *, points: int = ENVELOPE_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """A long trace thinned for drawing without losing its extremes.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times [s].
    values : ndarray, shape (N,)
        The trace [any unit].
    points : int
        Most points kept: the first and last sample, and the smallest and largest of
        each of ``points // 2`` equal runs of samples (in time order), so a line through
        them covers every sample's value at the resolution of a figure.

    Returns
    -------
    (ndarray, ndarray)
        Times [s] and values, at most ``points`` + 2 of them; the input when it is short.
    """
    if t.size <= points:
        return t, values
    size = -(-t.size // (points // 2))
    whole = (t.size // size) * size
    runs = values[:whole].reshape(-1, size)
    starts = np.arange(0, whole, size)
    keep = [np.array([0, t.size - 1]), starts + runs.argmin(axis=1), starts + runs.argmax(axis=1)]
    if whole < t.size:
        tail = values[whole:]
        keep.append(np.array([whole + int(np.argmin(tail)), whole + int(np.argmax(tail))]))
    keep = np.unique(np.concatenate(keep))
    return t[keep], values[keep]


def sign_crossings(x: np.ndarray, y: np.ndarray) -> list[float]:
    """Where ``y(x)`` changes sign between neighbouring points, by linear interpolation
    (exact zeros included once) [units of x]."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    out: list[float] = []
    for i in range(len(x) - 1):
        if y[i] == 0.0:
            out.append(float(x[i]))
        elif y[i] * y[i + 1] < 0.0:
            out.append(float(x[i] - y[i] * (x[i + 1] - x[i]) / (y[i + 1] - y[i])))
    if len(y) and y[-1] == 0.0:
        out.append(float(x[-1]))
    return out
