"""Drawing functions: frames in, :class:`matplotlib.figure.Figure` out.

Every function builds a free-standing ``Figure`` (no pyplot, no global state, no
display; saving to PNG renders with Agg) from frames of :mod:`analysis.loaders` and
:mod:`analysis.frames`, and knows nothing about the store or the thesis' figure
numbers (that is :mod:`analysis.figures`). Values are plotted in SI units with a
decimal prefix chosen per axis (J, mJ, uJ, ...), and the unit is in every axis label.
Signs follow the README's "Conventions" (positive out of sources, into everything
else).
"""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING, Iterable, Mapping, Sequence

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.text import Text

from analysis.frames import (BALANCE_KINDS, ROUNDING_RTOL, order_primitives, pivot_ledger, primitive_kinds,
                             stored_energy, zero_rounding)

if TYPE_CHECKING:
    from analysis.crossover import Crossover

log = logging.getLogger(__name__)

#: Colours of named primitives, kept across figures so a primitive looks the same
#: everywhere; others take the next colour of :data:`FALLBACK_COLORS`.
PRIMITIVE_COLORS = {
    "force": "#d62728",
    "damper": "#1f77b4",
    "mass": "#9467bd",
    "spring": "#2ca02c",
    "beam_kinetic": "#9467bd",
    "beam_potential": "#2ca02c",
    "beam_damping": "#1f77b4",
    "opamp_source": "#d62728",
    "output_resistor": "#ff7f0e",
    "input_resistor": "#bcbd22",
    "feedback_resistor": "#17becf",
    "feedback_capacitor": "#8c564b",
    "piezo1_capacitance": "#e377c2",
    "piezo2_capacitance": "#f7b6d2",
    "piezo1_port": "#7f7f7f",
    "piezo2_port": "#c7c7c7",
    "transformer": "#aec7e8",
    "opamp": "#000000",
    "opamp_output": "#98df8a",
    "opamp_rails": "#8c564b",
    "opamp_constant_source": "#000000",
}
FALLBACK_COLORS = ("#393b79", "#637939", "#8c6d31", "#843c39", "#7b4173", "#3182bd", "#e6550d")

KIND_COLORS = {
    "storage": "#2ca02c",
    "dissipator": "#1f77b4",
    "source": "#d62728",
    "coupling": "#7f7f7f",
    "aggregate": "#9467bd",
}

STORED_COLOR = "#222222"

#: Matplotlib settings for every figure (drawn inside ``rc_context``, so importing
#: this module changes nothing globally).
STYLE = {
    "font.size": 10,
    "axes.titlesize": 11,
    "axes.labelsize": 10,
    "legend.fontsize": 9,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "figure.dpi": 110,
    "savefig.dpi": 110,
}

_PREFIXES = ((1.0, ""), (1e-3, "m"), (1e-6, "\u00b5"), (1e-9, "n"), (1e-12, "p"), (1e-15, "f"), (1e-18, "a"))


def color_for(name: str, index: int = 0) -> str:
    """Colour of a primitive (fixed for known names, cycling for others)."""
    return PRIMITIVE_COLORS.get(name, FALLBACK_COLORS[index % len(FALLBACK_COLORS)])


def choose_scale(values: Iterable[float] | np.ndarray, *, unit: str) -> tuple[float, str]:
    """Decimal prefix for plotting values of one axis.

    Parameters
    ----------
    values : array_like
        The values that will share the axis [unit].
    unit : str
        SI unit, e.g. ``J`` or ``W``.

    Returns
    -------
    factor : float
        Multiply the values by this before plotting.
    label : str
        The prefixed unit, e.g. ``mJ``.
    """
    arr = np.asarray(list(values) if not isinstance(values, np.ndarray) else values, dtype=float)
    finite = np.abs(arr[np.isfinite(arr)])
    peak = float(finite.max()) if finite.size else 0.0
    if peak == 0.0 or peak >= 1.0:
        return 1.0, unit
    for scale, prefix in _PREFIXES:
        if peak >= scale:
            return 1.0 / scale, prefix + unit
    # Below atto-units the values are rounding noise; leave them unscaled.
    return 1.0, unit


def format_quantity(value: float, *, unit: str, digits: int = 3) -> str:
    """``0.0015186 J`` -> ``1.52 mJ`` (for legends and annotations)."""
    if value is None or not math.isfinite(value):
        return "n/a"
    if value == 0.0:
        return f"0 {unit}"
    factor, label = choose_scale(np.array([value]), unit=unit)
    return f"{value * factor:.{digits}g} {label}"


def _rc():
    import matplotlib

    return matplotlib.rc_context(STYLE)


def _finish(fig: Figure, *, title: str, caption: str | None) -> None:
    """Title on top, caption (wrapped) in a strip kept free at the bottom."""
    import textwrap

    fig.suptitle(title, fontsize=13)
    width_in, height_in = fig.get_size_inches()
    bottom = 0.0
    if caption:
        # About 15 characters of 8-point text per inch of figure width.
        lines = textwrap.wrap(caption, width=max(40, int(15 * width_in)), break_on_hyphens=False)
        fig.text(0.008, 0.006, "\n".join(lines), ha="left", va="bottom", fontsize=8, color="#444444")
        bottom = (len(lines) * 10.5 + 6.0) / (72.0 * height_in)
    fig.get_layout_engine().set(rect=(0.0, bottom, 1.0, 1.0 - bottom))


def _sign_changes(time_s: np.ndarray, values: np.ndarray) -> np.ndarray:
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


