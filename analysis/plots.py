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

from analysis.frames import BALANCE_KINDS, order_primitives, pivot_ledger, primitive_kinds, stored_energy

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

    Returns
    -------
    matplotlib.figure.Figure
        The zoomed panel names the dominant frequency of the power [Hz] (FFT peak).
    """
    with _rc():
        power = pivot_ledger(ledger, value="power_W", primitives=[primitive])[primitive]
        t = power.index.to_numpy()
        p = power.to_numpy()
        fac, unit = choose_scale(p, unit="W")
        freq = dominant_frequency(time_s=t, values=p)
        fig = Figure(figsize=(10, 7), layout="constrained")
        ax_full, ax_zoom = fig.subplots(2, 1)
        kind = primitive_kinds(ledger).get(primitive, "")
        for ax in (ax_full, ax_zoom):
            ax.plot(t, p * fac, color=color_for(primitive), lw=0.8 if ax is ax_full else 1.4,
                    label=f"{primitive} ({kind}), power at the samples")
            ax.legend(loc="upper right")
            ax.set_ylabel(f"power of {primitive} [{unit}]")
            ax.set_xlabel("time [s]")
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

    Returns
    -------
    matplotlib.figure.Figure
        Left: signed bars per primitive [% of W(0)] coloured by kind (couplings and
        aggregates hatched: they are not part of the balance), with the figures in a
        column beside the axes; aggregate bars beyond the others' scale are clipped
        and marked with a triangle. Right: the balance as two stacked bars, what came in
        and what went out.
    """
    from matplotlib.patches import Patch
    from matplotlib.transforms import blended_transform_factory

    with _rc():
        order = order_primitives(shares)
        data = shares.assign(primitive=shares["primitive"].astype(str), kind=shares["kind"].astype(str))
        data = data.set_index("primitive").loc[order]
        n = len(order)
        fig = Figure(figsize=(13, max(4.8, 0.42 * n + 2.6)), layout="constrained")
        ax_bar, ax_bud = fig.subplots(1, 2, width_ratios=(1.45, 1))
        y = np.arange(n)[::-1]
        pct = data["share"].to_numpy(dtype=float) * 100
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
            tr = transient.assign(primitive=transient["primitive"].astype(str)).set_index("primitive")
            tr_pct = tr.reindex(order)["share"].to_numpy(dtype=float) * 100
            (marks,) = ax_bar.plot(tr_pct, y, ls="none", marker="|", ms=16, mew=2.2, color="black",
                                   label="whole transient (t \u2192 \u221e)")
            handles.append(marks)
            extent = np.fmax(extent, np.abs(tr_pct))
        # Aggregates (sums such as an op-amp's rail power) can be many times W(0);
        # they do not set the scale, and bars beyond it are clipped and marked.
        scaled = np.array([k != "aggregate" for k in data["kind"]])
        basis = extent[scaled] if scaled.any() else extent
        span = max(float(np.nanmax(basis)) if basis.size else 1.0, 1.0)
        limit = 1.08 * span
        for bar, value in zip(bars, pct):
            if abs(value) > limit:
                bar.set_width(np.sign(value) * limit)
                ax_bar.text(np.sign(value) * limit, bar.get_y() + bar.get_height() / 2,
                            "\u25b6" if value > 0 else "\u25c0", ha="right" if value > 0 else "left",
                            va="center", fontsize=10, color="#333333")
        # The figures go in a column right of the axes, like a table, where they
        # cannot cover a bar.
        column = blended_transform_factory(ax_bar.transAxes, ax_bar.transData)
        for yi, value, energy in zip(y, pct, data["energy_J"].to_numpy(dtype=float)):
            ax_bar.text(1.02, yi, f"{value:+6.1f} %\n{format_quantity(energy, unit='J')}", transform=column,
                        va="center", ha="left", fontsize=8.5, family="monospace")
        ax_bar.axvline(0.0, color="black", lw=0.8)
        ax_bar.set_yticks(y, [f"{p}\n({k})" for p, k in zip(order, data["kind"])], fontsize=8.5)
        ax_bar.set_xlim(-limit, limit)
        ax_bar.set_ylim(-0.7, n - 0.3)
        ax_bar.set_xlabel("energy over the horizon as a share of W(0) [%]")
        ax_bar.set_title("per primitive (signs: README conventions)", loc="left")
        ax_bar.grid(axis="y", visible=False)

        ypos = {"in": 1.0, "out": 0.0}
        verbs = {("in", "source"): "supplied", ("out", "source"): "absorbed", ("out", "dissipator"): "dissipated"}
        for side, yb in ypos.items():
            left = 0.0
            part = budget[budget["side"] == side]
            for j, (item, kind, share) in enumerate(zip(part["item"], part["kind"], part["share"])):
                width = 100 * float(share)
                alpha = 0.45 if item in ("initial stored", "still stored") else 0.9
                ax_bud.barh(yb, width, left=left, color=KIND_COLORS.get(kind, "#7f7f7f"), alpha=alpha,
                            edgecolor="white", height=0.6)
                verb = verbs.get((side, kind))
                text = f"{item}\n{verb}\n{width:.1f} %" if verb else f"{item}\n{width:.1f} %"
                if width >= 12:
                    ax_bud.text(left + width / 2, yb, text, ha="center", va="center",
                                fontsize=8.5 if width >= 35 else 7.5)
                elif width > 0.05:
                    ax_bud.annotate(text.replace("\n", " "), xy=(left + width / 2, yb + 0.3),
                                    xytext=(0, 6 + 11 * (j % 2)), textcoords="offset points", fontsize=7.5,
                                    ha="center", va="bottom")
                left += width
        ax_bud.set_yticks([1.0, 0.0], ["came in", "went out"])
        ax_bud.set_xlabel("share of W(0) [%]")
        ax_bud.set_ylim(-1.1, 1.8)
        # The kinds' key sits in the empty strip under the bars (not over a bar).
        ax_bud.legend(handles=handles, loc="lower center", ncols=3, fontsize=8.5, frameon=False)
        ax_bud.set_title("balance: W(0) + supplied\n= still stored + dissipated + absorbed", loc="left", fontsize=10)
        ax_bud.grid(axis="y", visible=False)
        _finish(fig, title=title, caption=caption)
    return fig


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
        show the stored energy ``W_i(t)`` dashed.
    """
    with _rc():
        order = list(primitives) if primitives is not None else order_primitives(ledger)
        power = pivot_ledger(ledger, value="power_W", primitives=order)
        energy = pivot_ledger(ledger, value="energy_J", primitives=order)
        stored = pivot_ledger(ledger, value="stored_J", primitives=order)
        kinds = primitive_kinds(ledger)
        t = power.index.to_numpy()
        n = len(order)
        fig = Figure(figsize=(12, 1.55 * n + 1.4), layout="constrained")
        axes = np.atleast_2d(fig.subplots(n, 2, sharex=True))
        for i, name in enumerate(order):
            color = color_for(name, i)
            kind = kinds.get(name, "")
            ax_p, ax_e = axes[i]
            p = power[name].to_numpy()
            pf, pu = choose_scale(p, unit="W")
            ax_p.plot(t, p * pf, color=color, lw=1.0)
            ax_p.axhline(0.0, color="black", lw=0.6)
            ax_p.set_ylabel(f"P [{pu}]", fontsize=8.5)
            ax_p.set_title(f"{name} ({kind}): power", loc="left", fontsize=9.5, pad=3)
            e = energy[name].to_numpy()
            series = [e]
            is_storage = kind == "storage" and np.isfinite(stored[name].to_numpy()).any()
            if is_storage:
                series.append(stored[name].to_numpy())
            ef, eu = choose_scale(np.concatenate(series), unit="J")
            ax_e.plot(t, e * ef, color=color, lw=1.2, label="energy since t = 0")
            if is_storage:
                ax_e.plot(t, stored[name].to_numpy() * ef, color=color, lw=1.0, ls="--", alpha=0.7,
                          label="stored W(t)")
                ax_e.legend(loc="upper right", fontsize=7)
            ax_e.axhline(0.0, color="black", lw=0.6)
            ax_e.set_ylabel(f"E [{eu}]", fontsize=8.5)
            ax_e.set_title(f"{name}: energy, {format_quantity(float(e[-1]), unit='J')} at {t[-1]:.3g} s",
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
    "plot_primitive_panels",
    "plot_channels",
    "plot_root_locus",
    "plot_mode_shapes",
]
