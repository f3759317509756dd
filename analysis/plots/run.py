"""Figures of one run: power and energy, the balance, a zoom, shares, panels, channels."""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.text import Text

from analysis.frames import (BALANCE_KINDS, ROUNDING_RTOL, order_primitives, pivot_ledger, primitive_kinds,
                             stored_energy, zero_rounding)
from analysis.plots.style import (FALLBACK_COLORS, KIND_COLORS, STORED_COLOR, SYMLOG_SHARE_PCT, choose_scale,
                                  color_for, finish_figure, format_quantity, label_for, percent_formatter, renderer,
                                  style_context, thin_tick_labels)
from analysis.signals import dominant_frequency, sign_changes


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
    with style_context():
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
        _power_panel(ax_p, power=power, factor=p_fac, unit=p_unit, kinds=primitive_kinds(ledger),
                     annotate_sign_change=annotate_sign_change, power_limit=power_limit)
        _energy_panel(ax_e, energy=energy, simpson=simpson, stored=stored, w0=w0, horizon=horizon,
                      show_simpson=show_simpson, factor=e_fac, unit=e_unit)
        finish_figure(fig, title=title, caption=caption)
    return fig


def _power_panel(ax_p, *, power: pd.DataFrame, factor: float, unit: str, kinds: Mapping[str, str],
                 annotate_sign_change: Sequence[str], power_limit: tuple[float, str] | None) -> None:
    """Power of each primitive [W, drawn times ``factor`` in ``unit``], the rating line,
    the first sign change of the named primitives."""
    t = power.index.to_numpy()
    p_fac, p_unit = factor, unit
    for name in power.columns:
        color = color_for(name)
        kind = kinds.get(name, "")
        ax_p.plot(t, power[name].to_numpy() * p_fac, color=color, lw=1.6, label=f"{label_for(name)} ({kind})")
    ax_p.axhline(0.0, color="black", lw=0.8)
    if power_limit is not None:
        ax_p.axhline(power_limit[0] * p_fac, color="#d62728", lw=1.0, ls="--", label=power_limit[1])
    notes = []
    for name in annotate_sign_change:
        if name not in power.columns:
            continue
        values = power[name].to_numpy()
        times = sign_changes(t, values)
        if times.size:
            t0 = float(times[0])
            verb = "delivers" if values[np.nonzero(values)[0][0]] > 0 else "absorbs"
            ax_p.axvline(t0, color=color_for(name), lw=0.9, ls=":")
            ax_p.plot([t0], [0.0], marker="o", ms=5, color=color_for(name), zorder=5)
            notes.append(f"{label_for(name)} {verb} power until t = {t0:.3g} s")
    if notes:
        # In the panel title rather than on the curves, where it can hide data.
        ax_p.set_title("; ".join(notes), loc="right", fontsize=10, color="#444444")
    ax_p.set_ylabel(f"power [{p_unit}]")
    ax_p.set_title("power (positive into passive primitives, out of sources)", loc="left")
    ax_p.legend(loc="upper right", ncols=2 if len(power.columns) > 4 else 1)