def plot_power_energy(
    *,
    ledger: pd.DataFrame,
    primitives: Sequence[str],
    title: str,
    caption: str | None = None,
    show_stored: bool = True,
    show_simpson: bool = True,
    annotate_sign_change: Sequence[str] = (),
    time_limit: float | None = None,
    power_limit: tuple[float, str] | None = None,
) -> Figure:
    """Power (top) and energy (bottom) of chosen primitives of one run over time.

    Parameters
    ----------
    ledger : pandas.DataFrame
        Long ledger of one run (all primitives if ``show_stored``), shape (P * N, ...).
    primitives : sequence of str
        Primitives to draw, e.g. ``["damper", "force"]``.
    title : str
        Figure title.
    caption : str, optional
        Small print under the plot (which run, which settings).
    show_stored : bool
        Also draw the total stored energy ``W(t)`` [J] and ``W(0)`` in the energy panel.
    show_simpson : bool
        Mark the thesis' Simpson's-rule energy at a few samples beside the exact line.
    annotate_sign_change : sequence of str
        Primitives whose first sign change of power to mark with its time.
    time_limit : float, optional
        Draw only ``t <= time_limit`` [s].
    power_limit : (float, str), optional
        A horizontal rating line in the power panel, ``(value [W], label)``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    with _rc():
        power = pivot_ledger(ledger, value="power_W", primitives=primitives)
        energy = pivot_ledger(ledger, value="energy_J", primitives=primitives)
        simpson = pivot_ledger(ledger, value="energy_simpson_J", primitives=primitives)
        stored = stored_energy(ledger)
        w0 = float(stored.iloc[0]) if len(stored) else None
        stored = stored if show_stored and len(stored) else None
        if time_limit is not None:
            power, energy, simpson = (f.loc[f.index <= time_limit] for f in (power, energy, simpson))
            stored = stored.loc[stored.index <= time_limit] if stored is not None else None
        t = power.index.to_numpy()
        horizon = float(t[-1]) if t.size else 0.0

        p_vals = power.to_numpy().ravel()
        if power_limit is not None:
            p_vals = np.append(p_vals, power_limit[0])
        p_fac, p_unit = choose_scale(p_vals, unit="W")
        e_vals = energy.to_numpy().ravel()
        if stored is not None:
            e_vals = np.concatenate([e_vals, stored.to_numpy()])
        e_fac, e_unit = choose_scale(e_vals, unit="J")

        fig = Figure(figsize=(10, 7.5), layout="constrained")
        ax_p, ax_e = fig.subplots(2, 1, sharex=True)
        kinds = primitive_kinds(ledger)
        for i, name in enumerate(power.columns):
            color = color_for(name, i)
            kind = kinds.get(name, "")
            ax_p.plot(t, power[name].to_numpy() * p_fac, color=color, lw=1.6, label=f"{name} ({kind})")
        ax_p.axhline(0.0, color="black", lw=0.8)
        if power_limit is not None:
            ax_p.axhline(power_limit[0] * p_fac, color="#d62728", lw=1.0, ls="--", label=power_limit[1])
        notes = []
        for name in annotate_sign_change:
            if name not in power.columns:
                continue
            values = power[name].to_numpy()
            times = _sign_changes(t, values)
            if times.size:
                t0 = float(times[0])
                verb = "delivers" if values[np.nonzero(values)[0][0]] > 0 else "absorbs"
                ax_p.axvline(t0, color=color_for(name), lw=0.9, ls=":")
                ax_p.plot([t0], [0.0], marker="o", ms=5, color=color_for(name), zorder=5)
                notes.append(f"{name} {verb} power until t = {t0:.3g} s")
        if notes:
            # In the panel title rather than on the curves, where it can hide data.
            ax_p.set_title("; ".join(notes), loc="right", fontsize=10, color="#444444")
        ax_p.set_ylabel(f"power [{p_unit}]")
        ax_p.set_title("power (positive into passive primitives, out of sources)", loc="left")
        ax_p.legend(loc="upper right", ncols=2 if len(power.columns) > 4 else 1)

        for i, name in enumerate(energy.columns):
            color = color_for(name, i)
            end = float(energy[name].iloc[-1])
            share = f", {100 * end / w0:.1f} % of W(0)" if w0 else ""
            label = f"{name}: {format_quantity(end, unit='J')} at {horizon:.3g} s{share}"
            ax_e.plot(t, energy[name].to_numpy() * e_fac, color=color, lw=1.8, label=label)
            if show_simpson and len(t) > 2:
                step = max(1, len(t) // 25)
                ax_e.plot(t[::step], simpson[name].to_numpy()[::step] * e_fac, ls="none", marker="o",
                          ms=4.5, mfc="none", mec=color, mew=1.0)
        if show_simpson:
            ax_e.plot([], [], ls="none", marker="o", mfc="none", mec="#555555", label="Simpson's rule (thesis) at samples")
        if stored is not None:
            ax_e.plot(stored.index.to_numpy(), stored.to_numpy() * e_fac, color=STORED_COLOR, ls="--", lw=1.5,
                      label=f"stored energy W(t): {format_quantity(float(stored.iloc[-1]), unit='J')} at {horizon:.3g} s")
            if w0:
                ax_e.axhline(w0 * e_fac, color="#888888", ls=":", lw=1.0,
                             label=f"W(0) = {format_quantity(w0, unit='J')} (initial stored energy)")
        ax_e.axhline(0.0, color="black", lw=0.8)
        ax_e.set_ylabel(f"energy since t = 0 [{e_unit}]")
        ax_e.set_xlabel("time [s]")
        ax_e.set_title("energy (exact lines; a source's negative energy is energy it absorbed)", loc="left")
        ax_e.legend(loc="best")
        ax_e.set_xlim(t[0], t[-1])
        _finish(fig, title=title, caption=caption)
    return fig


def plot_energy_balance(
    *,
    ledger: pd.DataFrame,
    title: str,
    caption: str | None = None,
) -> Figure:
    """Stored energy and the energy that has left storage, of one run (thesis Fig. 4.10).

    The two curves mirror each other: ``W(t)`` (dashed) falls by what the
    dissipators took net of what the sources supplied, ``E_out(t) = sum E_dissipator
    - sum E_source`` (solid); their sum is ``W(0)`` at every sample.

    Parameters
    ----------
    ledger : pandas.DataFrame
        Long ledger of one run, all primitives.
    title, caption : str
        Figure title and small print.

    Returns
    -------
    matplotlib.figure.Figure
    """
    with _rc():
        energy = pivot_ledger(ledger, value="energy_J")
        kinds = primitive_kinds(ledger)
        diss = [p for p in energy.columns if kinds.get(p) == "dissipator"]
        srcs = [p for p in energy.columns if kinds.get(p) == "source"]
        out = energy[diss].sum(axis=1) - energy[srcs].sum(axis=1)
        stored = stored_energy(ledger)
        t = energy.index.to_numpy()
        w0 = float(stored.iloc[0])
        fac, unit = choose_scale(np.concatenate([stored.to_numpy(), out.to_numpy()]), unit="J")
        fig = Figure(figsize=(10, 5.5), layout="constrained")
        ax = fig.subplots()
        ax.plot(t, out.to_numpy() * fac, color="#d62728", lw=1.8,
                label="energy out of storage: dissipated - supplied by sources")
        ax.plot(stored.index.to_numpy(), stored.to_numpy() * fac, color=STORED_COLOR, ls="--", lw=1.8,
                label="stored energy W(t) (kinetic, potential, capacitive)")
        ax.axhline(w0 * fac, color="#888888", ls=":", lw=1.0, label=f"W(0) = {format_quantity(w0, unit='J')}")
        # With one dissipator and no source, its curve is the solid one; skip the copy.
        for i, name in enumerate(diss if len(diss) + len(srcs) > 1 else []):
            end = float(energy[name].iloc[-1])
            label = f"{name}: {format_quantity(end, unit='J')} at {t[-1]:.3g} s"
            if abs(end) >= 0.005 * w0:
                ax.plot(t, energy[name].to_numpy() * fac, color=color_for(name, i), lw=1.0, alpha=0.8, label=label)
            else:
                # Too small to see against W(0): named in the legend only.
                ax.plot([], [], ls="none", label=label + " (too small to draw)")
        ax.set_xlabel("time [s]")
        ax.set_ylabel(f"energy [{unit}]")
        ax.set_xlim(t[0], t[-1])
        ax.legend(loc="center right")
        _finish(fig, title=title, caption=caption)
    return fig


def plot_power_zoom(
    *,
    ledger: pd.DataFrame,
    primitive: str,
    title: str,
    caption: str | None = None,
    zoom_s: float = 0.25,
    dense: tuple[np.ndarray, np.ndarray] | None = None,
    dense_label: str = "exact, between the samples",
    detail_s: float | None = None,
) -> Figure:
    """Power of one primitive over the horizon and over its first ``zoom_s`` (Fig. 4.6).

    Parameters
    ----------
    ledger : pandas.DataFrame
        Long ledger of one run.
    primitive : str
        Primitive to draw.
    title, caption : str
        Figure title and small print.
    zoom_s : float
        Length of the zoomed window from ``t = 0`` [s].
    dense : (ndarray, ndarray), optional
        ``(times [s], power [W])`` of the same power on a finer grid over the zoom
        window (e.g. :func:`analysis.frames.resample_quadratic`): drawn as the zoom's
        line, with the run's samples as dots on it.
    dense_label : str
        Legend label of the dense line.
    detail_s : float, optional
        With ``dense``: a third panel over ``[0, detail_s]`` [s], short enough to show
        the samples against the exact power one period at a time.

    Returns
    -------
    matplotlib.figure.Figure
        The zoomed panel names the dominant frequency of the power [Hz] (FFT peak of
        the samples).
    """
    with _rc():
        power = pivot_ledger(ledger, value="power_W", primitives=[primitive])[primitive]
        t = power.index.to_numpy()
        p = power.to_numpy()
        fac, unit = choose_scale(p if dense is None else np.concatenate([p, dense[1]]), unit="W")
        freq = dominant_frequency(time_s=t, values=p)
        detail = dense is not None and detail_s is not None
        fig = Figure(figsize=(10, 10 if detail else 7), layout="constrained")
        axes = fig.subplots(3 if detail else 2, 1)
        ax_full, ax_zoom = axes[0], axes[1]
        kind = primitive_kinds(ledger).get(primitive, "")
        color = color_for(primitive)
        ax_full.plot(t, p * fac, color=color, lw=0.8, label=f"{primitive} ({kind}), power at the samples")
        window = t <= zoom_s
        if dense is None:
            ax_zoom.plot(t, p * fac, color=color, lw=1.4, label=f"{primitive} ({kind}), power at the samples")
        else:
            for ax in axes[1:]:
                ax.plot(dense[0], dense[1] * fac, color=color, lw=1.1, label=f"{primitive} ({kind}), {dense_label}")
                ax.plot(t[window], p[window] * fac, ls="none", marker="o", ms=2.6 if ax is ax_zoom else 4,
                        color="#222222", label=f"the run's samples (every {1e3 * (t[1] - t[0]):.3g} ms)")
        for ax in axes:
            ax.legend(loc="upper right")
            ax.set_ylabel(f"power of {primitive} [{unit}]")
            ax.set_xlabel("time [s]")
        if dense is not None:
            # Head room for the legends above the highest peak.
            low, high = float(np.min(dense[1])) * fac, float(np.max(dense[1])) * fac
            for ax in axes[1:]:
                ax.set_ylim(min(low, 0.0) - 0.04 * (high - low), high + 0.32 * (high - low))
        if detail:
            axes[2].set_xlim(t[0], t[0] + detail_s)
            axes[2].set_title(f"first {1e3 * detail_s:g} ms: the samples (dots) against the exact power", loc="left")
        ax_full.set_xlim(t[0], t[-1])
        ax_full.set_title(f"whole horizon ({len(t)} samples)", loc="left")
        ax_zoom.set_xlim(t[0], min(t[-1], zoom_s))
        label = f"first {zoom_s:g} s" + (f": the power oscillates at about {freq:.3g} Hz (FFT peak)" if freq else "")
        ax_zoom.set_title(label, loc="left")
        _finish(fig, title=title, caption=caption)
    return fig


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


def plot_sweep(
    *,
    frame: pd.DataFrame,
    parameter: str,
    primitives: Sequence[str],
    title: str,
    caption: str | None = None,
    parameter_label: str | None = None,
    parameter_symbol: str | None = None,
    crossover: "Crossover | None" = None,
    transient: pd.DataFrame | None = None,
    initial_energy: float | None = None,
    regions: tuple[str, str] | None = None,
) -> Figure:
    """Energies of primitives against a swept parameter, with a crossover marked.

    Parameters
    ----------
    frame : pandas.DataFrame
        From :func:`analysis.frames.sweep_frame`: ``parameter`` plus one column per
        primitive [J], one row per sweep point, shape (K, ...).
    parameter : str
        Column of the parameter.
    primitives : sequence of str
        Columns to draw.
    title, caption : str
        Figure title and small print.
    parameter_label : str, optional
        Axis label of the parameter, with its unit (default: the column name).
    parameter_symbol : str, optional
        Short name used in the crossover label (default: the column name).
    crossover : analysis.crossover.Crossover, optional
        Marked with a vertical line and a label.
    transient : pandas.DataFrame, optional
        The same sweep with whole-transient energies, drawn dashed beside it.
    initial_energy : float, optional
        ``W(0)`` [J], drawn as a horizontal line.
    regions : (str, str), optional
        Labels for the two sides of the crossover.

    Returns
    -------
    matplotlib.figure.Figure
    """
    with _rc():
        values = frame[list(primitives)].to_numpy().ravel()
        if initial_energy is not None:
            values = np.append(values, initial_energy)
        fac, unit = choose_scale(values, unit="J")
        fig = Figure(figsize=(10, 6.5), layout="constrained")
        ax = fig.subplots()
        x = frame[parameter].to_numpy(dtype=float)
        for i, name in enumerate(primitives):
            color = color_for(name, i)
            ax.plot(x, frame[name].to_numpy(dtype=float) * fac, color=color, lw=1.8, marker="o", ms=4,
                    label=f"{name}: energy over the horizon")
            if transient is not None and name in transient.columns:
                ax.plot(transient[parameter].to_numpy(dtype=float), transient[name].to_numpy(dtype=float) * fac,
                        color=color, lw=1.0, ls="--", label=f"{name}: whole transient (t \u2192 \u221e)")
        ax.axhline(0.0, color="black", lw=0.8)
        if initial_energy is not None:
            ax.axhline(initial_energy * fac, color="#888888", ls=":", lw=1.0)
            ax.annotate(f"W(0) = {format_quantity(initial_energy, unit='J')}", xy=(x.min(), initial_energy * fac),
                        xytext=(4, 4), textcoords="offset points", fontsize=9, color="#555555")
        if crossover is not None:
            xc = crossover.estimate
            ax.axvline(xc, color="#444444", ls="--", lw=1.0)
            ax.plot([xc], [0.0], marker="D", color="#444444", ms=7, zorder=5)
            ax.annotate(
                f"{crossover.primitive} energy changes sign\nat {parameter_symbol or parameter} \u2248 {xc:.3f}\n"
                f"({crossover.method.replace('_', ' ')}, {crossover.measure})",
                xy=(xc, 0.0), xytext=(25, -60), textcoords="offset points", fontsize=10,
                arrowprops={"arrowstyle": "->", "color": "#444444"},
                bbox={"boxstyle": "round,pad=0.3", "fc": "white", "ec": "#999999"},
            )
            if regions is not None:
                ymax = ax.get_ylim()[1]
                ax.text(xc - 0.02 * (x.max() - x.min()), 0.97 * ymax, regions[0], ha="right", va="top",
                        fontsize=9, color="#555555")
                ax.text(xc + 0.02 * (x.max() - x.min()), 0.97 * ymax, regions[1], ha="left", va="top",
                        fontsize=9, color="#555555")
        ax.set_xlabel(parameter_label or parameter)
        ax.set_ylabel(f"energy [{unit}]")
        ax.set_xlim(x.min(), x.max())
        ax.legend(loc="lower right")
        _finish(fig, title=title, caption=caption)
    return fig


def plot_energy_shares(
    *,
    shares: pd.DataFrame,
    budget: pd.DataFrame,
    title: str,
    caption: str | None = None,
    transient: pd.DataFrame | None = None,
    initial_energy: float | None = None,
) -> Figure:
    """Each primitive's share of the initial energy, and where that energy went.

    Parameters
    ----------
    shares : pandas.DataFrame
        :func:`analysis.frames.energy_shares` of one run (over the horizon).
    budget : pandas.DataFrame
        :func:`analysis.frames.energy_budget` of the same run.
    title, caption : str
        Figure title and small print.
    transient : pandas.DataFrame, optional
        :func:`analysis.frames.energy_shares` with ``measure="transient"``, marked
        beside each bar.
    initial_energy : float, optional
        The run's ``W(0)`` [J]; energies below ``ROUNDING_RTOL * W(0)`` are drawn and
        written as 0 (default: from the shares, ``energy / share``).

    Returns
    -------
    matplotlib.figure.Figure
        Left: signed bars per primitive [% of W(0)] coloured by kind (couplings and
        aggregates hatched: they are not part of the balance), with the figures in a
        column beside the axes; the axis is linear up to 100 % and logarithmic beyond
        (symlog) when a share exceeds :data:`SYMLOG_SHARE_PCT`; aggregate bars beyond
        the others' scale are clipped and marked with a triangle. Right: the balance as
        two stacked bars, what came in and what went out; a segment too narrow for its
        label is labelled above or below its bar, labels stacked so none overlaps another.
    """
    from matplotlib.patches import Patch
    from matplotlib.transforms import blended_transform_factory

    with _rc():
        order = order_primitives(shares)
        data = shares.assign(primitive=shares["primitive"].astype(str), kind=shares["kind"].astype(str))
        data = data.set_index("primitive").loc[order]
        w0 = initial_energy if initial_energy is not None else _initial_energy_of(data)
        energy = data["energy_J"].to_numpy(dtype=float)
        rounding = np.abs(energy) < ROUNDING_RTOL * w0
        n = len(order)
        fig = Figure(figsize=(13, max(4.8, 0.42 * n + 2.6)), layout="constrained")
        ax_bar, ax_bud = fig.subplots(1, 2, width_ratios=(1.45, 1))
        y = np.arange(n)[::-1]
        pct = np.where(rounding, 0.0, data["share"].to_numpy(dtype=float) * 100)
        colors = [KIND_COLORS.get(k, "#7f7f7f") for k in data["kind"]]
        bars = ax_bar.barh(y, pct, color=colors, edgecolor="#333333", linewidth=0.6)
        for bar, kind in zip(bars, data["kind"]):
            if kind not in BALANCE_KINDS:
                bar.set_hatch("//")
                bar.set_alpha(0.55)
        extent = np.abs(pct)
        handles = [Patch(facecolor=c, edgecolor="#333333", label=k, hatch="" if k in BALANCE_KINDS else "//")
                   for k, c in KIND_COLORS.items() if k in set(data["kind"])]
        if transient is not None:
            tr = transient.assign(primitive=transient["primitive"].astype(str)).set_index("primitive").reindex(order)
            tr_energy = tr["energy_J"].to_numpy(dtype=float)
            tr_pct = np.where(np.abs(tr_energy) < ROUNDING_RTOL * w0, 0.0, tr["share"].to_numpy(dtype=float) * 100)
            (marks,) = ax_bar.plot(tr_pct, y, ls="none", marker="|", ms=16, mew=2.2, color="black",
                                   label="whole transient (t \u2192 \u221e)")
            handles.append(marks)
            extent = np.fmax(extent, np.abs(tr_pct))
        # Aggregates (sums such as an op-amp's rail power) can be many times W(0);
        # they do not set the scale, and bars beyond it are clipped and marked.
        scaled = np.array([k != "aggregate" for k in data["kind"]])
        basis = extent[scaled] if scaled.any() else extent
        span = max(float(np.nanmax(basis)) if basis.size else 1.0, 1.0)
        symlog = span > SYMLOG_SHARE_PCT
        limit = span * (1.6 if symlog else 1.08)
        for bar, value in zip(bars, pct):
            if abs(value) > limit:
                bar.set_width(np.sign(value) * limit)
                ax_bar.text(np.sign(value) * limit, bar.get_y() + bar.get_height() / 2,
                            "\u25b6" if value > 0 else "\u25c0", ha="right" if value > 0 else "left",
                            va="center", fontsize=10, color="#333333")
        # The figures go in a column right of the axes, like a table, where they
        # cannot cover a bar.
        column = blended_transform_factory(ax_bar.transAxes, ax_bar.transData)
        for yi, value, e, zero in zip(y, pct, energy, rounding):
            text = "  0 %\n0 J (rounding)" if zero else f"{value:+6.1f} %\n{format_quantity(e, unit='J')}"
            ax_bar.text(1.02, yi, text, transform=column, va="center", ha="left", fontsize=8.5, family="monospace")
        ax_bar.axvline(0.0, color="black", lw=0.8)
        ax_bar.set_yticks(y, [f"{p}\n({k})" for p, k in zip(order, data["kind"])], fontsize=8.5)
        ax_bar.set_xlim(-limit, limit)
        ax_bar.set_ylim(-0.7, n - 0.3)
        if symlog:
            ax_bar.set_xscale("symlog", linthresh=100.0, linscale=1.0)
            ax_bar.xaxis.set_major_formatter(_percent_formatter())
            ax_bar.set_xlabel("energy over the horizon as a share of W(0) [%] (linear to \u00b1100 %, "
                              "logarithmic beyond)")
        else:
            ax_bar.set_xlabel("energy over the horizon as a share of W(0) [%]")
        ax_bar.set_title("per primitive (signs: README conventions)", loc="left")
        ax_bar.grid(axis="y", visible=False)

        _draw_balance(fig, ax_bud, budget)
        ax_bud.legend(handles=handles, loc="lower center", ncols=3, fontsize=8.5, frameon=False)
        _finish(fig, title=title, caption=caption)
        _place_balance_labels(fig, ax_bud)
        if symlog:
            _thin_tick_labels(fig, [ax_bar], formatter=_percent_formatter())
    return fig


#: Above this share of W(0) [%] the per-primitive axis of :func:`plot_energy_shares`
#: turns logarithmic beyond +-100 % (symlog).
SYMLOG_SHARE_PCT = 300.0


def _initial_energy_of(data: pd.DataFrame) -> float:
    """W(0) [J] from a shares frame (energy / share of any row with a share)."""
    share = data["share"].to_numpy(dtype=float)
    energy = data["energy_J"].to_numpy(dtype=float)
    ok = np.isfinite(share) & (np.abs(share) > 1e-6)
    return float(np.median(energy[ok] / share[ok])) if ok.any() else 1.0


def _percent_formatter():
    from matplotlib.ticker import FuncFormatter

    return FuncFormatter(lambda v, _: f"{v:,.0f}".replace(",", "\u2009"))


#: (side, kind) -> the verb a balance segment is labelled with.
_BALANCE_VERBS = {("in", "source"): "supplied", ("out", "source"): "absorbed", ("out", "dissipator"): "dissipated"}


def _draw_balance(fig: Figure, ax, budget: pd.DataFrame) -> None:
    """The two stacked bars of the balance; segment labels placed by :func:`_place_balance_labels`."""
    rows = {"in": 1.0, "out": 0.0}
    ax._balance_labels = []
    for side, yb in rows.items():
        left = 0.0
        part = budget[budget["side"] == side]
        for item, kind, share in zip(part["item"], part["kind"], part["share"]):
            width = 100 * float(share)
            alpha = 0.45 if item in ("initial stored", "still stored") else 0.9
            (bar,) = ax.barh(yb, width, left=left, color=KIND_COLORS.get(kind, "#7f7f7f"), alpha=alpha,
                             edgecolor="white", height=0.6)
            verb = _BALANCE_VERBS.get((side, kind))
            if width > 0.05:
                ax._balance_labels.append((bar, side, f"{item}\n{verb}\n{width:.1f} %" if verb
                                           else f"{item}\n{width:.1f} %"))
            left += width
    ax.set_yticks(list(rows.values()), ["came in", "went out"])
    ax.set_xlabel("share of W(0) [%]")
    ax.set_ylim(-1.9, 2.3)
    ax.set_title("balance: W(0) + supplied\n= still stored + dissipated + absorbed", loc="left", fontsize=10)
    ax.grid(axis="y", visible=False)


def _renderer(fig: Figure):
    """The Agg renderer of a laid-out figure (the layout engine has run)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    if not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)
    fig.canvas.draw()
    return fig.canvas.get_renderer()


