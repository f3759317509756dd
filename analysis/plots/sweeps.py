"""Figures of a sweep: energies against a parameter, shares over initial conditions, a heat map, panels."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Mapping, Sequence

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import NullLocator

from analysis.frames import ROUNDING_RTOL, order_primitives, primitive_kinds, zero_rounding
from analysis.plots.style import (SYMLOG_SHARE_PCT, choose_scale, color_for, finish_figure, format_quantity, label_for,
                                  percent_formatter, style_context, thin_tick_labels)
from analysis.signals import envelope

if TYPE_CHECKING:
    from analysis.crossover import Crossover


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
    with style_context():
        values = frame[list(primitives)].to_numpy().ravel()
        if initial_energy is not None:
            values = np.append(values, initial_energy)
        fac, unit = choose_scale(values, unit="J")
        fig = Figure(figsize=(10, 6.5), layout="constrained")
        ax = fig.subplots()
        x = frame[parameter].to_numpy(dtype=float)
        for name in primitives:
            color = color_for(name)
            ax.plot(x, frame[name].to_numpy(dtype=float) * fac, color=color, lw=1.8, marker="o", ms=4,
                    label=f"{label_for(name)}: energy over the horizon")
            if transient is not None and name in transient.columns:
                ax.plot(transient[parameter].to_numpy(dtype=float), transient[name].to_numpy(dtype=float) * fac,
                        color=color, lw=1.0, ls="--", label=f"{label_for(name)}: whole transient (t \u2192 \u221e)")
        ax.axhline(0.0, color="black", lw=0.8)
        if initial_energy is not None:
            ax.axhline(initial_energy * fac, color="#888888", ls=":", lw=1.0)
            ax.annotate(f"W(0) = {format_quantity(initial_energy, unit='J')}", xy=(x.min(), initial_energy * fac),
                        xytext=(4, 4), textcoords="offset points", fontsize=9, color="#555555")
        if crossover is not None:
            _mark_crossover(ax, crossover=crossover, x=x, symbol=parameter_symbol or parameter, regions=regions)
        ax.set_xlabel(parameter_label or parameter)
        ax.set_ylabel(f"energy [{unit}]")
        ax.set_xlim(x.min(), x.max())
        ax.legend(loc="lower right")
        finish_figure(fig, title=title, caption=caption)
    return fig


def _mark_crossover(ax, *, crossover: "Crossover", x: np.ndarray, symbol: str, regions: tuple[str, str] | None) -> None:
    """A crossover as a vertical line and a boxed label, the two sides' names on top."""
    xc = crossover.estimate
    ax.axvline(xc, color="#444444", ls="--", lw=1.0)
    ax.plot([xc], [0.0], marker="D", color="#444444", ms=7, zorder=5)
    ax.annotate(
        f"{crossover.primitive} energy changes sign\nat {symbol} \u2248 {xc:.3f}\n"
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


def plot_initial_condition_shares(
    *,
    points: pd.DataFrame,
    bounds,
    title: str,
    caption: str | None = None,
    plane: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    state_labels: Sequence[str] | None = None,
    flows: Sequence[Mapping] | None = None,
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
    flows : sequence of mapping, optional
        One per run, in the order of ``points``: ``label``, ``time_s`` [s] and
        ``power_W`` [W] (the source's sampled power, positive out of it),
        ``sign_changes``, ``supplied_J`` and ``absorbed_J`` [J] (its totals). Drawn
        below as when the source supplies and when it absorbs.

    Returns
    -------
    matplotlib.figure.Figure
        Right: one marker per run (gid ``point``; its share in its tick label, clear of
        the lines), the bounds as horizontal lines (gid ``bound``); symlog beyond
        +-100 % when a bound exceeds :data:`SYMLOG_SHARE_PCT`. Left: the plane, or the
        two extreme states as bars (each component times the square root of its
        state's own stored-energy coefficient [sqrt(J)]). Below, with ``flows``: one
        band per run over time (gid ``flow``), red where the source supplies, blue
        where it absorbs, its sign changes and gross energies beside it.
    """
    with style_context():
        rows = len(flows) if flows else 0
        fig = Figure(figsize=(14, 6.8 + (0.42 * rows + 1.6 if rows else 0.0)), layout="constrained")
        if rows:
            grid = fig.add_gridspec(2, 2, width_ratios=(1, 1.15), height_ratios=(6.0, 0.42 * rows + 1.2))
            ax_left, ax_pts = fig.add_subplot(grid[0, 0]), fig.add_subplot(grid[0, 1])
            _flow_panel(fig.add_subplot(grid[1, :]), flows=flows, primitive=bounds.primitive)
        else:
            ax_left, ax_pts = fig.subplots(1, 2, width_ratios=(1, 1.15))
        lo, hi = 100 * bounds.min_share, 100 * bounds.max_share
        _share_points_panel(ax_pts, points=points, bounds=bounds)
        if plane is not None:
            _share_plane_panel(fig, ax_left, plane=plane, points=points, bounds=bounds, state_labels=state_labels,
                               lo=lo, hi=hi)
        else:
            _extreme_states_panel(ax_left, bounds=bounds, state_labels=state_labels, lo=lo, hi=hi)
        finish_figure(fig, title=title, caption=caption)
    return fig


def _share_points_panel(ax_pts, *, points: pd.DataFrame, bounds) -> None:
    """Each run's share as a marker, the bounds over every initial state as lines."""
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
    ax_pts.axhline(0.0, color="black", lw=0.8)
    low = min(lo, float(np.nanmin(pct))) if pct.size else lo
    high = max(hi, float(np.nanmax(pct))) if pct.size else hi
    if max(abs(low), abs(high)) > SYMLOG_SHARE_PCT:
        ax_pts.set_yscale("symlog", linthresh=100.0)
        ax_pts.yaxis.set_major_formatter(percent_formatter())
        ax_pts.set_ylabel(f"{bounds.primitive}: share of W(0) [%]\n(linear to \u00b1100 %, logarithmic beyond)")
        ax_pts.set_ylim(3 * min(low, 0.0) - 30, 3 * max(high, 0.0) + 30)
    else:
        ax_pts.set_ylabel(f"{bounds.primitive}: share of W(0) [%]")
        pad = 0.25 * (high - low) + 0.5
        ax_pts.set_ylim(low - pad, high + pad)
    # Each run's share under its x0 (beside the marker it would sit on the bound lines).
    ax_pts.set_xticks(x, [f"{label}\n{value:.3g} %" for label, value in zip(points["label"], pct)], rotation=30,
                      ha="right", fontsize=8)
    ax_pts.set_xlim(-0.6, len(points) - 0.1)
    ax_pts.set_title("each run's share, and the bounds over every initial state", loc="left")
    ax_pts.legend(loc="best", fontsize=8, framealpha=0.9)
    ax_pts.grid(axis="x", visible=False)


def _flow_panel(ax, *, flows: Sequence[Mapping], primitive: str) -> None:
    """When the source supplies (red) and absorbs (blue), one band per run over time;
    its sign changes and gross energies to the right."""
    from analysis.plots.style import format_quantity

    for row, flow in enumerate(flows):
        t = np.asarray(flow["time_s"], dtype=float)
        p = np.asarray(flow["power_W"], dtype=float)
        peak = float(np.max(np.abs(p), initial=0.0))
        sign = np.where(np.abs(p) > ROUNDING_RTOL * peak, np.sign(p), 0.0)
        # Runs of one sign between samples, each from its first sample to the next run's.
        edges = np.flatnonzero(np.diff(sign)) + 1
        starts = np.concatenate([[0], edges])
        ends = np.concatenate([edges, [t.size - 1]])
        for which, color in ((1.0, "#d62728"), (-1.0, "#1f77b4")):
            spans = [(t[a], t[b] - t[a]) for a, b in zip(starts, ends) if sign[a] == which and t[b] > t[a]]
            if spans:
                ax.broken_barh(spans, (row - 0.35, 0.7), color=color, alpha=0.75, lw=0, gid="flow")
        nonzero = sign[sign != 0]
        first = ("out of it" if nonzero[0] > 0 else "into it") if nonzero.size else "none"
        ax.text(1.005, row, f"first {first}; {int(flow['sign_changes'])} sign changes; supplied "
                f"{format_quantity(flow['supplied_J'], unit='J')}, absorbed {format_quantity(flow['absorbed_J'], unit='J')}",
                transform=ax.get_yaxis_transform(), va="center", fontsize=8)
    ax.set_yticks(np.arange(len(flows)), [str(f["label"]) for f in flows], fontsize=8)
    ax.set_ylim(len(flows) - 0.5, -0.5)
    times = np.concatenate([np.asarray(f["time_s"], dtype=float) for f in flows])
    ax.set_xlim(float(times.min()), float(times.max()))
    ax.set_xlabel("time [s]")
    ax.grid(axis="y", visible=False)
    ax.set_title(f"when power flows out of the {primitive} (red: it supplies) and into it (blue: it absorbs), "
                 f"from each x0 (the ledger's samples; sign changes and gross energies from the totals)",
                 loc="left", fontsize=10)


def _share_plane_panel(fig: Figure, ax_left, *, plane, points: pd.DataFrame, bounds, state_labels, lo: float,
                       hi: float) -> None:
    """A two-state loop: the share over the plane of initial states, the sweep's x0s and
    the two extreme directions."""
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


def _extreme_states_panel(ax_left, *, bounds, state_labels, lo: float, hi: float) -> None:
    """The two extreme initial states (1 J) as bars, each component scaled by the root of
    its own stored-energy coefficient."""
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

    with style_context():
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
        finish_figure(fig, title=title, caption=caption)
    return fig


#: Most sweep points :func:`plot_sweep_panels` names one by one in its legend.
LEGEND_POINTS = 16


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
        run id -> ``W(0)`` [J] (rounding: :func:`analysis.plots.run.plot_primitive_panels`).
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
    with style_context():
        order = list(primitives) if primitives is not None else order_primitives(ledger)
        kinds = primitive_kinds(ledger)
        groups = {(str(prim), str(run)): frame.sort_values("time_s")
                  for (prim, run), frame in ledger.groupby(["primitive", "run_id"], sort=False, observed=True)}
        present = {run for _, run in groups}
        runs = [r for r in labels if r in present]
        keys = [colour_key[r] for r in runs] if colour_key is not None and len(runs) > LEGEND_POINTS else None
        colors, value_norm = _sweep_colours(runs, keys)
        n = len(order)
        fig = Figure(figsize=(13, 1.6 * n + 2.2), layout="constrained")
        axes = np.atleast_2d(fig.subplots(n, 2, sharex=True))
        for i, name in enumerate(order):
            for col, (value, unit, what) in enumerate((("power_W", "W", "power"), ("energy_J", "J", "energy"))):
                traces = _sweep_traces(groups, primitive=name, runs=runs, initial_energy=initial_energy, value=value)
                _sweep_panel(axes[i, col], traces=traces, colors=colors, labels=labels, unit=unit,
                             title=f"{name} ({kinds.get(name, '')}): {what}")
        for ax in axes[-1]:
            ax.set_xlabel("time [s]")
        _sweep_legend(fig, axes, runs=runs, keys=keys, colors=colors, value_norm=value_norm,
                      colour_title=colour_title)
        finish_figure(fig, title=title, caption=caption)
        # Symlog panels: the decades whose labels would overlap a kept one are dropped.
        thin_tick_labels(fig, [ax for ax in axes.ravel() if ax.get_yscale() == "symlog"], axis="y", pad_px=1.0)
    return fig


#: The colour map of sweep points (its top is cut off, too light on white).
_SWEEP_CMAP = "viridis"


def _sweep_colours(runs: Sequence[str], keys: Sequence | None) -> tuple[dict, object]:
    """A colour per run: in the sweep's order, or by ``keys`` (a colour map over distinct
    numbers, returned as its norm; else one colour per value)."""
    import matplotlib

    cmap = matplotlib.colormaps[_SWEEP_CMAP]
    colors = {r: cmap(k / max(len(runs) - 1, 1) * 0.92) for k, r in enumerate(runs)}
    value_norm = None
    if keys is not None and all(isinstance(k, (int, float)) for k in keys) and len(set(keys)) == len(keys):
        value_norm = matplotlib.colors.Normalize(vmin=min(keys), vmax=max(keys))
        colors = {r: cmap(0.92 * value_norm(k)) for r, k in zip(runs, keys)}
    elif keys is not None:
        values = list(dict.fromkeys(keys))
        palette = matplotlib.colormaps["tab10"]
        colors = {r: palette(values.index(k) % 10) for r, k in zip(runs, keys)}
    return colors, value_norm


def _sweep_traces(groups: Mapping, *, primitive: str, runs: Sequence[str], initial_energy: Mapping[str, float],
                  value: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """run id -> (times [s], values) of one primitive's ``power_W`` or ``energy_J``, rounding
    set to 0 (:func:`analysis.plots.run.plot_primitive_panels`' rule) and thinned by :func:`analysis.signals.envelope`."""
    traces = {}
    for run in runs:
        trace = groups.get((primitive, run))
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
    return traces


def _sweep_panel(ax, *, traces: Mapping, colors: Mapping, labels: Mapping[str, str], unit: str, title: str) -> None:
    """One panel of :func:`plot_sweep_panels`: a line per run in its own unit, symlog when
    the peaks span more than three decades."""
    peaks = np.array([np.max(np.abs(v), initial=0.0) for _, v in traces.values()])
    fac, label_unit = choose_scale(np.concatenate([v for _, v in traces.values()]) if traces
                                   else np.zeros(1), unit=unit)
    for run, (t, v) in traces.items():
        ax.plot(t, v * fac, color=colors[run], lw=0.9, label=labels[run])
    ax.axhline(0.0, color="black", lw=0.6)
    positive = peaks[peaks > 0]
    note = ""
    if positive.size and positive.max() > 1e3 * positive.min():
        # Linear near zero down to SYMLOG_LINEAR_FRACTION of the largest peak, not to
        # the smallest: a peak at rounding level would otherwise open a dozen decades
        # (their tick labels piled on zero), and a trace set to 0 below the rounding
        # threshold would be seen to drop there.
        top = float(positive.max()) * fac
        linthresh = max(float(positive.min()) * fac, top * SYMLOG_LINEAR_FRACTION)
        ax.set_yscale("symlog", linthresh=linthresh)
        negative = any(np.min(v, initial=0.0) < 0 for _, v in traces.values())
        _symlog_y_ticks(ax, linthresh=linthresh, top=top, negative=negative)
        note = " (symlog)"
    if not positive.size:
        note = f" (rounding, below {ROUNDING_RTOL:g} W(0): drawn as 0)"
    ax.set_ylabel(f"{'P' if unit == 'W' else 'E'} [{label_unit}]", fontsize=8.5)
    ax.set_title(f"{title}{note}", loc="left", fontsize=9.5, pad=3)
    ax.tick_params(labelsize=8)


#: A symlog panel of :func:`plot_sweep_panels` is linear within this fraction of its
#: largest peak (at most four decades of logarithmic axis on either side of zero).
SYMLOG_LINEAR_FRACTION = 1e-4


def _symlog_y_ticks(ax, *, linthresh: float, top: float, negative: bool) -> None:
    """Candidate ticks of a symlog y axis: 0 and the decades from ``linthresh`` to
    ``top`` (both signs when ``negative``), thinned once laid out (:func:`thin_tick_labels`)."""
    first, last = math.ceil(math.log10(linthresh)), math.floor(math.log10(top))
    decades = [10.0 ** k for k in range(first, last + 1)]
    # Only ticks inside the data's limits: setting ticks would widen the limits to them.
    lo, hi = ax.get_ylim()
    ticks = sorted(v for v in {0.0, *decades, *([-d for d in decades] if negative else [])} if lo <= v <= hi)

    def label(v: float) -> str:
        if v == 0:
            return "0"
        sign = "\u2212" if v < 0 else ""
        return f"{sign}$10^{{{round(math.log10(abs(v)))}}}$"

    ax.set_yticks(ticks, [label(v) for v in ticks])
    ax.set_ylim(lo, hi)
    ax.yaxis.set_minor_locator(NullLocator())


def _sweep_legend(fig: Figure, axes, *, runs: Sequence[str], keys: Sequence | None, colors: Mapping,
                  value_norm, colour_title: str) -> None:
    """Right of the panels, level with their middle (the title has the top): the points, a
    colour bar of ``keys``, or one entry per value of ``keys``."""
    import matplotlib

    if keys is None:
        handles, names = axes[0, 0].get_legend_handles_labels()
        fig.legend(handles, names, loc="outside right center", fontsize=8,
                   title="sweep points\n(colour: the sweep's order)", title_fontsize=8.5)
    elif value_norm is not None:
        cmap = matplotlib.colormaps[_SWEEP_CMAP]
        mappable = matplotlib.cm.ScalarMappable(norm=value_norm, cmap=matplotlib.colors.ListedColormap(
            cmap(np.linspace(0.0, 0.92, 256))))
        fig.colorbar(mappable, ax=axes, location="right", shrink=0.5, label=f"{colour_title} (one line each)")
    else:
        values = list(dict.fromkeys(keys))
        handles = [Line2D([], [], color=colors[runs[keys.index(v)]], lw=1.6, label=str(v)) for v in values]
        fig.legend(handles=handles, loc="outside right center", fontsize=8, title_fontsize=8.5,
                   title=f"colour: {colour_title}\n(one line per point\nof the other swept keys)")