def _energy_panel(ax_e, *, energy: pd.DataFrame, simpson: pd.DataFrame, stored: pd.Series | None,
                  w0: float | None, horizon: float, show_simpson: bool, factor: float, unit: str) -> None:
    """Energy of each primitive with its share of W(0), Simpson's figures at a few
    samples, W(t) and W(0)."""
    t = energy.index.to_numpy()
    e_fac, e_unit = factor, unit
    for name in energy.columns:
        color = color_for(name)
        end = float(energy[name].iloc[-1])
        share = f", {100 * end / w0:.1f} % of W(0)" if w0 else ""
        label = f"{label_for(name)}: {format_quantity(end, unit='J')} at {horizon:.3g} s{share}"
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
    with style_context():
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
        for name in diss if len(diss) + len(srcs) > 1 else []:
            end = float(energy[name].iloc[-1])
            label = f"{label_for(name)}: {format_quantity(end, unit='J')} at {t[-1]:.3g} s"
            if abs(end) >= 0.005 * w0:
                ax.plot(t, energy[name].to_numpy() * fac, color=color_for(name), lw=1.0, alpha=0.8, label=label)
            else:
                # Too small to see against W(0): named in the legend only.
                ax.plot([], [], ls="none", label=label + " (too small to draw)")
        ax.set_xlabel("time [s]")
        ax.set_ylabel(f"energy [{unit}]")
        ax.set_xlim(t[0], t[-1])
        ax.legend(loc="center right")
        finish_figure(fig, title=title, caption=caption)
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
    with style_context():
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
        color, shown = color_for(primitive), label_for(primitive)
        ax_full.plot(t, p * fac, color=color, lw=0.8, label=f"{shown} ({kind}), power at the samples")
        window = t <= zoom_s
        if dense is None:
            ax_zoom.plot(t, p * fac, color=color, lw=1.4, label=f"{shown} ({kind}), power at the samples")
        else:
            for ax in axes[1:]:
                ax.plot(dense[0], dense[1] * fac, color=color, lw=1.1, label=f"{shown} ({kind}), {dense_label}")
                ax.plot(t[window], p[window] * fac, ls="none", marker="o", ms=2.6 if ax is ax_zoom else 4,
                        color="#222222", label=f"the run's samples (every {1e3 * (t[1] - t[0]):.3g} ms)")
        for ax in axes:
            ax.legend(loc="upper right")
            ax.set_ylabel(f"power of {shown} [{unit}]")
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
        finish_figure(fig, title=title, caption=caption)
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
    with style_context():
        order = order_primitives(shares)
        data = shares.assign(primitive=shares["primitive"].astype(str), kind=shares["kind"].astype(str))
        data = data.set_index("primitive").loc[order]
        w0 = initial_energy if initial_energy is not None else _initial_energy_of(data)
        energy = data["energy_J"].to_numpy(dtype=float)
        rounding = np.abs(energy) < ROUNDING_RTOL * w0
        n = len(order)
        fig = Figure(figsize=(13, max(4.8, 0.42 * n + 2.6)), layout="constrained")
        ax_bar, ax_bud = fig.subplots(1, 2, width_ratios=(1.45, 1))
        handles, symlog = _share_bars(ax_bar, data=data, order=order, transient=transient, w0=w0, energy=energy,
                                      rounding=rounding)
        _draw_balance(fig, ax_bud, budget)
        ax_bud.legend(handles=handles, loc="lower center", ncols=3, fontsize=8.5, frameon=False)
        finish_figure(fig, title=title, caption=caption)
        _place_balance_labels(fig, ax_bud)
        if symlog:
            thin_tick_labels(fig, [ax_bar], formatter=percent_formatter())
    return fig


def _share_bars(ax_bar, *, data: pd.DataFrame, order: Sequence[str], transient: pd.DataFrame | None, w0: float,
                energy: np.ndarray, rounding: np.ndarray) -> tuple[list, bool]:
    """The per-primitive bars of :func:`plot_energy_shares`, their figures in a column
    beside the axes; returns the legend handles (kinds, transient marks) and whether the
    axis is symlog."""
    from matplotlib.patches import Patch
    from matplotlib.transforms import blended_transform_factory

    n = len(order)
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
        ax_bar.xaxis.set_major_formatter(percent_formatter())
        ax_bar.set_xlabel("energy over the horizon as a share of W(0) [%] (linear to \u00b1100 %, "
                          "logarithmic beyond)")
    else:
        ax_bar.set_xlabel("energy over the horizon as a share of W(0) [%]")
    ax_bar.set_title("per primitive (signs: docs, Concepts)", loc="left")
    ax_bar.grid(axis="y", visible=False)
    return handles, symlog


def _initial_energy_of(data: pd.DataFrame) -> float:
    """W(0) [J] from a shares frame (energy / share of any row with a share)."""
    share = data["share"].to_numpy(dtype=float)
    energy = data["energy_J"].to_numpy(dtype=float)
    ok = np.isfinite(share) & (np.abs(share) > 1e-6)
    return float(np.median(energy[ok] / share[ok])) if ok.any() else 1.0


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


def _place_balance_labels(fig: Figure, ax) -> None:
    """Label each balance segment inside it when the text fits, else beside the bar.

    Outside labels go above the "came in" bar and below the "went out" bar, each
    stacked one text height further out until it overlaps no label placed before it;
    they are left out of the layout so that placing them moves nothing else.
    """
    drawn = renderer(fig)
    placed = []
    for bar, side, text in getattr(ax, "_balance_labels", []):
        box = bar.get_window_extent(drawn)
        cx, cy = bar.get_x() + bar.get_width() / 2, bar.get_y() + bar.get_height() / 2
        inside = ax.text(cx, cy, text, ha="center", va="center", fontsize=8.5)
        inside.set_in_layout(False)
        ext = inside.get_window_extent(drawn)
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
            ext = Text.get_window_extent(label, drawn)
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
    with style_context():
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
            color = color_for(name)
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
        finish_figure(fig, title=title, caption=caption)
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
    with style_context():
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
        finish_figure(fig, title=title, caption=caption)
    return fig