def _place_balance_labels(fig: Figure, ax) -> None:
    """Label each balance segment inside it when the text fits, else beside the bar.

    Outside labels go above the "came in" bar and below the "went out" bar, each
    stacked one text height further out until it overlaps no label placed before it;
    they are left out of the layout so that placing them moves nothing else.
    """
    renderer = _renderer(fig)
    placed = []
    for bar, side, text in getattr(ax, "_balance_labels", []):
        box = bar.get_window_extent(renderer)
        cx, cy = bar.get_x() + bar.get_width() / 2, bar.get_y() + bar.get_height() / 2
        inside = ax.text(cx, cy, text, ha="center", va="center", fontsize=8.5)
        inside.set_in_layout(False)
        ext = inside.get_window_extent(renderer)
        if ext.width <= box.width - 4 and ext.height <= box.height - 2:
            placed.append(ext)
            continue
        inside.remove()
        up = side == "in"
        frac = (box.x0 + box.width / 2 - ax.bbox.x0) / ax.bbox.width
        ha = "left" if frac < 0.3 else "right" if frac > 0.7 else "center"
        anchor_y = bar.get_y() + (bar.get_height() if up else 0.0)
        step, offset = 0.0, 4.0
        while True:
            label = ax.annotate(text.replace("\n", " "), xy=(cx, anchor_y), xytext=(0, offset if up else -offset),
                                textcoords="offset points", ha=ha, va="bottom" if up else "top", fontsize=7.5,
                                arrowprops={"arrowstyle": "-", "color": "#777777", "lw": 0.6})
            label.set_in_layout(False)
            # The text alone: a leader line may pass by another label.
            ext = Text.get_window_extent(label, renderer)
            if not any(ext.overlaps(other) for other in placed) or step > 12:
                placed.append(ext)
                break
            label.remove()
            step += 1
            offset = 4.0 + step * (ext.height * 72.0 / fig.dpi + 2.0)


