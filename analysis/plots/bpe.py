"""Figures of the BPE loop: root locus, mode shapes, the turns-ratio sweep, the mean power spectrum."""

from __future__ import annotations

from typing import Sequence

import math
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from analysis.plots.style import color_for, finish_figure, label_for, style_context, symlog_x_ticks, thin_tick_labels


def locus_branches(poles: np.ndarray) -> np.ndarray:
    """A root locus' poles reordered into continuous branches.

    Parameters
    ----------
    poles : ndarray of complex, shape (G, n)
        Poles at each of G gains, in any order within a row [1/s].

    Returns
    -------
    ndarray of complex, shape (G, n)
        The same poles, column ``j`` of each row the pole nearest to column ``j`` of the
        row before (an assignment of least total distance), so that a column follows
        one pole as the gain grows.
    """
    from scipy.optimize import linear_sum_assignment

    out = np.array(poles, dtype=complex, copy=True)
    for g in range(1, out.shape[0]):
        cost = np.abs(out[g - 1][:, None] - out[g][None, :])
        _, columns = linear_sum_assignment(cost)
        out[g] = out[g][columns]
    return out


#: Most branches :func:`plot_root_locus` zooms on, one panel each.
LOCUS_ZOOMS = 4


def plot_root_locus(
    *,
    ratios: np.ndarray,
    poles: np.ndarray,
    title: str,
    caption: str | None = None,
    limits: tuple[float, float, float, float] = (-50.0, 10.0, -5000.0, 5000.0),
    open_loop: np.ndarray | None = None,
    unstable_at: float | None = None,
    zooms: int = LOCUS_ZOOMS,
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
    zooms : int
        Most branches given a panel of their own.

    Returns
    -------
    matplotlib.figure.Figure
        Left: the axes of BEAM2.M. Right: one panel per moving branch of the upper half
        plane inside those axes (the slowest first, at most ``zooms``), each fitted to
        the branch (its path joined in order of ``|N|``, where it starts and ends
        marked): over BEAM2.M's axes a branch moves a few pixels, under the open-loop
        marks.
    """
    from matplotlib.collections import LineCollection
    from matplotlib.colors import Normalize

    branches = locus_branches(poles)
    g = np.abs(ratios)
    norm = Normalize(vmin=float(g.min()), vmax=float(g.max()))
    re0, re1, im0, im1 = limits
    inside_all = ((branches.real >= re0) & (branches.real <= re1) & (branches.imag >= im0)
                  & (branches.imag <= im1))
    # The branches worth a panel: in the upper half plane (their conjugates mirror them),
    # inside BEAM2.M's axes, and moving (more than 1e-9 of their size).
    moving = []
    for j in range(branches.shape[1]):
        path = branches[:, j]
        size = float(np.max(np.abs(path)))
        travel = float(np.max(np.abs(path - path[0])))
        if np.all(inside_all[:, j]) and float(np.mean(path.imag)) >= 0 and travel > 1e-9 * max(size, 1e-300):
            moving.append(j)
    moving.sort(key=lambda j: abs(branches[0, j]))
    shown = moving[:zooms]
    with style_context():
        fig = Figure(figsize=(14, 7.2), layout="constrained")
        columns = max(1, math.ceil(len(shown) / 2))
        grid = fig.add_gridspec(2, 1 + columns, width_ratios=(1.25, *([1.0] * columns)))
        ax_all = fig.add_subplot(grid[:, 0])
        g_all = np.repeat(g[:, None], branches.shape[1], axis=1)
        sc = ax_all.scatter(branches.real[inside_all], branches.imag[inside_all], c=g_all[inside_all], s=7,
                            cmap="viridis", norm=norm, zorder=3)
        if open_loop is not None:
            ax_all.plot(open_loop.real, open_loop.imag, ls="none", marker="x", ms=8, mew=1.6, color="#d62728",
                        label="open-loop poles (BEAM2O.M)", zorder=2)
        ax_all.axvline(0.0, color="black", lw=0.8)
        ax_all.axhline(0.0, color="black", lw=0.8)
        ax_all.set_xlim(re0, re1)
        ax_all.set_ylim(im0, im1)
        ax_all.set_xlabel("real part [1/s]")
        ax_all.set_ylabel("imaginary part [rad/s]")
        ax_all.set_title("BEAM2.M's axes (the branches barely move at this scale)", loc="left", fontsize=10)
        for k, j in enumerate(shown):
            ax = fig.add_subplot(grid[k % 2, 1 + k // 2])
            ax.set_gid("locus_zoom")
            path = branches[:, j]
            points = np.column_stack([path.real, path.imag])
            segments = np.stack([points[:-1], points[1:]], axis=1)
            line = LineCollection(segments, cmap="viridis", norm=norm, lw=2.0, zorder=2)
            line.set_array(0.5 * (g[:-1] + g[1:]))
            ax.add_collection(line)
            ax.scatter(path.real, path.imag, c=g, cmap="viridis", norm=norm, s=10, zorder=3, gid="branch")
            ax.plot([path.real[0]], [path.imag[0]], ls="none", marker="o", ms=8, mfc="none", mec="black",
                    mew=1.2, zorder=4, label=f"|N| = {g[0]:g}")
            ax.plot([path.real[-1]], [path.imag[-1]], ls="none", marker="s", ms=7, mfc="none", mec="black",
                    mew=1.2, zorder=4, label=f"|N| = {g[-1]:g}")
            _fit_to(ax, path)
            x0, x1 = ax.get_xlim()
            y0, y1 = ax.get_ylim()
            if open_loop is not None:
                near = open_loop[(open_loop.real >= x0) & (open_loop.real <= x1) & (open_loop.imag >= y0)
                                 & (open_loop.imag <= y1)]
                ax.plot(near.real, near.imag, ls="none", marker="x", ms=7, mew=1.2, color="#d62728", zorder=1,
                        label="open-loop pole" if near.size else None)
            if path.imag.max() > 0 > x0 and x1 > 0:
                ax.axvline(0.0, color="black", lw=0.8)
            ax.set_title(f"branch from {path[0].real:.3g} {'+' if path[0].imag >= 0 else '-'} "
                         f"{abs(path[0].imag):.4g}j", loc="left", fontsize=9.5)
            ax.tick_params(labelsize=8)
            ax.set_xlabel("real part [1/s]", fontsize=8.5)
            ax.set_ylabel("imaginary part [rad/s]", fontsize=8.5)
            ax.legend(loc="best", fontsize=7.5, framealpha=0.85)
        if open_loop is not None:
            ax_all.legend(loc="lower left")
        bar = fig.colorbar(sc, ax=fig.axes, shrink=0.8)
        label = "|N|, transformer turns ratio [-]"
        if unstable_at is not None and math.isfinite(unstable_at):
            label += f"\n(unstable beyond N = {unstable_at:.4g})"
        bar.set_label(label)
        finish_figure(fig, title=title, caption=caption)
    return fig


def _fit_to(ax, path: np.ndarray, *, margin: float = 0.15) -> None:
    """Limits of ``ax`` around a branch (a margin each side; a branch along one axis gets
    a span on the other of half its length, so that it is not drawn on an edge)."""
    x0, x1 = float(path.real.min()), float(path.real.max())
    y0, y1 = float(path.imag.min()), float(path.imag.max())
    dx, dy = x1 - x0, y1 - y0
    span = max(dx, dy, 1e-12 * max(float(np.max(np.abs(path))), 1.0))
    dx, dy = max(dx, 0.5 * span), max(dy, 0.5 * span)
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    ax.set_xlim(cx - (0.5 + margin) * dx, cx + (0.5 + margin) * dx)
    ax.set_ylim(cy - (0.5 + margin) * dy, cy + (0.5 + margin) * dy)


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
    with style_context():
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
        finish_figure(fig, title=title, caption=caption)
    return fig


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
    with style_context():
        fig = Figure(figsize=(13, 10.5), layout="constrained")
        axes = fig.subplots(3, 2, sharex=True)
        (ax_set, ax_zeta), (ax_rate, ax_energy), (ax_power, ax_volt) = axes
        series = _series_drawer(frame)
        _settling_panel(ax_set, series=series, frame=frame, horizon_s=horizon_s)
        _damping_panels(ax_zeta, ax_rate, series=series)
        _opamp_energy_panel(ax_energy, series=series, frame=frame)
        _peak_panels(ax_power, ax_volt, series=series, frame=frame, power_rating=power_rating,
                     voltage_limit=voltage_limit)
        _turns_ratio_axis(axes, n=frame["n_ratio"].to_numpy(dtype=float), stability_limits=stability_limits,
                          legend_ax=ax_zeta)
        finish_figure(fig, title=title, caption=caption)
        thin_tick_labels(fig, axes[-1])
    return fig


def _series_drawer(frame: pd.DataFrame):
    """``series(ax, column, label, color, marker="o", ls="-")``: a column of the sweep
    against N, one marker per point, its unstable runs crossed."""
    n = frame["n_ratio"].to_numpy(dtype=float)
    stable = frame["stable"].to_numpy(dtype=bool) if "stable" in frame.columns else np.ones(n.size, bool)

    def series(ax, column, label, color, marker="o", ls="-"):
        values = frame[column].to_numpy(dtype=float)
        (line,) = ax.plot(n, values, color=color, marker=marker, ms=5, lw=1.4, ls=ls, label=label)
        if not stable.all():
            ax.plot(n[~stable], values[~stable], ls="none", marker="x", ms=9, mew=2, color="#d62728")
        return line

    return series


def _settling_panel(ax, *, series, frame: pd.DataFrame, horizon_s: float | None) -> None:
    """Both settling times; points that did not settle drawn at the horizon."""
    n = frame["n_ratio"].to_numpy(dtype=float)
    settling = (("settling_5pct_s", "5 % settling (first mode)", "#1f77b4", "o", "-"),
                ("settling_1pct_s", "1 % settling (stored energy)", "#ff7f0e", "s", "--"))
    for column, label, color, marker, ls in settling:
        series(ax, column, label, color, marker, ls)
        late = frame[column].isna().to_numpy()
        if horizon_s is not None and late.any():
            ax.plot(n[late], np.full(late.sum(), horizon_s), ls="none", marker="^", ms=8, mfc="none",
                    mec=color, mew=1.5, label=f"{label.split(' (')[0]}: not settled within {horizon_s:g} s")
    if horizon_s is not None:
        ax.axhline(horizon_s, color="#888888", ls=":", lw=1.0)
    ax.set_ylabel("settling time [s]")
    ax.set_title("settling time", loc="left")
    top = np.nanmax(frame[["settling_5pct_s", "settling_1pct_s"]].to_numpy(dtype=float), initial=0.0)
    ax.set_ylim(0.0, 1.45 * max(top, horizon_s or 0.0))
    ax.legend(loc="upper center", fontsize=8, ncols=2)


def _damping_panels(ax_zeta, ax_rate, *, series) -> None:
    """The slowest closed-loop pole's damping ratio and decay rate."""
    series(ax_zeta, "slowest_damping", "damping ratio of the slowest closed-loop pole", "#2ca02c")
    ax_zeta.set_yscale("log")
    ax_zeta.set_ylabel("damping ratio [-]")
    ax_zeta.set_title("damping: the slowest closed-loop pole's damping ratio", loc="left")
    series(ax_rate, "slowest_decay_per_s", "decay rate -Re(\u03bb) of the slowest pole", "#17becf")
    ax_rate.set_yscale("log")
    ax_rate.set_ylabel("decay rate [1/s]")
    ax_rate.set_title("damping: the slowest pole's decay rate -Re(\u03bb)", loc="left")


def _opamp_energy_panel(ax, *, series, frame: pd.DataFrame) -> None:
    """The op-amp's energies over the horizon (symlog)."""
    series(ax, "opamp_source_J", "op-amp internal source: net supplied", "#d62728")
    series(ax, "opamp_J", "op-amp (R_i + R_o - source): net absorbed", "#000000", "s", "--")
    if "opamp_constant_source_J" in frame.columns:
        series(ax, "opamp_constant_source_J", "constant-source model: supplied", "#8c564b", "D", ":")
    ax.set_yscale("symlog", linthresh=1e-3)
    ax.axhline(0.0, color="black", lw=0.8)
    ax.set_ylabel("energy over the horizon [J]\n(linear within \u00b11 mJ)")
    ax.set_title("op-amp energy", loc="left")
    ax.legend(loc="upper right", fontsize=8)


def _peak_panels(ax_power, ax_volt, *, series, frame: pd.DataFrame, power_rating: float | None,
                 voltage_limit: float | None) -> None:
    """The op-amp's peak power against its rating, the actuator's peak voltage against its limit."""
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


def _turns_ratio_axis(axes, *, n: np.ndarray, stability_limits: tuple[float | None, float | None],
                      legend_ax) -> None:
    """The shared symlog N axis, the stability limits and their unstable sides in every
    panel, and their legend in ``legend_ax``."""
    from matplotlib.patches import Patch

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
        symlog_x_ticks(ax, n)
    if finite_limits:
        handles = [Line2D([], [], color="#d62728", lw=1.2, ls="-.",
                          label="stability limits: N = " + ", ".join(f"{v:.5g}" for v in finite_limits)),
                   Patch(color="#d62728", alpha=0.15, lw=0, label="unstable beyond them"),
                   Line2D([], [], ls="none", marker="x", ms=8, mew=2, color="#d62728", label="an unstable run")]
        # In the damping panel's empty lower half, off the curves and the caption.
        legend_ax.legend(handles=handles, loc="lower center", fontsize=8.5, framealpha=0.9)
    for ax in axes[-1]:
        ax.set_xlabel("transformer turns ratio N [-] (symlog axis)")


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
    with style_context():
        fig = Figure(figsize=(11, 7.5), layout="constrained")
        top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(3, 2))
        injected = frame.drop_duplicates("frequency_Hz").sort_values("frequency_Hz")
        nu = injected["frequency_Hz"].to_numpy(float)
        top.loglog(nu, injected["injected_power_W"].to_numpy(float), color="#555555", lw=2.0, label="injected")
        for name in primitives:
            rows = frame[frame["primitive"] == name].sort_values("frequency_Hz")
            if rows.empty:
                continue
            f = rows["frequency_Hz"].to_numpy(float)
            p = rows["mean_power_W"].to_numpy(float)
            color = color_for(name)
            positive = np.where(p > 0, p, np.nan)
            negative = np.where(p < 0, -p, np.nan)
            label = label_for(name)
            top.loglog(f, positive, color=color, label=label)
            top.loglog(f, negative, color=color, ls="--",
                       label=f"{label} (absorbing: -P)" if np.isfinite(negative).any() else None)
            bottom.semilogx(f, 100 * p / rows["injected_power_W"].to_numpy(float), color=color, label=label)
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
        finish_figure(fig, title=title, caption=caption)
    return fig