def plot_primitive_panels(
    *,
    ledger: pd.DataFrame,
    title: str,
    caption: str | None = None,
    primitives: Sequence[str] | None = None,
) -> Figure:
    """Small multiples: one row per primitive, power on the left and energy on the right.

    Parameters
    ----------
    ledger : pandas.DataFrame
        Long ledger of one run.
    title, caption : str
        Figure title and small print.
    primitives : sequence of str, optional
        Rows to draw (default: all, in the model's order).

    Returns
    -------
    matplotlib.figure.Figure
        Each panel has its own scale (so small flows stay visible); storage rows also
        show the stored energy ``W_i(t)`` dashed. Rounding is drawn as 0: energies below
        ``ROUNDING_RTOL * W(0)`` and powers below ``ROUNDING_RTOL * W(0) / horizon``
        (a power that would move less than that over the whole horizon), and the power
        of a primitive whose energy is rounding throughout; a row that is rounding
        throughout says so in its titles.
    """
    with _rc():
        order = list(primitives) if primitives is not None else order_primitives(ledger)
        power = pivot_ledger(ledger, value="power_W", primitives=order)
        energy = pivot_ledger(ledger, value="energy_J", primitives=order)
        stored = pivot_ledger(ledger, value="stored_J", primitives=order)
        total = stored_energy(ledger)
        kinds = primitive_kinds(ledger)
        t = power.index.to_numpy()
        w0 = float(total.iloc[0]) if len(total) else 0.0
        horizon = float(t[-1] - t[0]) if t.size > 1 else 1.0
        n = len(order)
        fig = Figure(figsize=(12, 1.55 * n + 1.4), layout="constrained")
        axes = np.atleast_2d(fig.subplots(n, 2, sharex=True))
        for i, name in enumerate(order):
            color = color_for(name, i)
            kind = kinds.get(name, "")
            ax_p, ax_e = axes[i]
            p = zero_rounding(power[name].to_numpy(), scale=w0 / horizon)
            e = zero_rounding(energy[name].to_numpy(), scale=w0)
            is_storage = kind == "storage" and np.isfinite(stored[name].to_numpy()).any()
            w = zero_rounding(stored[name].to_numpy(), scale=w0) if is_storage else None
            if not np.any(e) and (w is None or not np.any(w)):
                # A power that moves only rounding-level energy is rounding too.
                p = np.zeros_like(p)
            noise = not np.any(p) and not np.any(e) and (w is None or not np.any(w))
            note = f" (rounding, below {ROUNDING_RTOL:g} W(0): drawn as 0)" if noise else ""
            pf, pu = choose_scale(p, unit="W")
            ax_p.plot(t, p * pf, color=color, lw=1.0)
            ax_p.axhline(0.0, color="black", lw=0.6)
            ax_p.set_ylabel(f"P [{pu}]", fontsize=8.5)
            ax_p.set_title(f"{name} ({kind}): power{note}", loc="left", fontsize=9.5, pad=3)
            ef, eu = choose_scale(e if w is None else np.concatenate([e, w]), unit="J")
            ax_e.plot(t, e * ef, color=color, lw=1.2, label="energy since t = 0")
            if w is not None:
                ax_e.plot(t, w * ef, color=color, lw=1.0, ls="--", alpha=0.7, label="stored W(t)")
                ax_e.legend(loc="upper right", fontsize=7)
            ax_e.axhline(0.0, color="black", lw=0.6)
            ax_e.set_ylabel(f"E [{eu}]", fontsize=8.5)
            ax_e.set_title(f"{name}: energy, {format_quantity(float(e[-1]), unit='J')} at {t[-1]:.3g} s{note}",
                           loc="left", fontsize=9.5, pad=3)
            for ax in (ax_p, ax_e):
                ax.tick_params(labelsize=8)
        axes[-1, 0].set_xlabel("time [s]")
        axes[-1, 1].set_xlabel("time [s]")
        axes[-1, 0].set_xlim(t[0], t[-1])
        _finish(fig, title=title, caption=caption)
    return fig


def plot_channels(
    *,
    states: pd.DataFrame,
    channels: Sequence[str],
    title: str,
    caption: str | None = None,
    labels: Mapping[str, str] | None = None,
    unit: str = "m",
    quantity: str = "modal displacement",
    settling: tuple[float, float, bool] | None = None,
) -> Figure:
    """State channels of one run over time (e.g. modal displacements, Fig. 4.9/4.11).

    Parameters
    ----------
    states : pandas.DataFrame
        Long states table of one run.
    channels : sequence of str
        Channels to draw, in order.
    title, caption : str
        Figure title and small print.
    labels : mapping, optional
        Legend label per channel.
    unit : str
        SI unit of the channels (one axis).
    quantity : str
        Axis label text.
    settling : (float, float, bool), optional
        ``(time [s], reference level [unit], settled)``: a 5 % band around zero and
        the settling time, marked.

    Returns
    -------
    matplotlib.figure.Figure
    """
    with _rc():
        data = states.assign(channel=states["channel"].astype(str))
        data = data[data["channel"].isin(channels)]
        wide = data.pivot(index="time_s", columns="channel", values="value").reindex(columns=list(channels))
        t = wide.index.to_numpy()
        fac, label_unit = choose_scale(wide.to_numpy().ravel(), unit=unit)
        fig = Figure(figsize=(10, 5.5), layout="constrained")
        ax = fig.subplots()
        for i, ch in enumerate(channels):
            ax.plot(t, wide[ch].to_numpy() * fac, lw=1.0 if i else 1.4, color=FALLBACK_COLORS[i % len(FALLBACK_COLORS)]
                    if i else "#1f77b4", label=(labels or {}).get(ch, ch), zorder=3 - 0.1 * i)
        if settling is not None:
            time_s, level, settled = settling
            for sign in (1, -1):
                ax.axhline(sign * 0.05 * level * fac, color="#888888", ls=":", lw=1.0)
            ax.axvline(time_s, color="#444444", ls="--", lw=1.0)
            word = "=" if settled else ">"
            late = time_s > 0.6 * t[-1]
            ax.annotate(f"5 % settling time {word} {time_s:.4g} s", xy=(time_s, 0.05 * level * fac),
                        xytext=(-15 if late else 15, 40), textcoords="offset points", fontsize=10,
                        ha="right" if late else "left",
                        arrowprops={"arrowstyle": "->", "color": "#444444"},
                        bbox={"boxstyle": "round,pad=0.3", "fc": "white", "ec": "#999999"})
        ax.set_xlabel("time [s]")
        ax.set_ylabel(f"{quantity} [{label_unit}]")
        ax.set_xlim(t[0], t[-1])
        ax.legend(loc="upper right")
        _finish(fig, title=title, caption=caption)
    return fig


def plot_root_locus(
    *,
    ratios: np.ndarray,
    poles: np.ndarray,
    title: str,
    caption: str | None = None,
    limits: tuple[float, float, float, float] = (-50.0, 10.0, -5000.0, 5000.0),
    open_loop: np.ndarray | None = None,
    unstable_at: float | None = None,
    zoom_imag: float = 800.0,
) -> Figure:
    """Closed-loop poles for a range of loop gains (Fig. 4.7/4.8).

    Parameters
    ----------
    ratios : ndarray, shape (G,)
        Gains (transformer turns ratio N) [-].
    poles : ndarray of complex, shape (G, n)
        Poles for each gain [1/s].
    title, caption : str
        Figure title and small print.
    limits : (float, float, float, float)
        Axis limits (real min, real max, imaginary min, imaginary max) [1/s]
        (BEAM2.M's ``[-50 10 -5000 5000]``).
    open_loop : ndarray of complex, optional
        Open-loop poles, marked with crosses [1/s].
    unstable_at : float, optional
        Gain at which the loop turns unstable, named in the colour bar's label.
    zoom_imag : float
        Upper imaginary limit of the zoomed panel (upper half plane) [rad/s].

    Returns
    -------
    matplotlib.figure.Figure
        Left: the axes of BEAM2.M; right: the upper half plane up to ``zoom_imag``.
    """
    with _rc():
        fig = Figure(figsize=(13, 6.5), layout="constrained")
        ax_all, ax_zoom = fig.subplots(1, 2, width_ratios=(1, 1.25))
        g = np.repeat(np.abs(ratios)[:, None], poles.shape[1], axis=1)
        # BEAM2.M's view, then the two lowest modes, which are the ones that move.
        views = ((ax_all, limits, "BEAM2.M's axes"),
                 (ax_zoom, (limits[0], limits[1], -0.03 * zoom_imag, zoom_imag),
                  f"zoom on the upper half plane, up to {zoom_imag:g} rad/s"))
        for ax, (re0, re1, im0, im1), label in views:
            inside = (poles.real >= re0) & (poles.real <= re1) & (poles.imag >= im0) & (poles.imag <= im1)
            sc = ax.scatter(poles.real[inside], poles.imag[inside], c=g[inside], s=7, cmap="viridis",
                            vmin=float(np.abs(ratios).min()), vmax=float(np.abs(ratios).max()))
            if open_loop is not None:
                ax.plot(open_loop.real, open_loop.imag, ls="none", marker="x", ms=9, mew=2, color="#d62728",
                        label="open-loop poles (BEAM2O.M)")
            ax.axvline(0.0, color="black", lw=0.8)
            ax.axhline(0.0, color="black", lw=0.8)
            ax.set_xlim(re0, re1)
            ax.set_ylim(im0, im1)
            ax.set_xlabel("real part [1/s]")
            ax.set_ylabel("imaginary part [rad/s]")
            ax.set_title(label, loc="left")
        if open_loop is not None:
            ax_all.legend(loc="lower left")
        bar = fig.colorbar(sc, ax=ax_zoom)
        label = "|N|, transformer turns ratio [-]"
        if unstable_at is not None and math.isfinite(unstable_at):
            label += f"\n(unstable beyond N = {unstable_at:.4g})"
        bar.set_label(label)
        _finish(fig, title=title, caption=caption)
    return fig


def plot_mode_shapes(
    *,
    x: np.ndarray,
    shapes: np.ndarray,
    title: str,
    caption: str | None = None,
    patches: Sequence[tuple[float, float, str]] = (),
) -> Figure:
    """Cantilever mode shapes along the beam (Appendix B, Fig. B.1).

    Parameters
    ----------
    x : ndarray, shape (K,)
        Positions from the clamp [m].
    shapes : ndarray, shape (K, n_modes)
        Mode shapes [-].
    title, caption : str
        Figure title and small print.
    patches : sequence of (float, float, str)
        Piezo patches to shade: start [m], end [m], label.

    Returns
    -------
    matplotlib.figure.Figure
    """
    with _rc():
        fig = Figure(figsize=(10, 5.5), layout="constrained")
        ax = fig.subplots()
        for start, end, label in patches:
            ax.axvspan(start, end, color="#dddddd", alpha=0.6, lw=0)
            ax.text((start + end) / 2, 0.98, label, transform=ax.get_xaxis_transform(), ha="center", va="top",
                    fontsize=8.5, color="#555555")
        for k in range(shapes.shape[1]):
            ax.plot(x, shapes[:, k], lw=1.6, label=f"mode {k + 1}")
        ax.axhline(0.0, color="black", lw=0.8)
        ax.set_xlabel("position from the clamped end x [m]")
        ax.set_ylabel("mode shape \u03c8\u2099(x) [-]")
        ax.set_xlim(x[0], x[-1])
        ax.legend(loc="lower left")
        _finish(fig, title=title, caption=caption)
    return fig


# --------------------------------------------------------------------- sweeps
#: Most sweep points :func:`plot_sweep_panels` names one by one in its legend.
LEGEND_POINTS = 16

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


#: Colours and markers of the SMD designs, kept across the sweep figures.
DESIGN_STYLES = {
    "dlqr": {"color": "#1f77b4", "marker": "o", "ms": 9, "mfc": "none", "mew": 1.6, "lw": 2.6},
    "place": {"color": "#ff7f0e", "marker": "s", "ms": 5, "lw": 1.4},
    "lqr": {"color": "#2ca02c", "marker": "^", "ms": 5, "lw": 1.2},
    "energy_lqr": {"color": "#9467bd", "marker": "D", "ms": 5, "lw": 1.4},
}


def _symlog_x_ticks(ax, values: np.ndarray) -> None:
    """Candidate ticks for a symlog axis: 0 and 1-2-5 steps within the range, none in
    the linear part closer to 0 than the smallest swept value (thinned to labels that
    do not overlap by :func:`_thin_tick_labels` once the figure is laid out)."""
    lo, hi = ax.get_xlim()
    steps = [m * 10**e for e in range(0, 6) for m in (1, 2, 5)]
    ticks = sorted({0.0, *[v for v in steps if v <= hi], *[-v for v in steps if -v >= lo]})
    small = float(np.min(np.abs(values[values != 0]))) if np.any(values != 0) else 1.0
    ticks = [v for v in ticks if v == 0 or abs(v) >= small]
    ax.set_xticks(ticks, [f"{v:g}" for v in ticks])


def _thin_tick_labels(fig: Figure, axes: Iterable, *, pad_px: float = 12.0, formatter=None) -> None:
    """Drop x ticks whose labels would overlap a kept neighbour.

    Ticks are kept in this order while they overlap no kept label: 0, the decades
    (largest ``|value|`` first), then the crowded 2s and 5s.

    Parameters
    ----------
    fig : Figure
        Laid out here (:func:`_renderer`).
    axes : iterable of Axes
    pad_px : float
        Least gap between two labels [pixels].
    formatter : callable, optional
        ``formatter(value, pos) -> str`` for the kept labels (default ``%g``).
    """
    renderer = _renderer(fig)
    for ax in axes:
        labels = [t for t in ax.get_xticklabels() if t.get_text()]
        if not labels:
            continue
        boxes = {float(t.get_position()[0]): t.get_window_extent(renderer) for t in labels}
        def rank(v: float) -> tuple:
            mantissa = abs(v) / 10 ** math.floor(math.log10(abs(v))) if v else 1.0
            return (v != 0, round(mantissa) != 1, -abs(v))
        kept: list[float] = []
        for value in sorted(boxes, key=rank):
            box = boxes[value]
            if all(box.x1 + pad_px < boxes[k].x0 or boxes[k].x1 + pad_px < box.x0 for k in kept):
                kept.append(value)
        kept.sort()
        ax.set_xticks(kept, [formatter(v, None) if formatter else f"{v:g}" for v in kept])


def plot_turns_ratio_sweep(
    *,
    frame: pd.DataFrame,
    title: str,
    caption: str | None = None,
    stability_limits: tuple[float | None, float | None] = (None, None),
    power_rating: float | None = None,
    voltage_limit: float | None = None,
    horizon_s: float | None = None,
) -> Figure:
    """A BPE loop across the transformer turns ratio N: six panels over one symlog N axis.

    Parameters
    ----------
    frame : pandas.DataFrame
        One row per sweep point, sorted by ``n_ratio`` [-], with ``settling_5pct_s``,
        ``settling_1pct_s`` [s] (NaN: not settled within the horizon),
        ``slowest_damping`` [-] and ``slowest_decay_per_s`` [1/s] (the closed-loop pole
        nearest the imaginary axis), ``opamp_source_J``, ``opamp_J`` and optionally
        ``opamp_constant_source_J`` [J] (over the horizon), ``opamp_peak_power_W``,
        optionally ``opamp_cs_peak_power_W`` [W], ``actuator_peak_voltage_V`` [V] and
        ``stable`` (bool).
    title, caption : str
        Figure title and small print.
    stability_limits : (float or None, float or None)
        Turns ratios beyond which the loop is unstable, negative and positive side [-]:
        a vertical line in every panel, the unstable side shaded.
    power_rating : float, optional
        The op-amp's power rating [W], a horizontal line.
    voltage_limit : float, optional
        The actuator pair's voltage limit [V], a horizontal line.
    horizon_s : float, optional
        Simulated horizon [s]; points that did not settle are drawn at it (open triangles).

    Returns
    -------
    matplotlib.figure.Figure
        Every line has one point per sweep point; the lines at the stability limits have
        the gid ``stability_limit``, the rating and voltage limit lines ``rating`` and
        ``voltage_limit``.
    """
    with _rc():
        n = frame["n_ratio"].to_numpy(dtype=float)
        fig = Figure(figsize=(13, 10.5), layout="constrained")
        axes = fig.subplots(3, 2, sharex=True)
        (ax_set, ax_zeta), (ax_rate, ax_energy), (ax_power, ax_volt) = axes
        stable = frame["stable"].to_numpy(dtype=bool) if "stable" in frame.columns else np.ones(n.size, bool)

        def series(ax, column, label, color, marker="o", ls="-"):
            values = frame[column].to_numpy(dtype=float)
            (line,) = ax.plot(n, values, color=color, marker=marker, ms=5, lw=1.4, ls=ls, label=label)
            if not stable.all():
                ax.plot(n[~stable], values[~stable], ls="none", marker="x", ms=9, mew=2, color="#d62728")
            return line

        settling = (("settling_5pct_s", "5 % settling (first mode)", "#1f77b4", "o", "-"),
                    ("settling_1pct_s", "1 % settling (stored energy)", "#ff7f0e", "s", "--"))
        for column, label, color, marker, ls in settling:
            series(ax_set, column, label, color, marker, ls)
            late = frame[column].isna().to_numpy()
            if horizon_s is not None and late.any():
                ax_set.plot(n[late], np.full(late.sum(), horizon_s), ls="none", marker="^", ms=8, mfc="none",
                            mec=color, mew=1.5, label=f"{label.split(' (')[0]}: not settled within {horizon_s:g} s")
        if horizon_s is not None:
            ax_set.axhline(horizon_s, color="#888888", ls=":", lw=1.0)
        ax_set.set_ylabel("settling time [s]")
        ax_set.set_title("settling time", loc="left")
        top = np.nanmax(frame[["settling_5pct_s", "settling_1pct_s"]].to_numpy(dtype=float), initial=0.0)
        ax_set.set_ylim(0.0, 1.45 * max(top, horizon_s or 0.0))
        ax_set.legend(loc="upper center", fontsize=8, ncols=2)

        series(ax_zeta, "slowest_damping", "damping ratio of the slowest closed-loop pole", "#2ca02c")
        ax_zeta.set_yscale("log")
        ax_zeta.set_ylabel("damping ratio [-]")
        ax_zeta.set_title("damping: the slowest closed-loop pole's damping ratio", loc="left")

        series(ax_rate, "slowest_decay_per_s", "decay rate -Re(\u03bb) of the slowest pole", "#17becf")
        ax_rate.set_yscale("log")
        ax_rate.set_ylabel("decay rate [1/s]")
        ax_rate.set_title("damping: the slowest pole's decay rate -Re(\u03bb)", loc="left")

        series(ax_energy, "opamp_source_J", "op-amp internal source: net supplied", "#d62728")
        series(ax_energy, "opamp_J", "op-amp (R_i + R_o - source): net absorbed", "#000000", "s", "--")
        if "opamp_constant_source_J" in frame.columns:
            series(ax_energy, "opamp_constant_source_J", "constant-source model: supplied", "#8c564b", "D", ":")
        ax_energy.set_yscale("symlog", linthresh=1e-3)
        ax_energy.axhline(0.0, color="black", lw=0.8)
        ax_energy.set_ylabel("energy over the horizon [J]\n(linear within \u00b11 mJ)")
        ax_energy.set_title("op-amp energy", loc="left")
        ax_energy.legend(loc="upper right", fontsize=8)

        series(ax_power, "opamp_peak_power_W", "variable-source model (the run's)", "#000000")
        if "opamp_cs_peak_power_W" in frame.columns:
            series(ax_power, "opamp_cs_peak_power_W", "constant-source model", "#8c564b", "D", ":")
        if power_rating is not None:
            ax_power.axhline(power_rating, color="#d62728", ls="--", lw=1.2, gid="rating",
                             label=f"op-amp rating {power_rating:g} W")
        ax_power.set_yscale("log")
        ax_power.set_ylabel("peak op-amp dissipation [W]")
        ax_power.set_title("op-amp peak power against its rating", loc="left")
        ax_power.legend(loc="upper right", fontsize=8)

        series(ax_volt, "actuator_peak_voltage_V", "actuator pair peak voltage", "#e377c2")
        if voltage_limit is not None:
            ax_volt.axhline(voltage_limit, color="#d62728", ls="--", lw=1.2, gid="voltage_limit",
                            label=f"piezo limit {voltage_limit:.3g} V")
        ax_volt.set_yscale("log")
        ax_volt.set_ylabel("peak voltage [V]")
        ax_volt.set_title("actuator voltage against the piezo limit", loc="left")
        ax_volt.legend(loc="upper right", fontsize=8)

        finite_limits = [v for v in stability_limits if v is not None and np.isfinite(v)]
        lo = min([n.min(), *finite_limits]) * 1.18 if n.min() < 0 else n.min() - 1
        hi = max([n.max(), *finite_limits]) * 1.18 if n.max() > 0 else n.max() + 1
        small = float(np.min(np.abs(n[n != 0]))) if np.any(n != 0) else 1.0
        for ax in axes.ravel():
            ax.set_xscale("symlog", linthresh=2.0 * small, linscale=0.8)
            ax.set_xlim(lo, hi)
            for limit in finite_limits:
                ax.axvline(limit, color="#d62728", lw=1.2, ls="-.", gid="stability_limit",
                           label=f"stability limit N = {limit:.4g}")
                if limit < 0:
                    ax.axvspan(lo, limit, color="#d62728", alpha=0.08, lw=0)
                else:
                    ax.axvspan(limit, hi, color="#d62728", alpha=0.08, lw=0)
            _symlog_x_ticks(ax, n)
        from matplotlib.patches import Patch

        if finite_limits:
            handles = [Line2D([], [], color="#d62728", lw=1.2, ls="-.",
                              label="stability limits: N = " + ", ".join(f"{v:.5g}" for v in finite_limits)),
                       Patch(color="#d62728", alpha=0.15, lw=0, label="unstable beyond them"),
                       Line2D([], [], ls="none", marker="x", ms=8, mew=2, color="#d62728", label="an unstable run")]
            # In the damping panel's empty lower half, off the curves and the caption.
            ax_zeta.legend(handles=handles, loc="lower center", fontsize=8.5, framealpha=0.9)
        for ax in axes[-1]:
            ax.set_xlabel("transformer turns ratio N [-] (symlog axis)")
        _finish(fig, title=title, caption=caption)
        _thin_tick_labels(fig, axes[-1])
    return fig


def plot_design_sweep(
    *,
    frame: pd.DataFrame,
    title: str,
    caption: str | None = None,
    parameter: str = "zeta",
    parameter_label: str = "damping ratio \u03b6 [-]",
) -> Figure:
    """Feedback designs against a parameter, one column per initial condition.

    Parameters
    ----------
    frame : pandas.DataFrame
        One row per run: ``design``, ``parameter``, ``ic_label`` (the column title,
        e.g. the actual x0 and W(0)), ``damper_share``, ``source_share`` [-] (signed:
        a source's negative share is energy it absorbed), ``peak_force_N`` [N] and
        ``peak_source_power_W`` [W].
    title, caption : str
        Figure title and small print.
    parameter : str
        Column along the x axis.
    parameter_label : str
        Its axis label with the unit.

    Returns
    -------
    matplotlib.figure.Figure
        Four rows (damper share, source share, peak force, peak source power), one
        line per design with one marker per run.
    """
    with _rc():
        columns = list(dict.fromkeys(frame["ic_label"]))
        designs = list(dict.fromkeys(frame["design"]))
        rows = (("damper_share", "damper: share of W(0) [%]", 100.0),
                ("source_share", "source: share of W(0) [%]\n(negative: absorbed)", 100.0),
                ("peak_force_N", "peak |force| [N]", 1.0),
                ("peak_source_power_W", "peak source power [W]", 1.0))
        fig = Figure(figsize=(6.2 * len(columns) + 1.5, 10.5), layout="constrained")
        axes = np.atleast_2d(fig.subplots(len(rows), len(columns), sharex=True, squeeze=False))
        for j, column in enumerate(columns):
            part = frame[frame["ic_label"] == column]
            for i, (key, label, factor) in enumerate(rows):
                ax = axes[i, j]
                for k, design in enumerate(designs):
                    line = part[part["design"] == design].sort_values(parameter)
                    style = DESIGN_STYLES.get(design, {"color": FALLBACK_COLORS[k % len(FALLBACK_COLORS)],
                                                       "marker": "o", "ms": 5, "lw": 1.4})
                    ax.plot(line[parameter].to_numpy(dtype=float), line[key].to_numpy(dtype=float) * factor,
                            label=design, **style)
                if key.endswith("share"):
                    ax.axhline(0.0, color="black", lw=0.8)
                ax.set_ylabel(label)
                if i == 0:
                    ax.set_title(column, loc="left")
            axes[-1, j].set_xlabel(parameter_label)
        axes[0, 0].legend(loc="upper left", title="design", fontsize=9)
        _finish(fig, title=title, caption=caption)
    return fig


def plot_initial_condition_shares(
    *,
    points: pd.DataFrame,
    bounds,
    title: str,
    caption: str | None = None,
    plane: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    state_labels: Sequence[str] | None = None,
) -> Figure:
    """A source's share of the initial energy over a sweep of initial conditions.

    Parameters
    ----------
    points : pandas.DataFrame
        One row per run: ``label`` (its actual x0), ``share`` [-] (whole transient) and
        ``x0`` (the state, for ``plane``).
    bounds : analysis.frames.ShareBounds
        The smallest and largest share over every initial state, and the states of
        1 J that reach them.
    title, caption : str
        Figure title and small print.
    plane : (ndarray, ndarray, ndarray), optional
        For a two-state loop: grid axes ``(x [unit 1], y [unit 2])`` and the share
        over the grid, shape (len(y), len(x)) [-]; drawn as a map on the left with the
        sweep's x0s and the two extreme directions.
    state_labels : sequence of str, optional
        Axis labels of the plane, or tick labels of the extreme states' bars.

    Returns
    -------
    matplotlib.figure.Figure
        Right: one marker per run (gid ``point``), the bounds as horizontal lines (gid
        ``bound``); symlog beyond +-100 % when a bound exceeds :data:`SYMLOG_SHARE_PCT`.
        Left: the plane, or the two extreme states as bars (each component times the
        square root of its state's own stored-energy coefficient [sqrt(J)]).
    """
    with _rc():
        fig = Figure(figsize=(14, 6.8), layout="constrained")
        ax_left, ax_pts = fig.subplots(1, 2, width_ratios=(1, 1.15))
        pct = points["share"].to_numpy(dtype=float) * 100
        lo, hi = 100 * bounds.min_share, 100 * bounds.max_share
        x = np.arange(len(points))
        ax_pts.axhspan(lo, hi, color="#d62728", alpha=0.08, lw=0)
        ax_pts.axhline(hi, color="#d62728", ls="--", lw=1.2, gid="bound",
                       label=f"largest over every x0: {hi:.4g} %")
        ax_pts.axhline(lo, color="#1f77b4", ls="--", lw=1.2, gid="bound",
                       label=f"smallest over every x0: {lo:.4g} %")
        ax_pts.plot(x, pct, ls="none", marker="o", ms=8, color="#222222", gid="point",
                    label="the sweep's runs (whole transient)")
        for xi, value in zip(x, pct):
            ax_pts.annotate(f"{value:.3g} %", xy=(xi, value), xytext=(7, 0), textcoords="offset points",
                            va="center", fontsize=8)
        ax_pts.axhline(0.0, color="black", lw=0.8)
        low = min(lo, float(np.nanmin(pct))) if pct.size else lo
        high = max(hi, float(np.nanmax(pct))) if pct.size else hi
        if max(abs(low), abs(high)) > SYMLOG_SHARE_PCT:
            ax_pts.set_yscale("symlog", linthresh=100.0)
            ax_pts.yaxis.set_major_formatter(_percent_formatter())
            ax_pts.set_ylabel(f"{bounds.primitive}: share of W(0) [%]\n(linear to \u00b1100 %, logarithmic beyond)")
            ax_pts.set_ylim(3 * min(low, 0.0) - 30, 3 * max(high, 0.0) + 30)
        else:
            ax_pts.set_ylabel(f"{bounds.primitive}: share of W(0) [%]")
            pad = 0.25 * (high - low) + 0.5
            ax_pts.set_ylim(low - pad, high + pad)
        ax_pts.set_xticks(x, list(points["label"]), rotation=30, ha="right", fontsize=8)
        ax_pts.set_xlim(-0.6, len(points) - 0.1)
        ax_pts.set_title("each run's share, and the bounds over every initial state", loc="left")
        ax_pts.legend(loc="best", fontsize=8, framealpha=0.9)
        ax_pts.grid(axis="x", visible=False)

        if plane is not None:
            gx, gy, share = plane
            levels = np.linspace(100 * np.nanmin(share), 100 * np.nanmax(share), 13)
            filled = ax_left.contourf(gx, gy, 100 * share, levels=levels, cmap="RdBu_r", alpha=0.85)
            bar = fig.colorbar(filled, ax=ax_left, format="%.3g",
                               label=f"{bounds.primitive}: share of W(0) [%] (from the allocation)")
            bar.set_ticks(levels[::2])
            xy = np.stack(points["x0"].to_numpy())
            ax_left.plot(xy[:, 0], xy[:, 1], ls="none", marker="o", ms=7, mfc="white", mec="#222222",
                         label="the sweep's x0s")
            reach = 1.5 * max(np.abs(gx).max(), np.abs(gy).max())
            for state, share_value, style, name in ((bounds.max_state, hi, "-", "largest"),
                                                    (bounds.min_state, lo, "--", "smallest")):
                direction = state / np.linalg.norm(state)
                ax_left.plot([-reach * direction[0], reach * direction[0]],
                             [-reach * direction[1], reach * direction[1]], color="#222222", ls=style, lw=1.4,
                             label=f"x0 along this line: the {name} share, {share_value:.4g} %")
            ax_left.set_xlim(gx.min(), gx.max())
            ax_left.set_ylim(gy.min(), gy.max())
            labels = list(state_labels or ("state 1", "state 2"))
            ax_left.set_xlabel(labels[0])
            ax_left.set_ylabel(labels[1])
            ax_left.set_title("share over the plane of initial states", loc="left")
            ax_left.legend(loc="lower left", fontsize=8, framealpha=0.9)
        else:
            names = list(state_labels or bounds.state_names)
            k = np.arange(len(names))
            weight = np.sqrt(np.clip(bounds.energy_diagonal, 0.0, None))
            for offset, state, share_value, color, name in ((-0.2, bounds.max_state, hi, "#d62728", "largest"),
                                                            (0.2, bounds.min_state, lo, "#1f77b4", "smallest")):
                ax_left.bar(k + offset, state * weight, width=0.4, color=color,
                            label=f"x0 of the {name} share ({share_value:.4g} %)")
            ax_left.axhline(0.0, color="black", lw=0.8)
            ax_left.set_xticks(k, names, rotation=40, ha="right", fontsize=8)
            ax_left.set_ylabel("component \u00d7 \u221a(its own stored-energy coefficient) [\u221aJ]")
            ax_left.set_title("the extreme initial states (1 J of stored energy)", loc="left")
            ax_left.legend(loc="best", fontsize=8)
            ax_left.grid(axis="x", visible=False)
        _finish(fig, title=title, caption=caption)
    return fig


def plot_sweep_shares(
    *,
    shares: pd.DataFrame,
    kinds: Mapping[str, str],
    title: str,
    caption: str | None = None,
    parameter_label: str = "sweep point",
) -> Figure:
    """Every primitive's share of the initial energy at every point of a sweep (a heat map).

    Parameters
    ----------
    shares : pandas.DataFrame
        Shares [-], one row per primitive (index: names, in the model's order) and one
        column per sweep point (columns: the points' labels, in the sweep's order);
        rounding already set to 0, NaN where a run has no such primitive.
    kinds : mapping
        Kind of each primitive (row labels).
    title, caption : str
        Figure title and small print.
    parameter_label : str
        What the columns are (the swept keys).

    Returns
    -------
    matplotlib.figure.Figure
        Cells coloured on a symmetric logarithmic scale (linear within +-1 %) and
        written with their value [%], so that shares of 0.5 % and 5000 % both read.
        Primitives are the rows, sweep points the columns; a sweep with many more
        points than primitives is drawn the other way round (points as rows, their
        labels written level).
    """
    from matplotlib.colors import SymLogNorm

    with _rc():
        values = 100 * shares.to_numpy(dtype=float)
        primitive_labels = [f"{p} ({kinds.get(p, '')})" for p in shares.index]
        point_labels = [str(c) for c in shares.columns]
        points_as_rows = len(point_labels) > max(16, 2 * len(primitive_labels))
        if points_as_rows:
            values = values.T
            row_labels, column_labels = point_labels, primitive_labels
        else:
            row_labels, column_labels = primitive_labels, point_labels
        n_rows, n_cols = values.shape
        column_len = max((len(c) for c in column_labels), default=4)
        row_len = max((len(r) for r in row_labels), default=4)
        width = min(max(8.0, 0.62 * n_cols + 2.5 + 0.06 * row_len), 30.0)
        fig = Figure(figsize=(width, 0.36 * n_rows + 2.4 + 0.065 * column_len), layout="constrained")
        ax = fig.subplots()
        peak = float(np.nanmax(np.abs(values))) if np.isfinite(values).any() else 1.0
        norm = SymLogNorm(linthresh=1.0, vmin=-max(peak, 1.0), vmax=max(peak, 1.0), base=10)
        image = ax.imshow(np.ma.masked_invalid(values), cmap="RdBu_r", norm=norm, aspect="auto")
        font = 7.0 if n_cols <= 20 else 6.0
        for i in range(n_rows):
            for j in range(n_cols):
                v = values[i, j]
                text = "" if not np.isfinite(v) else "0" if v == 0 else f"{v:.3g}" if abs(v) < 1e4 else f"{v:.2g}"
                dark = np.isfinite(v) and abs(norm(v) - 0.5) > 0.3
                cell = ax.text(j, i, text, ha="center", va="center", fontsize=font,
                               color="white" if dark else "#222222")
                cell.set_in_layout(False)
        ax.set_yticks(np.arange(n_rows), row_labels, fontsize=8)
        ax.set_xticks(np.arange(n_cols), column_labels, rotation=90, fontsize=7.5)
        if points_as_rows:
            ax.set_ylabel(parameter_label)
            ax.xaxis.tick_top()
        else:
            ax.set_xlabel(parameter_label)
        ax.grid(False)
        ax.tick_params(length=0)
        bar = fig.colorbar(image, ax=ax, shrink=0.9)
        bar.set_label("share of W(0) [%] (linear within \u00b11 %, logarithmic beyond)")
        _finish(fig, title=title, caption=caption)
    return fig


def plot_sweep_panels(
    *,
    ledger: pd.DataFrame,
    labels: Mapping[str, str],
    initial_energy: Mapping[str, float],
    title: str,
    caption: str | None = None,
    primitives: Sequence[str] | None = None,
    colour_key: Mapping[str, object] | None = None,
    colour_title: str = "",
) -> Figure:
    """Small multiples over a sweep: one row per primitive, one line per sweep point.

    Parameters
    ----------
    ledger : pandas.DataFrame
        Long ledger of the sweep's runs.
    labels : mapping
        run id -> the point's label (its swept values), in the sweep's order.
    initial_energy : mapping
        run id -> ``W(0)`` [J] (rounding: :func:`plot_primitive_panels`).
    title, caption : str
        Figure title and small print.
    primitives : sequence of str, optional
        Rows (default: all, in the model's order).
    colour_key : mapping, optional
        run id -> the value of one swept key (e.g. the design), for a sweep of more
        than :data:`LEGEND_POINTS` points: the lines are coloured by it instead (a colour
        bar for distinct numbers, one colour per value otherwise).
    colour_title : str
        Name of that key.

    Returns
    -------
    matplotlib.figure.Figure
        Power on the left, energy since t = 0 on the right, each panel in its own unit
        (symlog when the sweep's peaks in it span more than three decades). Up to
        :data:`LEGEND_POINTS` points are coloured in the sweep's order and each named in
        the legend; more are coloured by ``colour_key``.
    """
    import matplotlib

    with _rc():
        order = list(primitives) if primitives is not None else order_primitives(ledger)
        kinds = primitive_kinds(ledger)
        groups = {(str(prim), str(run)): frame.sort_values("time_s")
                  for (prim, run), frame in ledger.groupby(["primitive", "run_id"], sort=False, observed=True)}
        present = {run for _, run in groups}
        runs = [r for r in labels if r in present]
        cmap = matplotlib.colormaps["viridis"]
        colors = {r: cmap(k / max(len(runs) - 1, 1) * 0.92) for k, r in enumerate(runs)}
        keys = [colour_key[r] for r in runs] if colour_key is not None and len(runs) > LEGEND_POINTS else None
        value_norm = None
        if keys is not None and all(isinstance(k, (int, float)) for k in keys) and len(set(keys)) == len(keys):
            value_norm = matplotlib.colors.Normalize(vmin=min(keys), vmax=max(keys))
            colors = {r: cmap(0.92 * value_norm(k)) for r, k in zip(runs, keys)}
        elif keys is not None:
            values = list(dict.fromkeys(keys))
            palette = matplotlib.colormaps["tab10"]
            colors = {r: palette(values.index(k) % 10) for r, k in zip(runs, keys)}
        n = len(order)
        fig = Figure(figsize=(13, 1.6 * n + 2.2), layout="constrained")
        axes = np.atleast_2d(fig.subplots(n, 2, sharex=True))
        for i, name in enumerate(order):
            for col, (value, unit, what) in enumerate((("power_W", "W", "power"), ("energy_J", "J", "energy"))):
                ax = axes[i, col]
                traces = {}
                for run in runs:
                    trace = groups.get((name, run))
                    if trace is None or trace.empty:
                        continue
                    w0 = float(initial_energy.get(run, 0.0))
                    t = trace["time_s"].to_numpy()
                    horizon = float(t[-1] - t[0]) if t.size > 1 else 1.0
                    energy = zero_rounding(trace["energy_J"].to_numpy(), scale=w0)
                    if value == "power_W":
                        # A power that moves only rounding-level energy is rounding too.
                        values = zero_rounding(trace[value].to_numpy(), scale=w0 / horizon) * bool(np.any(energy))
                    else:
                        values = energy
                    traces[run] = envelope(t, values)
                peaks = np.array([np.max(np.abs(v), initial=0.0) for _, v in traces.values()])
                fac, label_unit = choose_scale(np.concatenate([v for _, v in traces.values()]) if traces
                                               else np.zeros(1), unit=unit)
                for run, (t, v) in traces.items():
                    ax.plot(t, v * fac, color=colors[run], lw=0.9, label=labels[run])
                ax.axhline(0.0, color="black", lw=0.6)
                positive = peaks[peaks > 0]
                note = ""
                if positive.size and positive.max() > 1e3 * positive.min():
                    ax.set_yscale("symlog", linthresh=float(positive.min()) * fac)
                    note = " (symlog)"
                if not positive.size:
                    note = f" (rounding, below {ROUNDING_RTOL:g} W(0): drawn as 0)"
                ax.set_ylabel(f"{'P' if col == 0 else 'E'} [{label_unit}]", fontsize=8.5)
                ax.set_title(f"{name} ({kinds.get(name, '')}): {what}{note}", loc="left", fontsize=9.5, pad=3)
                ax.tick_params(labelsize=8)
        for ax in axes[-1]:
            ax.set_xlabel("time [s]")
        # Right of the panels, level with their middle (the title has the top).
        if keys is None:
            handles, names = axes[0, 0].get_legend_handles_labels()
            fig.legend(handles, names, loc="outside right center", fontsize=8,
                       title="sweep points\n(colour: the sweep's order)", title_fontsize=8.5)
        elif value_norm is not None:
            mappable = matplotlib.cm.ScalarMappable(norm=value_norm, cmap=matplotlib.colors.ListedColormap(
                cmap(np.linspace(0.0, 0.92, 256))))
            fig.colorbar(mappable, ax=axes, location="right", shrink=0.5, label=f"{colour_title} (one line each)")
        else:
            values = list(dict.fromkeys(keys))
            handles = [Line2D([], [], color=colors[runs[keys.index(v)]], lw=1.6, label=str(v)) for v in values]
            fig.legend(handles=handles, loc="outside right center", fontsize=8, title_fontsize=8.5,
                       title=f"colour: {colour_title}\n(one line per point\nof the other swept keys)")
        _finish(fig, title=title, caption=caption)
    return fig


__all__ = [
    "PRIMITIVE_COLORS",
    "KIND_COLORS",
    "color_for",
    "choose_scale",
    "format_quantity",
    "dominant_frequency",
    "plot_power_energy",
    "plot_energy_balance",
    "plot_power_zoom",
    "plot_sweep",
    "plot_energy_shares",
    "plot_turns_ratio_sweep",
    "plot_design_sweep",
    "plot_initial_condition_shares",
    "plot_sweep_shares",
    "plot_sweep_panels",
    "plot_primitive_panels",
    "plot_channels",
    "plot_root_locus",
    "plot_mode_shapes",
]


def plot_supply(*, trace: pd.DataFrame, summary: Mapping, title: str, caption: str | None = None) -> Figure:
    """A source with a buffer beside it: its power, the buffer's state of charge, the
    external supply (README "Supply analysis").

    Parameters
    ----------
    trace : pandas.DataFrame
        One source's ``supply_trace`` rows: ``time_s`` [s], ``source_power_W`` [W]
        (positive out of the source), ``buffer_energy_J`` [J], ``external_power_W`` [W],
        ``external_energy_J`` [J].
    summary : mapping
        Its ``supply`` row (``external_energy_no_buffer_J``, ``external_energy_J``,
        ``min_buffer_J``, ``capacity_J``, ``efficiency``, ...).
    title, caption : str

    Returns
    -------
    matplotlib.figure.Figure
        Three rows sharing time: the source's power (out of the source above zero,
        into it below, shaded), the buffer's stored energy (its capacity dashed when
        bounded), the external supply's power and cumulative energy without and with
        the buffer.
    """
    t = trace["time_s"].to_numpy(dtype=float)
    p = trace["source_power_W"].to_numpy(dtype=float)
    b = trace["buffer_energy_J"].to_numpy(dtype=float)
    ext = trace["external_power_W"].to_numpy(dtype=float)
    ext_j = trace["external_energy_J"].to_numpy(dtype=float)
    dt = np.diff(t, prepend=t[:1])
    # Without a buffer the external supply delivers every positive part (sampled
    # trapezoids, drawn only; the table's figures are exact).
    pos = np.clip(p, 0.0, None)
    no_buffer = np.concatenate([[0.0], np.cumsum(0.5 * (pos[1:] + pos[:-1]) * dt[1:])])
    with _rc():
        fig = Figure(figsize=(9.0, 8.5), layout="constrained")
        axes = fig.subplots(3, 1, sharex=True)
        fp, up = choose_scale(p, unit="W")
        axes[0].plot(t, p * fp, color="#333333", lw=1.0)
        axes[0].fill_between(t, p * fp, 0.0, where=p > 0, color="#d62728", alpha=0.35, lw=0,
                             label="out of the source (supplied)")
        axes[0].fill_between(t, p * fp, 0.0, where=p < 0, color="#2ca02c", alpha=0.35, lw=0,
                             label="into the source (absorbed)")
        axes[0].axhline(0.0, color="black", lw=0.8)
        axes[0].set_ylabel(f"source power [{up}]")
        axes[0].legend(loc="best", fontsize=9)
        fb, ub = choose_scale(np.concatenate([b, [summary.get("min_buffer_J") or 0.0]]), unit="J")
        axes[1].plot(t, b * fb, color="#1f77b4", lw=1.4, label="buffer's stored energy")
        capacity = summary.get("capacity_J")
        if capacity is not None and math.isfinite(capacity):
            axes[1].axhline(capacity * fb, color="#1f77b4", ls="--", lw=1.0, label="capacity")
        axes[1].axhline((summary.get("min_buffer_J") or 0.0) * fb, color="#ff7f0e", ls=":", lw=1.2,
                        label=f"smallest buffer that saves all: {format_quantity(summary.get('min_buffer_J'), unit='J')}")
        axes[1].set_ylabel(f"state of charge [{ub}]")
        axes[1].legend(loc="best", fontsize=9)
        fe, ue = choose_scale(ext, unit="W") if np.any(ext) else choose_scale(pos, unit="W")
        axes[2].plot(t, ext * fe, color="#9467bd", lw=1.0, label="external power with the buffer")
        axes[2].set_ylabel(f"external power [{ue}]")
        twin = axes[2].twinx()
        fj, uj = choose_scale(no_buffer, unit="J")
        twin.plot(t, no_buffer * fj, color="#d62728", lw=1.4, ls="--", label="external energy, no buffer")
        twin.plot(t, ext_j * fj, color="#9467bd", lw=1.6, label="external energy, with the buffer")
        twin.set_ylabel(f"external energy [{uj}]")
        handles = axes[2].get_legend_handles_labels()[0] + twin.get_legend_handles_labels()[0]
        axes[2].legend(handles=handles, loc="center right", fontsize=9)
        axes[2].set_xlabel("time [s]")
        _finish(fig, title=title, caption=caption)
    return fig


def plot_front(*, front: pd.DataFrame, title: str, x_label: str, y_label: str, parameter_label: str,
               caption: str | None = None, x_unit: str = "s", y_unit: str = "J") -> Figure:
    """A trade-off front of two objectives (both minimised) over a controller family.

    Parameters
    ----------
    front : pandas.DataFrame
        ``front`` rows of one front: ``x_value``, ``y_value``, ``pareto``, ``reference``,
        ``feasible``, ``values`` (the parameters' values; the first colours the points).
    title, x_label, y_label, parameter_label : str
        Axis labels without units (units are added).
    caption : str
    x_unit, y_unit : str

    Returns
    -------
    matplotlib.figure.Figure
        Every candidate coloured by its parameter, the Pareto front joined, the
        reference design marked.
    """
    data = front[np.isfinite(front["x_value"].astype(float)) & np.isfinite(front["y_value"].astype(float))]
    x = data["x_value"].to_numpy(dtype=float)
    y = data["y_value"].to_numpy(dtype=float)
    param = np.array([v[0] for v in data["values"]], dtype=float)
    fx, ux = choose_scale(x, unit=x_unit)
    fy, uy = choose_scale(y, unit=y_unit)
    with _rc():
        fig = Figure(figsize=(8.0, 6.0), layout="constrained")
        ax = fig.subplots()
        cand = ~data["reference"].to_numpy(dtype=bool)
        scatter = ax.scatter(x[cand] * fx, y[cand] * fy, c=param[cand], cmap="viridis", s=28, zorder=2,
                             label="candidates")
        fig.colorbar(scatter, ax=ax, label=parameter_label)
        pareto = data["pareto"].to_numpy(dtype=bool)
        order = np.argsort(x[pareto])
        ax.plot(x[pareto][order] * fx, y[pareto][order] * fy, color="black", lw=1.2, zorder=1,
                label="Pareto front")
        ref = data["reference"].to_numpy(dtype=bool)
        if ref.any():
            on = "on the front" if bool(pareto[ref][0]) else "off the front"
            ax.scatter(x[ref] * fx, y[ref] * fy, marker="*", s=260, color="#d62728", edgecolor="black",
                       zorder=3, label=f"thesis design ({on})")
        ax.set_xlabel(f"{x_label} [{ux}]")
        ax.set_ylabel(f"{y_label} [{uy}]")
        ax.set_yscale("log")
        ax.legend(loc="best", fontsize=9)
        _finish(fig, title=title, caption=caption)
    return fig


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


def plot_mean_power_sweep(*, frame: pd.DataFrame, parameter: str, title: str, caption: str | None = None) -> Figure:
    """Mean powers against a swept parameter, and the sources' share of the injected power.

    Parameters
    ----------
    frame : pandas.DataFrame
        One row per sweep point, sorted by ``parameter``: ``injected_power_W``,
        ``dissipated_mean_power_W``, ``source_mean_power_W`` [W] (README sign: positive
        out of a source).
    parameter : str
        The x column (``zeta``).
    """
    with _rc():
        fig = Figure(figsize=(10, 7.5), layout="constrained")
        top, bottom = fig.subplots(2, 1, sharex=True)
        x = frame[parameter].to_numpy(float)
        scale, unit = choose_scale(frame["injected_power_W"].to_numpy(float), unit="W")
        for column, label, color in (("injected_power_W", "injected by the disturbance", "#555555"),
                                     ("dissipated_mean_power_W", "into the damper", color_for("damper")),
                                     ("source_mean_power_W", "out of the force source", color_for("force", 1))):
            top.plot(x, frame[column].to_numpy(float) * scale, marker="o", ms=3, label=label, color=color)
        top.axhline(0.0, color="#999999", lw=0.8)
        top.set_ylabel(f"mean power [{unit}]")
        top.legend(loc="best", fontsize=9)
        share = frame["source_mean_power_W"].to_numpy(float) / frame["injected_power_W"].to_numpy(float)
        bottom.plot(x, 100 * share, marker="o", ms=3, color=color_for("force", 1))
        bottom.axhline(0.0, color="#999999", lw=0.8)
        bottom.set_ylabel("source supply / injected [%]")
        bottom.set_xlabel(parameter)
        crossings = sign_crossings(x, share)
        if not crossings:
            side = "absorbs" if np.all(share <= 0) else "supplies" if np.all(share >= 0) else "changes"
            bottom.text(0.99, 0.03, f"no sign change over the sweep: the source {side} on average at every point",
                        transform=bottom.transAxes, ha="right", fontsize=9, color="#aa3333")
        for where in crossings:
            for ax in (top, bottom):
                ax.axvline(where, color="#aa3333", ls=":", lw=1.2)
            bottom.annotate(f"sign change near {parameter} = {where:.3g}", (where, 0.0), xytext=(6, 10),
                            textcoords="offset points", fontsize=9, color="#aa3333")
        bottom.text(0.01, 0.03, "below 0: the source absorbs on average", transform=bottom.transAxes, fontsize=8,
                    color="#444444")
        _finish(fig, title=title, caption=caption)
    return fig


def plot_mean_power_spectrum(*, frame: pd.DataFrame, primitives: Sequence[str], modes_Hz: Sequence[float],
                             title: str, caption: str | None = None) -> Figure:
    """Mean power of chosen primitives against forcing frequency (log-log), with the
    disturbance's injected power and the structure's modes marked.

    Parameters
    ----------
    frame : pandas.DataFrame
        ``mean_power`` rows of one run: ``frequency_Hz``, ``primitive``,
        ``mean_power_W``, ``injected_power_W``.
    primitives : sequence of str
        Primitives to draw; a negative mean power (a source absorbing) is drawn dashed,
        at its magnitude.
    modes_Hz : sequence of float
        Natural frequencies to mark [Hz].
    """
    with _rc():
        fig = Figure(figsize=(11, 7.5), layout="constrained")
        top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(3, 2))
        injected = frame.drop_duplicates("frequency_Hz").sort_values("frequency_Hz")
        nu = injected["frequency_Hz"].to_numpy(float)
        top.loglog(nu, injected["injected_power_W"].to_numpy(float), color="#555555", lw=2.0, label="injected")
        for i, name in enumerate(primitives):
            rows = frame[frame["primitive"] == name].sort_values("frequency_Hz")
            if rows.empty:
                continue
            f = rows["frequency_Hz"].to_numpy(float)
            p = rows["mean_power_W"].to_numpy(float)
            color = color_for(name, i)
            positive = np.where(p > 0, p, np.nan)
            negative = np.where(p < 0, -p, np.nan)
            top.loglog(f, positive, color=color, label=name)
            top.loglog(f, negative, color=color, ls="--", label=f"{name} (absorbing: -P)" if np.isfinite(negative).any()
                       else None)
            bottom.semilogx(f, 100 * p / rows["injected_power_W"].to_numpy(float), color=color, label=name)
        for mode, where in enumerate(modes_Hz, start=1):
            if nu.size and nu.min() <= where <= nu.max():
                for ax in (top, bottom):
                    ax.axvline(where, color="#bbbbbb", lw=0.9, ls=":")
                top.annotate(f"mode {mode}\n{where:.4g} Hz", (where, 1.0), xycoords=("data", "axes fraction"),
                             xytext=(3, -24), textcoords="offset points", fontsize=8, color="#666666")
        top.set_ylabel("mean power [W]")
        top.legend(loc="lower left", fontsize=8, ncol=2)
        bottom.axhline(0.0, color="#999999", lw=0.8)
        bottom.set_ylabel("share of injected [%]")
        bottom.set_xlabel("forcing frequency [Hz]")
        _finish(fig, title=title, caption=caption)
    return fig
